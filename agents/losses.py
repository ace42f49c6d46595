"""The IMPALA actor-critic losses (Espeholt et al. 2018, Section 4.2), one named function each.

Reduction: every loss here is a **sum** over the T x B steps of the batch (the torchbeast
convention), not a mean.  Adam's step is nearly invariant to a constant scale of the loss,
but gradient-norm clipping and the relative weight of auxiliary losses are not: whoever
adds a loss to :func:`impala_loss`'s total should sum it over T x B too (or rescale it).

Coefficients default to the paper's (Appendix A, hyper-parameter table): entropy 3e-4;
the baseline cost 0.5 is torchbeast's (the paper gives none).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from agents import vtrace

BASELINE_COST = 0.5
"""Weight of the baseline (value) loss in the total (torchbeast default)."""
ENTROPY_COST = 3e-4
"""Weight of the entropy regulariser in the total (the paper's "policy entropy regularization")."""


def compute_policy_gradient_loss(logits: torch.Tensor, actions: torch.Tensor, advantages: torch.Tensor) -> torch.Tensor:
    """Policy-gradient loss ``-sum_{t,b} log pi(a_t|x_t) * A_t``, summed over T x B.

    Args:
        logits: [T, B, A] the learner's policy logits.
        actions: [T, B] long, the actions taken.
        advantages: [T, B] V-trace policy-gradient advantages; treated as constants (detached).

    Returns:
        A scalar; its gradient w.r.t. ``logits`` is ``(softmax(logits) - onehot(a)) * A``.
    """
    cross_entropy = F.nll_loss(
        F.log_softmax(torch.flatten(logits, 0, 1), dim=-1),
        target=torch.flatten(actions, 0, 1),
        reduction="none",
    )  # [T * B], -log pi(a_t|x_t)
    return torch.sum(cross_entropy.view_as(advantages) * advantages.detach())


def compute_baseline_loss(advantages: torch.Tensor) -> torch.Tensor:
    """Baseline (value) loss ``0.5 * sum_{t,b} (v_t - V(x_t))^2``, summed over T x B.

    Args:
        advantages: [T, B] ``vs - values``: V-trace targets (constants) minus the learner's values.

    Returns:
        A scalar whose gradient w.r.t. ``advantages`` is ``advantages`` itself.
    """
    return 0.5 * torch.sum(advantages**2)


def policy_entropy(logits: torch.Tensor) -> torch.Tensor:
    """Entropy ``H(pi(.|x_t)) = -sum_a pi log pi`` of each step: logits [T, B, A] -> [T, B], nats."""
    log_policy = F.log_softmax(logits, dim=-1)
    return -torch.sum(log_policy.exp() * log_policy, dim=-1)


def compute_entropy_loss(logits: torch.Tensor) -> torch.Tensor:
    """Entropy regulariser: the *negative* entropy ``sum_{t,b} sum_a pi log pi``, summed over T x B.

    Minimising it raises the policy's entropy.  Its gradient w.r.t. the logits of one step is
    ``pi * (log pi + H)``, zero at the uniform policy.

    Args:
        logits: [T, B, A] the learner's policy logits.
    """
    return -torch.sum(policy_entropy(logits))


def impala_loss(
    learner_logits: torch.Tensor,
    learner_values: torch.Tensor,
    bootstrap_value: torch.Tensor,
    behaviour_logits: torch.Tensor,
    actions: torch.Tensor,
    rewards: torch.Tensor,
    discounts: torch.Tensor,
    baseline_cost: float = BASELINE_COST,
    entropy_cost: float = ENTROPY_COST,
    clip_rho_threshold: float | None = 1.0,
    clip_pg_rho_threshold: float | None = 1.0,
) -> dict[str, torch.Tensor]:
    """The IMPALA learner loss of one batch of unrolls: V-trace targets, then the three terms.

    Args:
        learner_logits: [T, B, A] policy logits of the learner's forward pass.
        learner_values: [T, B] V(x_t) of the learner's forward pass.
        bootstrap_value: [B] V(x_T) for the state after the unroll (detached here).
        behaviour_logits: [T, B, A] logits the actors sampled their actions from.
        actions: [T, B] long, actions taken.
        rewards: [T, B] rewards (clip them beforehand if the setup does).
        discounts: [T, B] ``(~done) * gamma``, zero where the episode ended after step t.
        baseline_cost: weight of the baseline loss.
        entropy_cost: weight of the entropy loss.
        clip_rho_threshold, clip_pg_rho_threshold: V-trace truncations (see :mod:`agents.vtrace`).

    Returns:
        ``total_loss`` (to minimise), the unweighted ``pg_loss``, ``baseline_loss`` and
        ``entropy_loss``, and, without gradient, the mean ``vs`` and ``pg_advantages`` for logging.
    """
    vtrace_returns = vtrace.from_logits(
        behaviour_logits=behaviour_logits,
        target_logits=learner_logits,
        actions=actions,
        discounts=discounts,
        rewards=rewards,
        values=learner_values.detach(),
        bootstrap_value=bootstrap_value.detach(),
        clip_rho_threshold=clip_rho_threshold,
        clip_pg_rho_threshold=clip_pg_rho_threshold,
    )
    pg_loss = compute_policy_gradient_loss(learner_logits, actions, vtrace_returns.pg_advantages)
    baseline_loss = compute_baseline_loss(vtrace_returns.vs - learner_values)
    entropy_loss = compute_entropy_loss(learner_logits)
    total_loss = pg_loss + baseline_cost * baseline_loss + entropy_cost * entropy_loss
    return {
        "total_loss": total_loss,
        "pg_loss": pg_loss,
        "baseline_loss": baseline_loss,
        "entropy_loss": entropy_loss,
        "vs_mean": vtrace_returns.vs.mean(),
        "pg_advantages_mean": vtrace_returns.pg_advantages.mean(),
    }

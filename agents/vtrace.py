"""V-trace off-policy targets (Espeholt et al. 2018, "IMPALA", Section 4.1, eq. 1).

The learner trains on unrolls gathered by actors whose policy (the behaviour policy mu) lags
the learner's (the target policy pi).  V-trace corrects for the lag with truncated importance
weights.  With ``rho_t = min(rho_bar, pi(a_t|x_t) / mu(a_t|x_t))`` and ``c_t = min(1, pi/mu)``:

    delta_t V = rho_t (r_t + gamma_t V(x_{t+1}) - V(x_t))
    v_s - V(x_s) = delta_s V + gamma_s c_s (v_{s+1} - V(x_{s+1}))           (backward recursion)
    pg advantage_s = rho^pg_s (r_s + gamma_s v_{s+1} - V(x_s)),  rho^pg_s = min(rho^pg_bar, pi/mu)

with ``v_T = V(x_T)`` the bootstrap value.  Per-step discounts ``gamma_t = (~done_t) * gamma`` cut
the sums at episode ends.  The recursion is eq. 1 of the paper unrolled backwards, as in
DeepMind's scalable_agent and torchbeast ``core/vtrace.py``; ``c_bar`` is fixed at 1 there and
here.  All tensors are time-major ``[T, B]``; everything is computed under ``no_grad``: the
targets are constants for the losses in :mod:`agents.losses`.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F


class VTraceReturns(NamedTuple):
    """V-trace targets of one batch of unrolls."""

    vs: torch.Tensor  # [T, B] value targets v_s
    pg_advantages: torch.Tensor  # [T, B] advantages for the policy gradient


class VTraceFromLogitsReturns(NamedTuple):
    """V-trace targets plus the log-probabilities they were computed from."""

    vs: torch.Tensor  # [T, B]
    pg_advantages: torch.Tensor  # [T, B]
    log_rhos: torch.Tensor  # [T, B] log pi(a|x) - log mu(a|x), no gradient
    behaviour_action_log_probs: torch.Tensor  # [T, B] log mu(a_t|x_t)
    target_action_log_probs: torch.Tensor  # [T, B] log pi(a_t|x_t), keeps its gradient


def action_log_probs(logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """log softmax(logits)[a] for each step: logits [T, B, A], actions [T, B] long -> [T, B]."""
    log_policy = F.log_softmax(logits, dim=-1)
    return log_policy.gather(-1, actions.unsqueeze(-1)).squeeze(-1)


def _check_shapes(
    log_rhos: torch.Tensor,
    discounts: torch.Tensor,
    rewards: torch.Tensor,
    values: torch.Tensor,
    bootstrap_value: torch.Tensor,
) -> None:
    if log_rhos.dim() != 2:
        raise ValueError(f"log_rhos must be time-major [T, B], got shape {tuple(log_rhos.shape)}")
    for name, tensor in (("discounts", discounts), ("rewards", rewards), ("values", values)):
        if tensor.shape != log_rhos.shape:
            raise ValueError(f"{name} has shape {tuple(tensor.shape)}, expected {tuple(log_rhos.shape)}")
    if bootstrap_value.shape != log_rhos.shape[1:]:
        raise ValueError(
            f"bootstrap_value has shape {tuple(bootstrap_value.shape)}, expected {tuple(log_rhos.shape[1:])}"
        )


@torch.no_grad()
def from_importance_weights(
    log_rhos: torch.Tensor,
    discounts: torch.Tensor,
    rewards: torch.Tensor,
    values: torch.Tensor,
    bootstrap_value: torch.Tensor,
    clip_rho_threshold: float | None = 1.0,
    clip_pg_rho_threshold: float | None = 1.0,
) -> VTraceReturns:
    """V-trace targets from log importance weights ``log pi(a_t|x_t) - log mu(a_t|x_t)``.

    Args:
        log_rhos: [T, B] log importance weights of the actions taken.
        discounts: [T, B] per-step discount gamma_t, zero where the episode ended after step t.
        rewards: [T, B] r_t, the reward for the action at step t.
        values: [T, B] V(x_t) from the learner's value head.
        bootstrap_value: [B] V(x_T), the value of the state after the unroll.
        clip_rho_threshold: rho_bar, truncation of the weights in delta_t V; None disables it.
        clip_pg_rho_threshold: truncation of the weights in the policy-gradient advantage; None disables it.

    Returns:
        :class:`VTraceReturns` with ``vs`` and ``pg_advantages``, both [T, B] and without gradient.
    """
    _check_shapes(log_rhos, discounts, rewards, values, bootstrap_value)
    rhos = torch.exp(log_rhos)
    clipped_rhos = rhos.clamp(max=clip_rho_threshold) if clip_rho_threshold is not None else rhos
    cs = rhos.clamp(max=1.0)  # c_bar = 1

    values_t_plus_1 = torch.cat([values[1:], bootstrap_value.unsqueeze(0)], dim=0)  # [T, B]
    deltas = clipped_rhos * (rewards + discounts * values_t_plus_1 - values)  # [T, B]

    acc = torch.zeros_like(bootstrap_value)  # v_{s+1} - V(x_{s+1}), zero past the unroll
    vs_minus_values = []
    for t in reversed(range(log_rhos.shape[0])):
        acc = deltas[t] + discounts[t] * cs[t] * acc
        vs_minus_values.append(acc)
    vs = torch.stack(vs_minus_values[::-1], dim=0) + values  # [T, B]

    vs_t_plus_1 = torch.cat([vs[1:], bootstrap_value.unsqueeze(0)], dim=0)  # [T, B]
    clipped_pg_rhos = rhos.clamp(max=clip_pg_rho_threshold) if clip_pg_rho_threshold is not None else rhos
    pg_advantages = clipped_pg_rhos * (rewards + discounts * vs_t_plus_1 - values)
    return VTraceReturns(vs=vs, pg_advantages=pg_advantages)


def from_logits(
    behaviour_logits: torch.Tensor,
    target_logits: torch.Tensor,
    actions: torch.Tensor,
    discounts: torch.Tensor,
    rewards: torch.Tensor,
    values: torch.Tensor,
    bootstrap_value: torch.Tensor,
    clip_rho_threshold: float | None = 1.0,
    clip_pg_rho_threshold: float | None = 1.0,
) -> VTraceFromLogitsReturns:
    """V-trace targets from the behaviour (actor) and target (learner) policy logits.

    Args:
        behaviour_logits: [T, B, A] logits of mu recorded by the actor.
        target_logits: [T, B, A] logits of pi from the learner's forward pass.
        actions: [T, B] long, the actions the actor took.
        discounts, rewards, values, bootstrap_value, clip_*: as in :func:`from_importance_weights`.

    Returns:
        :class:`VTraceFromLogitsReturns`; only ``target_action_log_probs`` carries a gradient.
    """
    if behaviour_logits.shape != target_logits.shape or behaviour_logits.dim() != 3:
        raise ValueError(
            f"logits must both be [T, B, A], got {tuple(behaviour_logits.shape)} and {tuple(target_logits.shape)}"
        )
    target_action_log_probs = action_log_probs(target_logits, actions)
    behaviour_action_log_probs = action_log_probs(behaviour_logits, actions)
    log_rhos = (target_action_log_probs - behaviour_action_log_probs).detach()
    vtrace_returns = from_importance_weights(
        log_rhos=log_rhos,
        discounts=discounts,
        rewards=rewards,
        values=values,
        bootstrap_value=bootstrap_value,
        clip_rho_threshold=clip_rho_threshold,
        clip_pg_rho_threshold=clip_pg_rho_threshold,
    )
    return VTraceFromLogitsReturns(
        vs=vtrace_returns.vs,
        pg_advantages=vtrace_returns.pg_advantages,
        log_rhos=log_rhos,
        behaviour_action_log_probs=behaviour_action_log_probs,
        target_action_log_probs=target_action_log_probs,
    )

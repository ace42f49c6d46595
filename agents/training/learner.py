"""The IMPALA learner (Espeholt et al. 2018; paper, Appendix A "Importance Weighted Actor-Learner Architecture").

"During one learning update the agent network is unrolled, all the losses (RL and auxiliary
ones) are evaluated and the gradients computed": :func:`learn_step` replays a
:class:`~agents.training.actors.Batch` from the core state stored at the start of each unroll (the
``notdone`` masks resetting it at episode starts), computes the V-trace actor-critic loss of
:func:`agents.losses.impala_loss`, adds every :class:`AuxiliaryLoss`, clips the gradient
norm of each parameter group and takes an Adam step.

Auxiliary losses (the predictive agents' CPC|A and SimCore, the QA probe; :mod:`agents.auxiliary`)
plug in through the :class:`AuxiliaryLoss` protocol; any ``torch.nn.Module`` with that ``forward``
fits.  A loss that declares ``trains_agent = False`` (the stop-gradient probe) is an observer: its
parameters form a second Adam parameter group whose gradient norm is clipped on its own, so that
it cannot change the agent's update even through the global clip.  A loss may also declare a
``learning_rate`` (the QA probe's ``AuxiliaryConfig.qa_learning_rate``): an observer's group then
uses it, and a loss that trains the agent gets a group of its own (named by its ``group_name``)
with that rate, while its gradient still reaches the agent's parameters at the agent's rate.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from agents.auxiliary import AuxiliaryLoss, AuxiliaryOutput, trains_agent
from agents.config import ImpalaConfig
from agents.losses import impala_loss
from agents.nets import AgentOutput, LSTMAgent
from agents.rollout import Batch


def keep_freed_memory() -> bool:
    """Make glibc keep freed memory for reuse instead of handing large blocks back to the OS at once.

    An update allocates and frees its activations (hundreds of MB) every time.  By default each block above
    glibc's mmap threshold is a fresh mapping whose pages fault in on first touch: on the ``cpu`` preset that was
    about a third of the learner's update here.  The arithmetic is unchanged.  False where libc is not glibc.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    # mallopt(M_MMAP_THRESHOLD, 1 GiB) and mallopt(M_TRIM_THRESHOLD, 2 GiB - 1): large blocks from the heap, kept.
    return bool(libc.mallopt(-3, 1 << 30)) and bool(libc.mallopt(-1, (1 << 31) - 1))


def parameter_groups(model: nn.Module, aux_losses: Sequence[AuxiliaryLoss]) -> list[dict[str, Any]]:
    """Adam's parameter groups: ``agent`` (the agent and the losses that train it at its rate), then
    ``observers`` if any, then one group per agent-training loss with its own ``learning_rate``."""
    agent = [p for p in model.parameters() if p.requires_grad]  # a frozen encoder (freeze_encoder) stays out
    observers: list[nn.Parameter] = []
    observer_rates: set[float] = set()
    own: list[dict[str, Any]] = []
    for aux in aux_losses:
        rate = getattr(aux, "learning_rate", None)
        if not trains_agent(aux):
            observers.extend(aux.parameters())
            if rate is not None:
                observer_rates.add(float(rate))
        elif rate is not None:
            own.append(
                {"name": getattr(aux, "group_name", f"aux{len(own)}"), "params": list(aux.parameters()), "lr": rate}
            )
        else:
            agent.extend(aux.parameters())
    if len(observer_rates) > 1:
        raise ValueError(f"observers declare different learning rates {sorted(observer_rates)}; they share one group")
    groups = [{"name": "agent", "params": agent}]
    if observers:
        groups.append(
            {"name": "observers", "params": observers, **({"lr": observer_rates.pop()} if observer_rates else {})}
        )
    return groups + own


def make_optimizer(model: nn.Module, aux_losses: Sequence[AuxiliaryLoss], cfg: ImpalaConfig) -> torch.optim.Adam:
    """Adam over the groups of :func:`parameter_groups` with the config's lr, betas and eps."""
    return torch.optim.Adam(
        parameter_groups(model, aux_losses), lr=cfg.learning_rate, betas=cfg.adam_betas, eps=cfg.adam_eps
    )


def batch_to(batch: Batch, device: torch.device) -> Batch:
    """``batch`` on ``device`` (itself where it is there already)."""
    if batch.rgb.device == device:
        return batch
    moved = {
        name: None if value is None else value.to(device, non_blocking=True)
        for name, value in batch._asdict().items()
        if name != "initial_state"
    }
    state = type(batch.initial_state)(*(part.to(device) for part in batch.initial_state))
    return Batch(**moved, initial_state=state)


def impala_losses(output: AgentOutput, batch: Batch, cfg: ImpalaConfig) -> dict[str, torch.Tensor]:
    """V-trace and the policy-gradient, baseline and entropy losses of a replayed unroll (``total_loss`` included)."""
    rewards = batch.prev_reward[1:]  # [T, B], r_t of action[t]
    if cfg.clip_rewards:
        rewards = rewards.clamp(-1.0, 1.0)
    discounts = batch.notdone[1:].to(rewards.dtype) * cfg.discount  # [T, B], 0 where x_{t+1} starts an episode
    return impala_loss(
        learner_logits=output.logits[:-1],
        learner_values=output.values[:-1],
        bootstrap_value=output.values[-1],
        behaviour_logits=batch.behaviour_logits[:-1],
        actions=batch.action[:-1],
        rewards=rewards,
        discounts=discounts,
        baseline_cost=cfg.baseline_cost,
        entropy_cost=cfg.entropy_cost,
    )


def compute_losses(
    model: LSTMAgent, aux_losses: Sequence[AuxiliaryLoss], batch: Batch, cfg: ImpalaConfig
) -> dict[str, torch.Tensor]:
    """Replay ``batch`` from its stored initial state and evaluate every loss (``total_loss`` included).

    The auxiliary losses' metrics are in the returned dict too, detached, under their own names.
    """
    output = model(batch.rgb, batch.prev_action, batch.prev_reward, batch.notdone, batch.initial_state)
    losses = impala_losses(output, batch, cfg)
    metrics: dict[str, torch.Tensor] = {}
    for aux in aux_losses:
        result = aux(batch, output)
        aux_out = result if isinstance(result, AuxiliaryOutput) else AuxiliaryOutput(result, {})
        for name, value in aux_out.losses.items():
            key = f"aux/{name}"
            if key in losses:
                raise ValueError(f"two auxiliary losses are both named {name!r}")
            losses[key] = value
            losses["total_loss"] = losses["total_loss"] + value
        for name, value in aux_out.metrics.items():
            if name in metrics or name in losses:
                raise ValueError(f"auxiliary metric {name!r} is logged twice")
            metrics[name] = torch.as_tensor(value).detach()
    return {**losses, **metrics}


def learn_step(
    model: LSTMAgent,
    aux_losses: Sequence[AuxiliaryLoss],
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    cfg: ImpalaConfig,
) -> dict[str, float]:
    """One learner update on ``batch``: losses, backward, gradient-norm clip, optimizer step.

    Each parameter group's gradient norm is clipped on its own (see :func:`parameter_groups`).
    Returns every loss and metric of :func:`compute_losses` as a float, plus ``grad_norm`` (the
    agent group's, before clipping), ``grad_norm/<group>`` for the other groups, and
    ``episode_starts`` (the number of first frames in the batch's T new steps).
    """
    losses = compute_losses(model, aux_losses, batch, cfg)
    optimizer.zero_grad(set_to_none=True)
    losses["total_loss"].backward()
    metrics = {name: float(value.detach()) for name, value in losses.items()}
    for index, group in enumerate(optimizer.param_groups):
        # Group 0 is the agent's (checkpoints from before the groups were named hold only that one).
        name = "agent" if index == 0 else group.get("name", f"group{index}")
        grad_norm = nn.utils.clip_grad_norm_(group["params"], cfg.grad_norm_clip)
        metrics["grad_norm" if name == "agent" else f"grad_norm/{name}"] = float(grad_norm)
    optimizer.step()
    metrics["episode_starts"] = float((~batch.notdone[1:]).sum())
    return metrics

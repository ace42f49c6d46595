"""The simulation network of the predictive agents (paper, Section 4 "Auxiliary Predictive Losses", Appendix "Agents").

An LSTM with the agent core's shape is started from the agent state at a few random
times ``t`` of each trajectory and unrolled open-loop, fed only the one-hot actions
``a_t .. a_{t+k-1}``; its top-layer hidden state after ``k`` steps, ``s_t^k``, conditions
the prediction of the frame ``x_{t+k}`` (SimCore) or of its embedding ``z_{t+k}`` (CPC|A).
Following SimCore's overshoots (Gregor et al. 2019), each simulation is unrolled once, as far
as the longest offset drawn, and evaluated at a few random offsets ``k`` in ``1..K``, so that
all predictions of a batch go through the prediction loss in one call.

Time conventions (the agent state protocol): ``h[t], c[t]`` are the core state after step
``t``'s input (the frame ``x_t``), from which the action ``actions[t]`` was chosen (the actions
the policy-gradient loss uses, not the core's ``prev_action`` input: ``actions[t] = prev_action[t+1]``);
``notdone[t] == 0`` marks ``x_t`` as the first frame of a new episode (the core's state
was reset before step ``t``).  A target ``x_{t+k}`` is valid when ``t + k`` lies in the
unroll and no episode starts in ``t+1 .. t+k``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

LSTMState = tuple[Tensor, Tensor]


@dataclass(frozen=True)
class SimulationConfig:
    """The simulation network and how overshoots are sampled (paper's table, "Simulation Network")."""

    num_actions: int = 26
    """Discrete actions; the simulation's input is their one-hot encoding."""
    layers: int = 2
    """LSTM layers; equal to the agent core's, whose state starts the simulation."""
    hidden: int = 256
    """Units per LSTM layer; equal to the agent core's."""
    overshoot: int = 16
    """Longest simulation K: offsets k are drawn from 1..K."""
    simulations_per_trajectory: int = 6
    """Start times t drawn per trajectory of the batch (distinct while the unroll is long enough)."""
    evaluations_per_overshoot: int = 2
    """Distinct offsets k drawn per simulation; each gives one prediction."""

    def __post_init__(self) -> None:
        for name in (
            "num_actions",
            "layers",
            "hidden",
            "overshoot",
            "simulations_per_trajectory",
            "evaluations_per_overshoot",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"SimulationConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.evaluations_per_overshoot > self.overshoot:
            raise ValueError(
                f"evaluations_per_overshoot ({self.evaluations_per_overshoot}) exceeds the distinct "
                f"offsets 1..{self.overshoot}"
            )

    @property
    def predictions_per_trajectory(self) -> int:
        """Predictions M per trajectory: simulations times evaluations."""
        return self.simulations_per_trajectory * self.evaluations_per_overshoot


class SimulationOutput(NamedTuple):
    """Simulated states and where their targets are; M = simulations x evaluations per trajectory."""

    states: Tensor
    """``s_t^k``, the simulation's top-layer hidden state after k steps, ``[M, B, hidden]``."""
    start: Tensor
    """The start time t of each prediction, ``[M, B]`` long."""
    offset: Tensor
    """The offset k of each prediction, ``[M, B]`` long, in 1..K."""
    target_time: Tensor
    """``t + k`` clamped to the unroll's last step (the clamped ones are invalid), ``[M, B]`` long."""
    valid: Tensor
    """Whether the target exists in the same episode, ``[M, B]`` bool."""


def _distinct_uniform(
    count: int, high: int, shape: tuple[int, ...], generator: torch.Generator | None, device: torch.device
) -> Tensor:
    """``count`` draws from ``0..high-1`` per element of ``shape``: distinct when ``count <= high``."""
    if count > high:
        return torch.randint(high, (count, *shape), generator=generator, device=device)
    keys = torch.rand((high, *shape), generator=generator, device=device)
    return keys.argsort(dim=0)[:count]


def sample_overshoots(
    steps: int,
    batch: int,
    cfg: SimulationConfig,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
) -> tuple[Tensor, Tensor]:
    """Start times ``[S, B]`` uniform over ``0..T-2`` and offsets ``[E, S, B]`` uniform over ``1..K``.

    Start times are distinct within a trajectory while ``S <= T - 1``; the offsets of one
    simulation are always distinct.  Targets past the unroll are masked later, not avoided,
    so that every state of the unroll is equally likely to start a simulation.
    """
    if steps < 2:
        raise ValueError(f"an unroll of {steps} step(s) has no future frame to predict")
    device = torch.device(device)
    start = _distinct_uniform(cfg.simulations_per_trajectory, steps - 1, (batch,), generator, device)
    offset = 1 + _distinct_uniform(
        cfg.evaluations_per_overshoot, cfg.overshoot, (cfg.simulations_per_trajectory, batch), generator, device
    )
    return start, offset


def target_mask(notdone: Tensor, start: Tensor, offset: Tensor) -> Tensor:
    """Valid targets ``[E, S, B]``: ``t + k < T`` and ``notdone`` is 1 at every step ``t+1 .. t+k``.

    ``notdone`` is ``[T, B]``, ``start`` ``[S, B]`` and ``offset`` ``[E, S, B]``.
    """
    steps = notdone.shape[0]
    # new_episodes[i] counts episode starts at steps 0..i; a start in t+1..t+k changes the count.
    new_episodes = torch.cumsum((notdone == 0).long(), dim=0)  # [T, B]
    target = start.unsqueeze(0) + offset  # [E, S, B]
    inside = target < steps
    columns = torch.arange(notdone.shape[1], device=notdone.device)
    at_start = new_episodes[start, columns]  # [S, B]
    at_target = new_episodes[target.clamp(max=steps - 1), columns]  # [E, S, B]
    return inside & (at_target == at_start.unsqueeze(0))


def gather_time(x: Tensor, time: Tensor) -> Tensor:
    """``x[time[m, b], b]`` for a time-major ``x`` ``[T, B, ...]`` and indices ``[M, B]`` -> ``[M, B, ...]``."""
    return x[time, torch.arange(x.shape[1], device=x.device)]


class SimulationNetwork(nn.Module):
    """The open-loop, action-driven LSTM of both predictive agents."""

    def __init__(self, cfg: SimulationConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or SimulationConfig()
        self.lstm = nn.LSTM(self.cfg.num_actions, self.cfg.hidden, num_layers=self.cfg.layers)

    def simulate(self, state: LSTMState, actions: Tensor) -> Tensor:
        """Unroll from ``state`` (``(h, c)``, each ``[layers, N, hidden]``) on actions ``[K, N]``.

        Returns the top-layer hidden states ``[K, N, hidden]``: row ``k - 1`` is ``s^k``.
        """
        inputs = F.one_hot(actions, self.cfg.num_actions).to(state[0].dtype)  # [K, N, A]
        outputs, _ = self.lstm(inputs, (state[0].contiguous(), state[1].contiguous()))
        return outputs

    def forward(
        self, state: LSTMState, actions: Tensor, notdone: Tensor, generator: torch.Generator | None = None
    ) -> SimulationOutput:
        """Sample overshoots on an unroll and simulate them.

        ``state`` is the agent's per-step ``(h, c)``, each ``[T, layers, B, hidden]``; ``actions``
        ``[T, B]`` long; ``notdone`` ``[T, B]``.  Gradients flow into the agent state.
        """
        h, c = state
        steps, layers, batch, hidden = h.shape
        cfg = self.cfg
        start, offset = sample_overshoots(steps, batch, cfg, generator, h.device)  # [S, B], [E, S, B]
        sims = cfg.simulations_per_trajectory
        columns = torch.arange(batch, device=h.device)
        # Start states, [layers, S * B, hidden], simulation-major like every [S, B] index below.
        h0 = h[start, :, columns].permute(2, 0, 1, 3).reshape(layers, sims * batch, hidden)
        c0 = c[start, :, columns].permute(2, 0, 1, 3).reshape(layers, sims * batch, hidden)
        longest = int(offset.max())
        times = start.unsqueeze(0) + torch.arange(longest, device=h.device).view(-1, 1, 1)  # [K, S, B]
        sim_actions = actions[times.clamp(max=steps - 1), columns].reshape(longest, sims * batch)
        outputs = self.simulate((h0, c0), sim_actions).view(longest, sims, batch, -1)  # [K, S, B, H]
        states = outputs.gather(0, (offset - 1).unsqueeze(-1).expand(-1, -1, -1, outputs.shape[-1]))  # [E, S, B, H]
        valid = target_mask(notdone, start, offset)  # [E, S, B]
        start_e = start.unsqueeze(0).expand_as(offset)
        m = offset.shape[0] * sims
        return SimulationOutput(
            states=states.reshape(m, batch, -1),
            start=start_e.reshape(m, batch),
            offset=offset.reshape(m, batch),
            target_time=(start_e + offset).clamp(max=steps - 1).reshape(m, batch),
            valid=valid.reshape(m, batch),
        )

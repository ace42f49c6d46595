"""Helpers the agents tests share: a tiny network, cut-down ``cpu`` presets and a random batch of unrolls."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import torch

from agents.config import ActorConfig, TrainConfig, preset
from agents.nets import CoreState, NetConfig
from agents.predictive.simcore import SimCoreConfig
from agents.rollout import Batch
from env.actions import NUM_ACTIONS

TINY_NET = NetConfig(
    encoder="conv", embedding_size=16, lstm_size=8, lstm_layers=2, head_size=8, conv_channels=(4, 8, 8)
)
"""A network small enough for a learner step in milliseconds (the heads of ``small_config`` follow it)."""
T, B = 10, 2
"""Unroll length and batch size of ``tiny_config`` and ``random_batch``."""
TINY_UPDATES = 4
"""Updates of a ``tiny_config`` run unless told otherwise."""
SMALL_UPDATES = 3
"""Updates of a ``small_config`` run unless told otherwise."""


def tiny_config(out: Path, agent: str = "lstm", updates: int = TINY_UPDATES) -> TrainConfig:
    """The cpu preset cut down: 1 actor with 2 envs, unrolls of 10, batches of 2."""
    return preset(
        "cpu",
        agent=agent,
        out_dir=str(out),
        impala=replace(preset("cpu").impala, unroll_length=T, batch_size=B),
        actor=ActorConfig(num_actors=1, envs_per_actor=2, num_buffers=8, batch_timeout_seconds=60),
        total_frames=updates * T * B,
    )


def small_config(agent: str, out: Path | str = "unused", updates: int = SMALL_UPDATES) -> TrainConfig:
    """``tiny_config`` with the tiny network (the heads follow it)."""
    return replace(tiny_config(Path(out), agent=agent, updates=updates), net=TINY_NET)


def random_batch(height: int = 36, width: int = 48, seed: int = 0, net: NetConfig = TINY_NET) -> Batch:
    """A batch of ``B`` random unrolls of ``T`` steps; column 0 starts a new episode at step 4."""
    gen = torch.Generator().manual_seed(seed)
    notdone = torch.ones(T + 1, B, dtype=torch.bool)
    notdone[4, 0] = False  # an episode boundary inside the unroll
    return Batch(
        rgb=torch.randint(0, 256, (T + 1, B, height, width, 3), generator=gen, dtype=torch.uint8),
        question=torch.zeros(T + 1, B, 15, dtype=torch.int64),
        answer_id=torch.zeros(T + 1, B, dtype=torch.int64),
        notdone=notdone,
        prev_action=torch.randint(0, NUM_ACTIONS, (T + 1, B), generator=gen),
        prev_reward=(torch.rand(T + 1, B, generator=gen) < 0.3).float(),
        action=torch.randint(0, NUM_ACTIONS, (T + 1, B), generator=gen),
        behaviour_logits=torch.randn(T + 1, B, NUM_ACTIONS, generator=gen),
        initial_state=CoreState(
            torch.randn(net.lstm_layers, B, net.lstm_size, generator=gen),
            torch.randn(net.lstm_layers, B, net.lstm_size, generator=gen),
        ),
    )


def metrics_lines(out: Path) -> list[dict]:
    """The records of a run folder's ``metrics.jsonl``."""
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


def tiny_simcore_config(state_dim: int = 16, **overrides) -> SimCoreConfig:
    """A ConvDRAW small enough for unit tests: 16x12 frames, 3 DRAW steps, 8 hidden and 2 latent channels."""
    base = dict(
        state_dim=state_dim,
        frame_height=12,
        frame_width=16,
        target_downsample=2,
        latent_downsample=2,
        draw_steps=3,
        hidden_channels=8,
        latent_channels=2,
    )
    return SimCoreConfig(**{**base, **overrides})


class EndsEarly(gym.Wrapper):
    """Terminates the episode after ``3 + seed % 3`` steps (the room itself only truncates), so that a batch's
    episodes end at different steps."""

    def reset(self, *, seed=None, options=None):
        self.limit, self.steps = 3 + int(seed) % 3, 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        return obs, reward, terminated or self.steps >= self.limit, truncated, info

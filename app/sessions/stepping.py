"""The agent acting in its room, one step at a time: the only place a session steps the room or the policy.

An :class:`EpisodeStepper` owns the room (a :class:`~env.questions.wrapper.QuestionWrapper` around a
:class:`~env.room_env.RoomEnv`, with its GL context) and the agent's recurrent state, and samples each
action from the policy with a generator seeded by the room's seed, so an episode replays exactly.  It
knows nothing of threads, snapshots or questions: the session thread calls it and publishes what it did.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from agents.nets import ActionSampler, CoreState
from app.agent import InspectedAgent
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv


class EpisodeStart(NamedTuple):
    """A new episode's room, as the question wrapper drew it."""

    seed: int
    level: str
    """The level of the episode's suggested question."""
    question: str
    """The episode's suggested question."""
    objects: tuple
    """The room's objects (:class:`~env.scene.ObjectSpec`), in slot order."""
    visits: int


class StepOutcome(NamedTuple):
    """What one step of the room gave."""

    reward: float
    visits: int
    done: bool
    """The episode ended (terminated or truncated)."""


class EpisodeStepper:
    """The agent's policy in a room of its own: build it, reset it to a seed, step it (on one thread)."""

    def __init__(self, agent: InspectedAgent) -> None:
        self.agent = agent
        self.env = QuestionWrapper(RoomEnv(agent.env_config), qcfg=agent.qcfg)
        self.state: CoreState | None = None
        """The agent's recurrent state after the latest frame."""
        self.rgb: np.ndarray | None = None
        """The latest egocentric frame (H, W, 3) uint8, as the agent saw it."""
        self.episode_return = 0.0
        self._action = 0
        self._sampler: ActionSampler | None = None

    @property
    def room(self) -> RoomEnv:
        return self.env.unwrapped

    @torch.inference_mode()
    def reset(self, seed: int, level: str | None) -> EpisodeStart:
        """Draw the room of ``seed`` (asking ``level``, or a random level) and feed its first frame to the agent."""
        obs, info = self.env.reset(seed=seed, options={"level": level} if level else None)
        self._sampler = ActionSampler(generator=torch.Generator().manual_seed(seed))
        self.episode_return, self._action = 0.0, 0
        self.state = self.agent.model.initial_state(1)
        self._act(obs["rgb"], prev_action=0, prev_reward=0.0, first=True)
        return EpisodeStart(seed, info["level"], info["question"], tuple(info["objects"]), int(info["visits"]))

    @torch.inference_mode()
    def step(self) -> StepOutcome:
        """Take the action sampled at the last frame, then feed the new frame to the agent."""
        obs, reward, terminated, truncated, info = self.env.step(self._action)
        self.episode_return += float(reward)
        self._act(obs["rgb"], prev_action=self._action, prev_reward=float(reward), first=False)
        return StepOutcome(float(reward), int(info["visits"]), bool(terminated or truncated))

    def close(self) -> None:
        """Close the room and its GL context."""
        self.env.close()

    def _act(self, rgb: np.ndarray, prev_action: int, prev_reward: float, first: bool) -> None:
        """Feed one frame to the agent: its new state, and the next action sampled from its policy."""
        step = self.agent.model.act(
            torch.from_numpy(np.ascontiguousarray(rgb)).view(1, *rgb.shape),
            torch.tensor([prev_action]),
            torch.tensor([prev_reward]),
            torch.tensor([first]),
            self.state,
            self._sampler,
        )
        self.state = step.state
        self.rgb = rgb
        self._action = int(step.action)

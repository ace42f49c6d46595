"""The agent acting in its room, one step at a time: the only place a session steps the room or the policy.

An :class:`EpisodeStepper` owns the room (a :class:`~env.questions.wrapper.QuestionWrapper` around a
:class:`~env.room_env.RoomEnv`, with its GL context) and the agent's recurrent state, and samples each
action from the policy with a generator of its own seed (the policy seed; the room's seed unless told another),
so an episode replays exactly from the two seeds and a person's actions.  It
knows nothing of threads, snapshots or questions: the session thread calls it and publishes what it did.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np
import torch

from agents.act import AgentStepper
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
    policy_seed: int
    """The seed of the policy's action sampler this episode."""


class StepOutcome(NamedTuple):
    """What one step of the room gave."""

    reward: float
    visits: int
    done: bool
    """The episode ended (terminated or truncated)."""
    action: int
    """The action the room took (the policy's draw, or the person's)."""


class EpisodeStepper:
    """The agent's policy in a room of its own: build it, reset it to a seed, step it (on one thread).

    The stepping itself is the library's one loop, :class:`agents.act.AgentStepper` with one room and
    ``on_end="stop"`` (the episode's final frame is consumed like any other, as a person watching expects);
    this class only names what the session reads of it.  A new sampler per episode, seeded by the policy seed (the
    room's seed unless given), so an episode replays exactly.
    """

    def __init__(self, agent: InspectedAgent, track_visibility: bool = False) -> None:
        self.agent = agent
        # Tracking visibility (a segmentation render per step, for app.audit) leaves the frames as they are.
        env_config = replace(agent.env_config, track_visibility=True) if track_visibility else agent.env_config
        self.env = QuestionWrapper(RoomEnv(env_config), qcfg=agent.qcfg)
        self._loop: AgentStepper | None = None

    @property
    def room(self) -> RoomEnv:
        return self.env.unwrapped

    @property
    def state(self) -> CoreState | None:
        """The agent's recurrent state after the latest frame."""
        return None if self._loop is None or self._loop.out is None else self._loop.out.state

    @property
    def rgb(self) -> np.ndarray | None:
        """The latest egocentric frame (H, W, 3) uint8, as the agent saw it."""
        return None if self._loop is None else self._loop.obs[0]["rgb"]

    @property
    def visible_pixels(self) -> np.ndarray | None:
        """Each object slot's visible pixels in the latest frame, in a stepper built with ``track_visibility``."""
        if self._loop is None or "visible_pixels" not in self._loop.info[0]:
            return None
        return np.asarray(self._loop.info[0]["visible_pixels"], dtype=np.int64)

    @property
    def episode_return(self) -> float:
        return 0.0 if self._loop is None else float(self._loop.episode_return[0])

    @torch.inference_mode()
    def reset(self, seed: int, level: str | None, policy_seed: int | None = None) -> EpisodeStart:
        """Draw the room of ``seed`` (asking ``level``, or a random level) and feed its first frame to the agent,
        whose actions are drawn from a sampler seeded by ``policy_seed`` (None: ``seed``)."""
        policy_seed = seed if policy_seed is None else policy_seed
        sampler = ActionSampler(generator=torch.Generator().manual_seed(policy_seed))
        self._loop = AgentStepper(self.agent.model, [self.env], sampler, on_end="stop")
        self._loop.reset([seed], {"level": level} if level else None)
        self._loop.act()
        info = self._loop.info[0]
        return EpisodeStart(
            seed, info["level"], info["question"], tuple(info["objects"]), int(info["visits"]), policy_seed
        )

    @torch.inference_mode()
    def step(self, action: int | None = None) -> StepOutcome:
        """Take the action sampled at the last frame (or ``action``, a person's), then feed the new frame to the
        agent; it consumes a person's action as its own (its previous action at the new frame)."""
        if self._loop is None:
            raise RuntimeError("reset() the stepper to a room first")
        (tr,) = self._loop.step(None if action is None else [action])
        return StepOutcome(tr.reward, int(tr.info["visits"]), tr.done, int(self._loop.prev_action[0]))

    def close(self) -> None:
        """Close the room and its GL context."""
        self.env.close()

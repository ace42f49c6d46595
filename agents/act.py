"""One way to step an agent in rooms: observe, forward, pick the actions, step the rooms, handle the episodes' ends.

torchbeast has one ``act`` loop; this is ours.  An :class:`AgentStepper` holds B rooms (gymnasium envs whose
observations carry ``"rgb"``: :class:`~env.room_env.RoomEnv`, optionally in a
:class:`~env.questions.wrapper.QuestionWrapper`) and the agent's recurrent state for them, and alternates two halves:

* :meth:`~AgentStepper.act`: the rooms' current frames go through the agent as one batch
  (:meth:`agents.nets.LSTMAgent.act`, with the previous action and reward, and ``first`` where a frame starts an
  episode), which picks the next actions with the stepper's :class:`~agents.nets.ActionSampler` (a draw from the
  softmax, or the arg-max);
* :meth:`~AgentStepper.step_rooms`: each room takes its action; the rewards and the new frames become the next
  inputs, and a room whose episode ended (``terminated`` or ``truncated``) is handled as ``on_end`` says:

  - ``"reset"``: it starts a new episode at once (seeded by ``reset_seed``), whose first frame is the room's next
    input with ``first`` set -- the training actors;
  - ``"drop"``: it leaves the batch, its last frame was the last one consumed -- evaluation, the post-hoc probe's
    collection, the diagnostics;
  - ``"stop"``: its final frame is consumed like any other, then the stepper stops (:attr:`~AgentStepper.running`
    is False) until :meth:`~AgentStepper.reset` -- a room watched step by step, as the web app's session does.

:meth:`~AgentStepper.step` is one of each (the room's action, then the agent on the new frame); :meth:`run` plays
every room's episode to its end.  What a caller keeps of the loop it reads from the stepper's attributes between
calls (the inputs of the last forward, its :class:`~agents.nets.AgentStep`, the frames' observations and infos) or
records with a :class:`Recorder`, whose ``acted`` runs after every forward and ``stepped`` after every step of the
rooms, before the episodes' ends are handled.

The order of the work (rooms in batch order, one forward per step, one sampler draw per forward) is the order the
callers' own loops had, so their results did not change when they moved here (``tests/agents/test_act_fingerprint.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Literal, NamedTuple

import gymnasium as gym
import numpy as np
import torch

from agents.nets import ActionSampler, AgentStep, CoreState, LSTMAgent

EpisodeEnd = Literal["reset", "drop", "stop"]
EPISODE_ENDS: tuple[EpisodeEnd, ...] = ("reset", "drop", "stop")


class Transition(NamedTuple):
    """What one room returned for its action, and its episode's totals so far (this step included)."""

    env: int
    """The room's index in the stepper's ``envs``."""
    obs: Mapping[str, Any]
    reward: float
    terminated: bool
    truncated: bool
    info: Mapping[str, Any]
    episode_return: float
    """The episode's summed reward up to and including this step."""
    episode_length: int
    """The actions taken in the episode, this one included."""

    @property
    def done(self) -> bool:
        """Whether the episode ended with this step."""
        return self.terminated or self.truncated


class Recorder:
    """What a caller keeps of the loop: override :meth:`acted`, :meth:`stepped` or both (each does nothing here)."""

    def acted(self, stepper: AgentStepper) -> None:
        """After the agent consumed the frames of ``stepper.rows``: ``stepper.out`` holds its output, ``stepper.obs``
        / ``stepper.info`` the frames' observations and infos, ``stepper.t`` their step since the reset."""

    def stepped(self, stepper: AgentStepper, transitions: Sequence[Transition]) -> None:
        """After each room took its action (``transitions[j]`` for batch row j), before the episodes' ends are
        handled: the stepper still describes the frames the actions were picked at (``out``, ``obs``, ``rows``)."""


class AgentStepper:
    """B rooms and the agent's state for them, stepped in lock-step with one forward per step (see the module doc).

    Between calls the stepper describes its current frames, one batch row per room still in the batch:
    ``rows`` (their rooms' indices in ``envs``), ``obs`` / ``info``, the agent's inputs ``rgb`` ``[B, H, W, 3]``,
    ``prev_action`` ``[B]``, ``prev_reward`` ``[B]`` and ``first`` ``[B]``, ``state`` (the core state before these
    frames, ``[layers, B, hidden]`` each), and, once :meth:`act` consumed them, ``out``: the
    :class:`~agents.nets.AgentStep` (actions, logits, values, the state after the frames, embeddings); None before.
    ``t`` counts the steps since :meth:`reset`; ``episode_return`` / ``episode_length`` ``[len(envs)]`` each room's
    current (or, once ended and not reset, last) episode.
    """

    def __init__(
        self,
        model: LSTMAgent,
        envs: Sequence[gym.Env],
        sampler: ActionSampler,
        *,
        on_end: EpisodeEnd = "drop",
        reset_seed: Callable[[int], int | None] | None = None,
        recorders: Iterable[Recorder] = (),
    ) -> None:
        """``reset_seed(i)`` seeds room i's next episode under ``on_end="reset"`` (None: the room's own stream)."""
        if not envs:
            raise ValueError("an AgentStepper needs at least one room")
        if on_end not in EPISODE_ENDS:
            raise ValueError(f"on_end must be one of {', '.join(EPISODE_ENDS)}, got {on_end!r}")
        self.model, self.envs, self.sampler = model, list(envs), sampler
        self.on_end, self.reset_seed, self.recorders = on_end, reset_seed, list(recorders)
        n = len(self.envs)
        self.rows = np.arange(n)
        self.obs: list[Mapping[str, Any]] = []
        self.info: list[Mapping[str, Any]] = []
        self.rgb = torch.zeros(0, dtype=torch.uint8)
        self.prev_action = torch.zeros(n, dtype=torch.long)
        self.prev_reward = torch.zeros(n)
        self.first = torch.ones(n, dtype=torch.bool)
        self.state: CoreState = model.initial_state(n)
        self.out: AgentStep | None = None
        self.t = 0
        self.episode_return = np.zeros(n)
        self.episode_length = np.zeros(n, dtype=np.int64)
        self.stopped = False
        self._started = False

    @property
    def running(self) -> bool:
        """Whether :meth:`step_rooms` may be called: a reset happened, rooms remain and no ``"stop"`` end came."""
        return self._started and self.rows.size > 0 and not self.stopped

    @property
    def action(self) -> torch.Tensor:
        """``[B]`` the actions picked at the current frames (after :meth:`act`)."""
        if self.out is None:
            raise RuntimeError("the current frames are not consumed yet: call act() first")
        return self.out.action

    def reset(self, seeds: Sequence[int | None] | None = None, options: Mapping[str, Any] | None = None) -> None:
        """Start an episode in every room (room i with ``seeds[i]``, all with ``options``) from a fresh agent state;
        call :meth:`act` next to consume the first frames."""
        n = len(self.envs)
        seeds = [None] * n if seeds is None else list(seeds)
        if len(seeds) != n:
            raise ValueError(f"{len(seeds)} seeds for {n} rooms")
        firsts = [
            env.reset(seed=None if s is None else int(s), options=None if options is None else dict(options))
            for env, s in zip(self.envs, seeds, strict=True)
        ]
        self.rows = np.arange(n)
        self.obs, self.info = [obs for obs, _ in firsts], [info for _, info in firsts]
        self.prev_action = torch.zeros(n, dtype=torch.long)
        self.prev_reward = torch.zeros(n)
        self.first = torch.ones(n, dtype=torch.bool)  # every first frame starts an episode
        self.state = self.model.initial_state(n)
        self.out, self.t = None, 0
        self.episode_return, self.episode_length = np.zeros(n), np.zeros(n, dtype=np.int64)
        self.stopped, self._started = False, True

    def act(self) -> AgentStep:
        """The agent consumes the current frames (one batched forward) and picks the rooms' next actions."""
        if not self._started or not self.rows.size:
            raise RuntimeError("no frames to act on: reset() first")
        if self.out is not None:
            raise RuntimeError("the current frames were consumed already: step_rooms() first")
        self.rgb = torch.from_numpy(np.stack([obs["rgb"] for obs in self.obs]))  # [B, H, W, 3]
        self.out = self.model.act(self.rgb, self.prev_action, self.prev_reward, self.first, self.state, self.sampler)
        for recorder in self.recorders:
            recorder.acted(self)
        return self.out

    def step_rooms(self, actions: Sequence[int] | torch.Tensor | None = None) -> list[Transition]:
        """Each room takes its pending action; the new frames become the current ones, ends handled per ``on_end``.

        ``actions`` (one per batch row) replace the sampled ones -- a person driving: the rooms take them, and they
        become the agent's previous actions at the next frames, as its own would have.
        """
        if not self.running:
            raise RuntimeError("the episodes are over: reset() first")
        if actions is not None:
            self._override(actions)
        actions = self.action  # [B]
        transitions = []
        for j, i in enumerate(self.rows):
            obs, reward, terminated, truncated, info = self.envs[i].step(int(actions[j]))
            self.episode_return[i] += float(reward)
            self.episode_length[i] += 1
            ended = bool(terminated), bool(truncated)
            episode = float(self.episode_return[i]), int(self.episode_length[i])
            transitions.append(Transition(int(i), obs, float(reward), *ended, info, *episode))
        for recorder in self.recorders:
            recorder.stepped(self, transitions)
        self._next_frames(transitions)
        return transitions

    def step(self, actions: Sequence[int] | torch.Tensor | None = None) -> list[Transition]:
        """:meth:`step_rooms` (with ``actions`` instead of the sampled ones, if given), then :meth:`act` on the new
        frames where rooms remain (their actions are then ready)."""
        transitions = self.step_rooms(actions)
        if self.rows.size:
            self.act()
        return transitions

    def run(self, seeds: Sequence[int | None] | None = None, options: Mapping[str, Any] | None = None) -> None:
        """Reset, then step until every room's episode ended (``"drop"``) or one did (``"stop"``)."""
        if self.on_end == "reset":
            raise ValueError('run() plays episodes to their end; with on_end="reset" they never end')
        self.reset(seeds, options)
        self.act()
        while self.running:
            self.step()

    def _override(self, actions: Sequence[int] | torch.Tensor) -> None:
        """Replace the sampled actions of ``out`` by ``actions`` (checked: one valid action per batch row)."""
        assert self.out is not None
        chosen = torch.as_tensor(actions, dtype=torch.long).reshape(-1)  # [B]
        n, num_actions = int(self.rows.size), int(self.out.logits.shape[-1])
        if chosen.numel() != n:
            raise ValueError(f"{chosen.numel()} actions for {n} rooms in the batch")
        if bool(((chosen < 0) | (chosen >= num_actions)).any()):
            raise ValueError(f"actions must be in 0..{num_actions - 1}, got {chosen.tolist()}")
        self.out = self.out._replace(action=chosen)

    def _next_frames(self, transitions: Sequence[Transition]) -> None:
        """The rooms' new frames as the agent's next inputs; episodes that ended reset, leave or stop."""
        assert self.out is not None
        self.state, self.prev_action = self.out.state, self.out.action
        self.obs, self.info = [tr.obs for tr in transitions], [tr.info for tr in transitions]
        rewards = [tr.reward for tr in transitions]
        ended = [tr.done for tr in transitions]
        self.out = None
        self.t += 1
        if self.on_end == "reset":
            for j, tr in enumerate(transitions):
                if tr.done:  # the new episode's first frame is the room's next input
                    i = tr.env
                    self.episode_return[i], self.episode_length[i] = 0.0, 0
                    seed = None if self.reset_seed is None else self.reset_seed(i)
                    self.obs[j], self.info[j] = self.envs[i].reset(seed=seed)
            self.first = torch.tensor(ended, dtype=torch.bool)
        elif self.on_end == "drop" and any(ended):  # the rooms whose episode ended leave the batch
            keep = [j for j, end in enumerate(ended) if not end]
            kept = torch.tensor(keep, dtype=torch.long)
            self.state = CoreState(self.state.h[:, kept], self.state.c[:, kept])
            self.prev_action = self.prev_action[kept]
            self.rows = self.rows[keep]
            self.obs, self.info = [self.obs[j] for j in keep], [self.info[j] for j in keep]
            rewards = [rewards[j] for j in keep]
            self.first = torch.zeros(len(keep), dtype=torch.bool)
        else:
            self.stopped = self.on_end == "stop" and any(ended)
            self.first = torch.zeros(len(ended), dtype=torch.bool)
        self.prev_reward = torch.tensor(rewards, dtype=torch.float32)

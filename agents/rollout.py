"""Batched in-process rollouts of a trained agent: N rooms stepped in lock-step, one forward pass per step.

This is what evaluation (:mod:`agents.probing.evaluate`) and the post-hoc probe (:mod:`agents.probing.posthoc`) use to
run an agent: the step loop of the training actors (:class:`agents.act.AgentStepper`), without the
processes and shared memory.  :func:`rollout` plays one episode per seed in ``len(envs)`` rooms at a
time; at every step the still-running rooms' frames go through the agent as one batch
(:meth:`agents.nets.LSTMAgent.act`), the actions are sampled from its softmax (or taken greedily), and
each room is stepped.  A room whose episode ends (``terminated`` or ``truncated``) drops out of the batch
(``on_end="drop"``); the next chunk of seeds starts once every room of the chunk is done.

What is recorded per episode (:class:`Rollout`): the agent's state ``(h, c)`` after it consumed the
episode's last frame -- the frame at which it took its last action; the state an answer is read from
in training and in :func:`agents.probing.evaluate.play_episode` -- and optionally after chosen steps; the
room's objects as they were at that frame (``info["objects"]``: carried objects have moved); the
return, the number of actions, the room seed, and, in a :class:`~env.questions.wrapper.QuestionWrapper`,
the episode's question tokens, answer id and level.

``reader``, a second network, separates what an agent's policy shows from what its state keeps: the acting
agent picks every action, and the reader consumes the same frames, previous actions and rewards; the states
recorded are the reader's.  An untrained network reading a trained agent's episodes gives random features of
the very frames that agent saw (``python -m agents.probe run --reader``).

:mod:`lab.benchmarks.rollout` measures its speed against evaluation's batch-1 loop.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch

from agents.act import AgentStepper, Recorder, Transition
from agents.nets import ActionSampler, CoreState, LSTMAgent
from env.questions.seen import SEEN_PIXELS
from env.scene import ObjectSpec

NEVER_IN_VIEW = -1
"""``Rollout.since_in_view`` of an object never in view (as :data:`agents.probing.recency.NOT_SEEN`)."""


@dataclass
class Rollout:
    """Episodes of :func:`rollout`, in the order of its seeds (N episodes, S recorded steps)."""

    seeds: list[int]
    """Room seed of each episode."""
    h: torch.Tensor
    """``[N, layers, hidden]`` float32: the core's h after it consumed the episode's last frame."""
    c: torch.Tensor
    """``[N, layers, hidden]`` float32: the core's c at the same step."""
    returns: np.ndarray
    """``[N]`` float64: the episode's summed reward."""
    lengths: np.ndarray
    """``[N]`` int64: actions taken (frames consumed) in the episode."""
    objects: list[list[ObjectSpec]]
    """The room's objects at the last consumed frame (``info["objects"]``)."""
    steps: tuple[int, ...] = ()
    """The steps t (0-based frames) whose states are in ``step_h`` / ``step_c``."""
    step_h: torch.Tensor | None = None
    """``[N, S, layers, hidden]``: h after consuming frame ``steps[s]``; NaN where the episode was shorter."""
    step_c: torch.Tensor | None = None
    """``[N, S, layers, hidden]``: c likewise."""
    questions: torch.Tensor | None = None
    """``[N, 15]`` int64 question tokens when the rooms are wrapped in a QuestionWrapper, else None."""
    answer_ids: torch.Tensor | None = None
    """``[N]`` int64 answer ids (QuestionWrapper only)."""
    levels: list[str] | None = None
    """Question level of each episode (QuestionWrapper only)."""
    slots: list[tuple[str, ...]] | None = None
    """The question's slot fillers of each episode (QuestionWrapper only), for :mod:`env.questions.seen`."""
    best_pixels: np.ndarray | None = None
    """``[N, max_objects]`` int64: each object's most visible pixels in one consumed frame of the episode, when the
    rooms track visibility (``EnvConfig.track_visibility``); else None."""
    since_in_view: np.ndarray | None = None
    """``[N, max_objects]`` int64: per object, the frames from the last consumed frame in which it had at least
    :data:`~env.questions.seen.SEEN_PIXELS` visible pixels to the episode's last consumed frame (0: in view at the
    end; :data:`agents.probing.recency.NOT_SEEN`, -1, if never), when the rooms track visibility; else None."""
    reader_h: list[torch.Tensor] = field(default_factory=list)
    """One ``[N, layers, hidden]`` per network of ``readers``: its h after consuming the episode's last frame."""
    reader_c: list[torch.Tensor] = field(default_factory=list)
    """Its c likewise."""

    @property
    def state(self) -> CoreState:
        """The final states in the probe's layout: ``(h, c)`` each ``[layers, N, hidden]``."""
        return CoreState(self.h.transpose(0, 1).contiguous(), self.c.transpose(0, 1).contiguous())


class Follower:
    """A second network reading the episodes an :class:`~agents.act.AgentStepper` plays: :meth:`consume` feeds it
    the frames, previous actions and rewards the acting agent got (one forward); :meth:`drop_ended` drops the rows
    of rooms whose episode ended, as the stepper does, so its batch follows the stepper's.  ``state`` is its core
    state after the current frames, ``embeddings`` their frame embeddings ``[B, E]`` (None before the first)."""

    def __init__(self, network: LSTMAgent, k: int) -> None:
        self.network = network
        self.state: CoreState = network.initial_state(k)
        self.embeddings: torch.Tensor | None = None

    def consume(self, stepper: AgentStepper) -> None:
        inputs = stepper.rgb, stepper.prev_action, stepper.prev_reward, torch.logical_not(stepper.first)
        out = self.network(*(x[None] for x in inputs), self.state)
        self.state, self.embeddings = out.final_state, out.embeddings[0]

    def drop_ended(self, transitions: Sequence[Transition]) -> None:
        keep = [j for j, tr in enumerate(transitions) if not tr.done]
        if len(keep) < len(transitions):
            rows = torch.tensor(keep, dtype=torch.long)
            self.state = CoreState(self.state.h[:, rows], self.state.c[:, rows])


class _Chunk(Recorder):
    """Per-episode outputs of one chunk of episodes, filled as the episodes end (a :class:`~agents.act.Recorder`).

    With a ``reader``, the reader consumes the frames, previous actions and rewards the acting agent got, and its
    states are the ones kept.
    """

    def __init__(self, k: int, recorded: LSTMAgent, step_index: Mapping[int, int], reader: LSTMAgent | None) -> None:
        layers, hidden, steps = recorded.core.num_layers, recorded.core.hidden_size, len(step_index)
        self.h = torch.zeros(k, layers, hidden)
        self.c = torch.zeros(k, layers, hidden)
        self.step_h = torch.full((k, steps, layers, hidden), float("nan"))
        self.step_c = torch.full((k, steps, layers, hidden), float("nan"))
        self.returns = np.zeros(k)
        self.lengths = np.zeros(k, dtype=np.int64)
        self.last: list[tuple[Mapping[str, Any], Mapping[str, Any]] | None] = [None] * k  # (obs, info) consumed last
        self.best_pixels: np.ndarray | None = None  # [k, max_objects], allocated at the first visibility seen
        self.step_index = step_index
        self.read = None if reader is None else Follower(reader, k)

    def see(self, i: int, info: Mapping[str, Any]) -> None:
        """Fold the visible pixels of a consumed frame of episode ``i`` into its best counts."""
        if "visible_pixels" not in info:
            return
        pixels = np.asarray(info["visible_pixels"], dtype=np.int64)
        if self.best_pixels is None:
            self.best_pixels = np.zeros((len(self.lengths), len(pixels)), dtype=np.int64)
        np.maximum(self.best_pixels[i], pixels, out=self.best_pixels[i])

    def kept_state(self, stepper: AgentStepper) -> CoreState:
        """The state recorded after the current frames: the reader's, else the acting agent's."""
        assert stepper.out is not None
        return stepper.out.state if self.read is None else self.read.state

    def acted(self, stepper: AgentStepper) -> None:
        for j, i in enumerate(stepper.rows):
            self.see(int(i), stepper.info[j])
        if self.read is not None:  # the same frames, actions and rewards through the reader's network
            self.read.consume(stepper)
        if stepper.t in self.step_index:
            kept, rows = self.kept_state(stepper), torch.from_numpy(stepper.rows)
            self.step_h[rows, self.step_index[stepper.t]] = kept.h.transpose(0, 1)
            self.step_c[rows, self.step_index[stepper.t]] = kept.c.transpose(0, 1)

    def stepped(self, stepper: AgentStepper, transitions: Sequence[Transition]) -> None:
        kept = self.kept_state(stepper)
        for j, tr in enumerate(transitions):
            if tr.done:
                self.returns[tr.env], self.lengths[tr.env] = tr.episode_return, tr.episode_length
                self.h[tr.env], self.c[tr.env] = kept.h[:, j], kept.c[:, j]
                self.last[tr.env] = stepper.obs[j], stepper.info[j]
        if self.read is not None:
            self.read.drop_ended(transitions)


class _Memory(Recorder):
    """When each object was last in view, and the states of extra networks reading the same episodes.

    ``readers`` each consume the frames, previous actions and rewards the acting agent got, as ``_Chunk``'s one
    reader does; their states after the episode's last consumed frame are kept.  Kept apart from ``_Chunk`` so
    that what it records, and the rollouts pinned by the fingerprint test, do not change.
    """

    def __init__(self, k: int, readers: Sequence[LSTMAgent]) -> None:
        self.k = k
        self.followers = [Follower(reader, k) for reader in readers]
        self.last_in_view: np.ndarray | None = None  # [k, max_objects]: frame index, -1 if never
        self.last_frame = np.full(k, -1, dtype=np.int64)  # the last frame consumed
        self.h = [torch.zeros(k, r.core.num_layers, r.core.hidden_size) for r in readers]
        self.c = [torch.zeros(k, r.core.num_layers, r.core.hidden_size) for r in readers]

    def acted(self, stepper: AgentStepper) -> None:
        for j, i in enumerate(stepper.rows):
            info = stepper.info[j]
            self.last_frame[i] = stepper.t
            if "visible_pixels" not in info:
                continue
            pixels = np.asarray(info["visible_pixels"], dtype=np.int64)
            if self.last_in_view is None:
                self.last_in_view = np.full((self.k, len(pixels)), -1, dtype=np.int64)
            self.last_in_view[i, pixels >= SEEN_PIXELS] = stepper.t
        for follower in self.followers:
            follower.consume(stepper)

    def stepped(self, stepper: AgentStepper, transitions: Sequence[Transition]) -> None:
        for r, follower in enumerate(self.followers):
            for j, tr in enumerate(transitions):
                if tr.done:
                    self.h[r][tr.env], self.c[r][tr.env] = follower.state.h[:, j], follower.state.c[:, j]
            follower.drop_ended(transitions)

    def since_in_view(self) -> np.ndarray | None:
        if self.last_in_view is None:
            return None
        ago = self.last_frame[:, None] - self.last_in_view
        return np.where(self.last_in_view >= 0, ago, NEVER_IN_VIEW)


@torch.no_grad()
def _play_chunk(
    model: LSTMAgent,
    envs: Sequence[gym.Env],
    seeds: Sequence[int],
    options: Mapping[str, Any] | None,
    sampler: ActionSampler,
    step_index: Mapping[int, int],
    reader: LSTMAgent | None = None,
    readers: Sequence[LSTMAgent] = (),
) -> tuple[_Chunk, _Memory]:
    k = len(seeds)
    out = _Chunk(k, model if reader is None else reader, step_index, reader)
    memory = _Memory(k, readers)
    AgentStepper(model, envs[:k], sampler, on_end="drop", recorders=[out, memory]).run(
        [int(s) for s in seeds], dict(options or {})
    )
    return out, memory


def rollout(
    model: LSTMAgent,
    envs: Sequence[gym.Env],
    seeds: Sequence[int],
    *,
    options: Mapping[str, Any] | None = None,
    greedy: bool = False,
    generator: torch.Generator | None = None,
    record_steps: Sequence[int] = (),
    on_episodes: Callable[[int], None] | None = None,
    reader: LSTMAgent | None = None,
    readers: Sequence[LSTMAgent] = (),
) -> Rollout:
    """Play one episode per seed with ``model``'s policy, ``len(envs)`` rooms at a time (see the module doc).

    ``envs`` are rooms of the model's frame size (:class:`~env.room_env.RoomEnv`, optionally wrapped in a
    QuestionWrapper), reset with ``seed`` and ``options`` (e.g. ``{"level": "color"}``) for each episode.
    Actions are sampled from the softmax with ``generator`` (arg-max if ``greedy``).  ``record_steps``
    are frame indices whose states are kept as well; ``on_episodes(n)`` is called as chunks of n finish.
    With a ``reader`` (a network of the same frame size), the states recorded are the reader's as it consumes
    the episodes ``model`` plays (see the module doc); ``readers`` are more such networks, whose final states are
    kept beside (``Rollout.reader_h`` / ``reader_c``), so that several networks read one set of episodes in one go.
    """
    if not envs:
        raise ValueError("rollout needs at least one env")
    steps = tuple(int(s) for s in record_steps)
    if any(s < 0 for s in steps) or len(set(steps)) != len(steps):
        raise ValueError(f"record_steps must be distinct frame indices >= 0, got {list(record_steps)}")
    step_index = {s: i for i, s in enumerate(steps)}
    sampler = ActionSampler(greedy, generator)
    chunks, memories = [], []
    for start in range(0, len(seeds), len(envs)):
        part = seeds[start : start + len(envs)]
        chunk, memory = _play_chunk(model, envs, part, options, sampler, step_index, reader, readers)
        chunks.append(chunk)
        memories.append(memory)
        if on_episodes is not None:
            on_episodes(len(part))
    out = _merge(list(seeds), chunks, steps, model if reader is None else reader)
    since = [m.since_in_view() for m in memories]
    if memories and all(x is not None for x in since):
        out.since_in_view = np.concatenate(since)
    out.reader_h = [torch.cat([m.h[r] for m in memories]) for r in range(len(readers))] if memories else []
    out.reader_c = [torch.cat([m.c[r] for m in memories]) for r in range(len(readers))] if memories else []
    return out


def _merge(seeds: list[int], chunks: list[_Chunk], steps: tuple[int, ...], model: LSTMAgent) -> Rollout:
    last = [pair for chunk in chunks for pair in chunk.last]
    layers, hidden = model.core.num_layers, model.core.hidden_size
    empty = torch.zeros(0, layers, hidden)

    def cat(name: str) -> torch.Tensor:
        return torch.cat([getattr(chunk, name) for chunk in chunks]) if chunks else empty

    asked = bool(last) and all("question" in obs for obs, _ in last)  # type: ignore[misc]
    return Rollout(
        seeds=seeds,
        h=cat("h"),
        c=cat("c"),
        returns=np.concatenate([chunk.returns for chunk in chunks]) if chunks else np.zeros(0),
        lengths=np.concatenate([chunk.lengths for chunk in chunks]) if chunks else np.zeros(0, dtype=np.int64),
        objects=[list(info["objects"]) for _, info in last],  # type: ignore[misc]
        steps=steps,
        step_h=cat("step_h") if steps and chunks else None,
        step_c=cat("step_c") if steps and chunks else None,
        questions=torch.from_numpy(np.stack([np.asarray(obs["question"], dtype=np.int64) for obs, _ in last]))
        if asked
        else None,
        answer_ids=torch.tensor([int(info["answer_id"]) for _, info in last]) if asked else None,
        levels=[str(info["level"]) for _, info in last] if asked else None,
        slots=[tuple(info["slots"]) for _, info in last] if asked and all("slots" in i for _, i in last) else None,
        best_pixels=np.concatenate([chunk.best_pixels for chunk in chunks])
        if chunks and all(chunk.best_pixels is not None for chunk in chunks)
        else None,
    )


class Batch(NamedTuple):
    """B unrolls of T + 1 steps, time-major (see the module docstring for what each slot holds)."""

    rgb: torch.Tensor  # [T+1, B, H, W, 3] uint8
    question: torch.Tensor  # [T+1, B, MAX_QUESTION_TOKENS] int64
    answer_id: torch.Tensor  # [T+1, B] int64
    notdone: torch.Tensor  # [T+1, B] bool
    prev_action: torch.Tensor  # [T+1, B] int64
    prev_reward: torch.Tensor  # [T+1, B] float32
    action: torch.Tensor  # [T+1, B] int64
    behaviour_logits: torch.Tensor  # [T+1, B, A] float32
    initial_state: CoreState  # h, c each [lstm_layers, B, lstm_size]
    extra_question: torch.Tensor | None = None  # [T+1, B, K, MAX_QUESTION_TOKENS] int64, or None (K = 0)
    extra_answer_id: torch.Tensor | None = None  # [T+1, B, K] int64, or None
    question_seen: torch.Tensor | None = None  # [T+1, B] bool: the question's objects seen by then, or None
    extra_question_seen: torch.Tensor | None = None  # [T+1, B, K] bool, or None

    @property
    def frames(self) -> int:
        """New frames in the batch, T x B (slot T is the next unroll's slot 0)."""
        return (self.rgb.shape[0] - 1) * self.rgb.shape[1]

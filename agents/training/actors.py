"""IMPALA actors (Espeholt et al. 2018; paper, Appendix A "Importance Weighted Actor-Learner Architecture").

Actors run the behaviour policy in the room and hand unrolls to the learner.  The learner
sees them only through :class:`ActorPool` (``start`` / ``next_batch`` / ``update_weights`` /
``episode_stats`` / ``close``), so that actors on other machines (Ray) can replace
:class:`ProcessActorPool` without touching the learner.

:class:`ProcessActorPool` is the 2-core layout of monobeast and Sample Factory: actor
processes started with ``spawn``, one torch thread each, each stepping ``envs_per_actor``
rooms in-process with one batched, gradient-free forward pass over them (:class:`agents.act.AgentStepper`,
which starts a new episode wherever one ends), through a copy of
the model in shared memory that the learner overwrites after each update (actors may read
it mid-copy; V-trace corrects for the lag as for any stale policy).  Unrolls are written
into shared-memory slots, one env's unroll per slot, passed by index through a free and a
full queue.

Rollout layout (slot t = 0..T of an unroll; slot T is repeated as slot 0 of the env's next
unroll, the torchbeast convention):

* ``rgb[t]`` frame x_t; ``question[t]`` / ``answer_id[t]`` the episode's question tokens and
  answer id (zeros and -1 without the QuestionWrapper) -- stored for the QA probe, never fed
  to the policy; with the probe's many-questions mode also ``extra_question[t]`` / ``extra_answer_id[t]``,
  the K more questions of the episode's room (``[K, 15]`` / ``[K]``, -1 ids for unfilled slots);
  with ``AuxiliaryConfig.qa_seen_steps`` also ``question_seen[t]`` (``extra_question_seen[t]`` ``[K]``): whether
  the question's objects were seen in the episode up to x_t;
* ``notdone[t]`` False where x_t is the first frame of an episode (an actor's first included);
* ``prev_action[t]`` / ``prev_reward[t]`` the action that led to x_t and the reward it earned,
  the model's inputs at x_t; so ``prev_reward[t + 1]`` is the reward r_t of ``action[t]``;
* ``action[t]`` / ``behaviour_logits[t]`` the action sampled at x_t and the logits it came from;
* ``initial_h`` / ``initial_c`` the core state before the agent consumed x_0.
"""

from __future__ import annotations

import copy
import multiprocessing
import queue
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple, Protocol

import gymnasium as gym
import numpy as np
import torch

from agents.act import AgentStepper
from agents.config import TrainConfig
from agents.nets import ActionSampler, CoreState, LSTMAgent
from agents.rollout import Batch
from env.actions import NUM_ACTIONS
from env.config import EnvConfig
from env.questions.vocab import MAX_QUESTION_TOKENS

_POLL_SECONDS = 0.2  # how often blocked actors and learner look for a stop, a dead peer or an error


class EpisodeStats(NamedTuple):
    """One finished episode of one actor."""

    actor: int
    episode_return: float
    length: int


class ActorError(RuntimeError):
    """An actor died or raised; the message carries its traceback."""


class ActorPool(Protocol):
    """What the learner needs from its actors, wherever they run."""

    def start(self) -> None:
        """Start collecting unrolls."""

    def next_batch(self, batch_size: int) -> Batch:
        """The next ``batch_size`` unrolls; raises :class:`ActorError` or ``TimeoutError`` rather than hang."""

    def update_weights(self, state_dict: Mapping[str, torch.Tensor]) -> None:
        """Make the actors act with these weights from their next step on."""

    def episode_stats(self) -> list[EpisodeStats]:
        """Episodes finished since the last call."""

    def close(self) -> None:
        """Stop every actor and free its resources; safe to call twice."""


@dataclass(frozen=True)
class RolloutSpec:
    """Shapes of one slot of the rollout buffers."""

    unroll_length: int
    height: int
    width: int
    lstm_layers: int
    lstm_size: int
    num_actions: int = NUM_ACTIONS
    question_tokens: int = MAX_QUESTION_TOKENS
    extra_questions: int = 0
    """K more questions per episode for the probe (:class:`env.questions.wrapper.QuestionWrapper`); 0: none."""
    question_seen: bool = False
    """Carry ``question_seen`` (and ``extra_question_seen``): whether each step's question was seen so far."""

    def shapes(self) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
        """Name -> (shape, dtype) of one env's unroll."""
        steps = self.unroll_length + 1
        state = ((self.lstm_layers, self.lstm_size), torch.float32)
        extra = {}
        if self.extra_questions:
            k = self.extra_questions
            extra = {
                "extra_question": ((steps, k, self.question_tokens), torch.int64),
                "extra_answer_id": ((steps, k), torch.int64),
            }
        if self.question_seen:
            extra["question_seen"] = ((steps,), torch.bool)
            if self.extra_questions:
                extra["extra_question_seen"] = ((steps, self.extra_questions), torch.bool)
        return {
            "rgb": ((steps, self.height, self.width, 3), torch.uint8),
            "question": ((steps, self.question_tokens), torch.int64),
            "answer_id": ((steps,), torch.int64),
            "notdone": ((steps,), torch.bool),
            "prev_action": ((steps,), torch.int64),
            "prev_reward": ((steps,), torch.float32),
            "action": ((steps,), torch.int64),
            "behaviour_logits": ((steps, self.num_actions), torch.float32),
            "initial_h": state,
            "initial_c": state,
            **extra,
        }


def allocate_buffers(spec: RolloutSpec, num_buffers: int, shared: bool = True) -> dict[str, torch.Tensor]:
    """Zeroed tensors ``[num_buffers, *shape]`` for every entry of ``spec.shapes()``, in shared memory if ``shared``."""
    buffers = {name: torch.zeros((num_buffers, *shape), dtype=dtype) for name, (shape, dtype) in spec.shapes().items()}
    return {name: buf.share_memory_() for name, buf in buffers.items()} if shared else buffers


def batch_from_slots(slots: Mapping[str, torch.Tensor]) -> Batch:
    """B unrolls in the slot layout (``[B, *shape]`` per name of ``RolloutSpec.shapes()``) as a time-major
    :class:`Batch` (a copy: the slots can then be reused)."""
    parts = {name: slot.transpose(0, 1).contiguous() for name, slot in slots.items()}  # [T+1, B, ...]
    state = CoreState(parts.pop("initial_h"), parts.pop("initial_c"))  # [layers, B, hidden]
    return Batch(**parts, initial_state=state)


def gather_batch(buffers: Mapping[str, torch.Tensor], indices: Sequence[int]) -> Batch:
    """Copy the unrolls in slots ``indices`` into a time-major :class:`Batch` (the slots can then be reused)."""
    idx = torch.as_tensor(indices, dtype=torch.long)
    return batch_from_slots({name: buf[idx] for name, buf in buffers.items()})


def make_env(env_cfg: EnvConfig, questions: bool, extra_questions: int = 0) -> gym.Env:
    """A room of ``env_cfg``, wrapped in the QuestionWrapper (with ``extra_questions``) when ``questions``."""
    from env.questions.wrapper import QuestionWrapper
    from env.room_env import RoomEnv

    room = RoomEnv(env_cfg)
    return QuestionWrapper(room, extra_questions=extra_questions) if questions else room


@dataclass(frozen=True)
class ActorSetup:
    """What an actor process needs besides the model, the buffers and the queues."""

    env_cfg: EnvConfig
    questions: bool
    num_envs: int
    unroll_length: int
    seed: tuple[int, ...]
    extra_questions: int = 0


class ActorLoop:
    """One actor's rooms, stepped by an :class:`~agents.act.AgentStepper` that starts a new episode wherever one ends,
    and the questions of their current episodes; the stepper's current step is the pending slot of the unrolls."""

    def __init__(self, actor_id: int, setup: ActorSetup, model: LSTMAgent, stats: Any) -> None:
        self.actor_id, self.model, self.stats = actor_id, model, stats
        n = setup.num_envs
        seeds = np.random.SeedSequence([*setup.seed, actor_id]).generate_state(n + 1)
        sampler = ActionSampler(generator=torch.Generator().manual_seed(int(seeds[-1])))
        self.envs = [make_env(setup.env_cfg, setup.questions, setup.extra_questions) for _ in range(n)]
        self.stepper = AgentStepper(model, self.envs, sampler, on_end="reset")
        self.stepper.reset([int(seed) for seed in seeds[:n]])
        self.question = torch.zeros(n, MAX_QUESTION_TOKENS, dtype=torch.int64)
        self.answer_id = torch.full((n,), -1, dtype=torch.int64)
        k = setup.extra_questions if setup.questions else 0
        self.extra_question = torch.zeros(n, k, MAX_QUESTION_TOKENS, dtype=torch.int64) if k else None
        self.extra_answer_id = torch.full((n, k), -1, dtype=torch.int64) if k else None
        # Whether the question's objects were seen so far; True where the room does not track visibility.
        self.question_seen = torch.ones(n, dtype=torch.bool)
        self.extra_question_seen = torch.ones(n, k, dtype=torch.bool) if k else None
        self._set_questions()
        self.stepper.act()  # the policy sees frames, previous action and reward only

    def _set_questions(self) -> None:
        """The current frames' questions (every room is a batch row: its episodes never leave the batch)."""
        for i, (obs, info) in enumerate(zip(self.stepper.obs, self.stepper.info, strict=True)):
            if "question" in obs:
                self.question[i] = torch.from_numpy(np.asarray(obs["question"]))
                self.answer_id[i] = int(info["answer_id"])
            if self.extra_question is not None:
                self.extra_question[i] = torch.from_numpy(np.asarray(info["extra_question_tokens"]))
                self.extra_answer_id[i] = torch.from_numpy(np.asarray(info["extra_answer_ids"]))
            self.question_seen[i] = bool(info.get("question_seen", True))
            if self.extra_question_seen is not None and "extra_question_seen" in info:
                self.extra_question_seen[i] = torch.from_numpy(np.asarray(info["extra_question_seen"], dtype=bool))

    def step(self) -> None:
        """Take the pending actions (a room whose episode ended starts a new one, its first frame with notdone
        False) and sample the next ones."""
        for tr in self.stepper.step_rooms():
            if tr.done:
                self.stats.put(("episode", EpisodeStats(self.actor_id, tr.episode_return, tr.episode_length)))
        self._set_questions()
        self.stepper.act()

    def write(self, buffers: Mapping[str, torch.Tensor], idx: torch.Tensor, t: int) -> None:
        """Store the pending step as slot ``t`` of the unrolls in slots ``idx`` (one per env)."""
        s = self.stepper
        assert s.out is not None, "the pending step is acted on at once"
        slot = {
            "rgb": s.rgb,
            "question": self.question,
            "answer_id": self.answer_id,
            "notdone": torch.logical_not(s.first),
            "prev_action": s.prev_action,
            "prev_reward": s.prev_reward,
            "action": s.out.action,
            "behaviour_logits": s.out.logits,
        }
        for name, value in slot.items():
            buffers[name][idx, t] = value
        if self.extra_question is not None:
            buffers["extra_question"][idx, t] = self.extra_question
            buffers["extra_answer_id"][idx, t] = self.extra_answer_id
        if "question_seen" in buffers:
            buffers["question_seen"][idx, t] = self.question_seen
        if "extra_question_seen" in buffers and self.extra_question_seen is not None:
            buffers["extra_question_seen"][idx, t] = self.extra_question_seen

    def unroll(self, buffers: Mapping[str, torch.Tensor], idx: torch.Tensor, length: int, stop: Any) -> bool:
        """Write one unroll of ``length`` + 1 steps per env; False if ``stop`` was set part-way."""
        buffers["initial_h"][idx] = self.stepper.state.h.transpose(0, 1)  # [N, layers, hidden]: before slot 0
        buffers["initial_c"][idx] = self.stepper.state.c.transpose(0, 1)
        self.write(buffers, idx, 0)
        for t in range(1, length + 1):
            if stop.is_set():
                return False
            self.step()
            self.write(buffers, idx, t)
        return True

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _next_free(free_queue: Any, stop: Any) -> int | None:
    """A free slot index, or None once stopped, sent the sentinel, or orphaned by the learner's death."""
    parent = multiprocessing.parent_process()
    while not stop.is_set() and (parent is None or parent.is_alive()):
        try:
            return free_queue.get(timeout=_POLL_SECONDS)
        except queue.Empty:
            continue
    return None


def run_actor(
    actor_id: int,
    setup: ActorSetup,
    model: LSTMAgent,
    buffers: Mapping[str, torch.Tensor],
    queues: tuple[Any, Any, Any],
    stop: Any,
) -> None:
    """Body of an actor process: fill free slots with unrolls until stopped; errors go to the stats queue."""
    torch.set_num_threads(1)
    free_queue, full_queue, stats = queues
    full_queue.cancel_join_thread()  # never block this process's exit on a learner that stopped reading
    stats.cancel_join_thread()
    loop = None
    try:
        loop = ActorLoop(actor_id, setup, model, stats)
        while True:
            indices = [_next_free(free_queue, stop) for _ in range(setup.num_envs)]
            if any(i is None for i in indices):
                return
            if not loop.unroll(buffers, torch.tensor(indices), setup.unroll_length, stop):
                return
            for i in indices:
                full_queue.put(i)
    except Exception:  # noqa: BLE001 - reported to the learner, which raises it
        stats.put(("error", actor_id, traceback.format_exc()))
    finally:
        if loop is not None:
            loop.close()


class ProcessActorPool:
    """Actor processes on this machine, sharing rollout slots and the model's weights with the learner."""

    def __init__(
        self,
        model: LSTMAgent,
        spec: RolloutSpec,
        setup: ActorSetup,
        num_actors: int,
        num_buffers: int,
        batch_timeout_seconds: float = 300.0,
    ) -> None:
        if setup.unroll_length != spec.unroll_length:
            raise ValueError(f"unroll lengths differ: setup {setup.unroll_length}, spec {spec.unroll_length}")
        self.setup, self.num_actors, self.num_buffers = setup, num_actors, num_buffers
        self.batch_timeout_seconds = batch_timeout_seconds
        self._ctx = torch.multiprocessing.get_context("spawn")
        self.model = copy.deepcopy(model).cpu().share_memory()  # the actors act on CPU, wherever the learner is
        self.buffers = allocate_buffers(spec, num_buffers)
        self._free, self._full, self._stats = self._ctx.Queue(), self._ctx.Queue(), self._ctx.Queue()
        self._stop = self._ctx.Event()
        self.processes: list[Any] = []
        self._episodes: list[EpisodeStats] = []
        self._closed = False

    def start(self) -> None:
        """Spawn the actor processes (daemons, so they never outlive the learner) and hand out every slot."""
        if self.processes:
            raise RuntimeError("ProcessActorPool.start() called twice")
        for i in range(self.num_buffers):
            self._free.put(i)
        queues = (self._free, self._full, self._stats)
        for actor_id in range(self.num_actors):
            args = (actor_id, self.setup, self.model, self.buffers, queues, self._stop)
            process = self._ctx.Process(target=run_actor, args=args, daemon=True, name=f"actor-{actor_id}")
            process.start()
            self.processes.append(process)

    def next_batch(self, batch_size: int) -> Batch:
        """The next ``batch_size`` full slots as a :class:`Batch`; the slots go back to the actors at once."""
        if batch_size + self.num_actors * self.setup.num_envs > self.num_buffers:
            raise ValueError(f"{self.num_buffers} slots cannot feed batches of {batch_size} without deadlock")
        waited, indices = 0.0, []
        while len(indices) < batch_size:
            try:
                indices.append(self._full.get(timeout=_POLL_SECONDS))
                continue
            except queue.Empty:
                waited += _POLL_SECONDS
            self._drain_stats()
            self._check_alive()
            if waited > self.batch_timeout_seconds:
                raise TimeoutError(f"no batch of {batch_size} unrolls within {self.batch_timeout_seconds} s")
        batch = gather_batch(self.buffers, indices)
        for i in indices:
            self._free.put(i)
        return batch

    def update_weights(self, state_dict: Mapping[str, torch.Tensor]) -> None:
        """Copy the learner's weights into the shared model, in place."""
        self.model.load_state_dict(state_dict)

    def episode_stats(self) -> list[EpisodeStats]:
        """Episodes finished since the last call (raises :class:`ActorError` if an actor failed)."""
        self._drain_stats()
        episodes, self._episodes = self._episodes, []
        return episodes

    def _drain_stats(self) -> None:
        while True:
            try:
                message = self._stats.get_nowait()
            except queue.Empty:
                return
            if message[0] == "error":
                raise ActorError(f"actor {message[1]} failed:\n{message[2]}")
            self._episodes.append(message[1])

    def _check_alive(self) -> None:
        for process in self.processes:
            if not process.is_alive():
                self._drain_stats()  # its traceback, if it sent one
                raise ActorError(f"{process.name} exited with code {process.exitcode}")

    def close(self, timeout: float = 10.0) -> None:
        """Stop the actors (event and sentinels), join them, terminate stragglers; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        for _ in self.processes:
            self._free.put(None)
        for process in self.processes:
            process.join(timeout)
        for process in self.processes:
            if process.is_alive():
                process.kill()
                process.join(timeout)
        for q in (self._free, self._full, self._stats):
            q.cancel_join_thread()
            q.close()

    def __enter__(self) -> ProcessActorPool:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def rollout_setup(
    cfg: TrainConfig, env_cfg: EnvConfig, num_envs: int, seed: tuple[int, ...]
) -> tuple[RolloutSpec, ActorSetup]:
    """The run's rollout-buffer slot shapes and an actor's setup for ``num_envs`` rooms seeded by ``seed``."""
    extra = cfg.auxiliary.qa_extra_questions if cfg.questions else 0
    seen = cfg.questions and cfg.auxiliary.qa_seen_steps
    if seen:  # the rooms count each object's visible pixels so the probe can be asked where it has seen
        env_cfg = replace(env_cfg, track_visibility=True, visibility_every=cfg.auxiliary.qa_seen_every)
    spec = RolloutSpec(
        cfg.impala.unroll_length,
        env_cfg.height,
        env_cfg.width,
        cfg.net.lstm_layers,
        cfg.net.lstm_size,
        extra_questions=extra,
        question_seen=seen,
    )
    setup = ActorSetup(env_cfg, cfg.questions, num_envs, cfg.impala.unroll_length, seed=seed, extra_questions=extra)
    return spec, setup

"""Sessions: one episode of the agent in the room per client, run off the event loop.

A :class:`Session` owns a room (and its GL context) in its own thread, which steps the room
and the agent's policy at the session's speed and publishes a :class:`Snapshot` after every
step: the egocentric view and the top-down map as JPEG, the counters and the agent's
recurrent state, and the probe's answers to the question the session follows with their
timeline (:mod:`app.live`).  The probe answers other questions on the latest snapshot's state
(:meth:`Session.answer`) from any thread.  The :class:`SessionManager` enforces the session
limit (a compare group of 2 or 3 agents in the same room takes one slot per agent), reaps idle
sessions and joins every thread on shutdown.
"""

from __future__ import annotations

import io
import logging
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
import torch
from PIL import Image

from agents.nets import ActionSampler, CoreState
from app.agent import InspectedAgent, ProbeKind
from app.knowledge import ObjectQuestions, knowledge, object_questions
from app.live import LiveAnswers, QuestionTracker
from app.settings import MIN_STEPS_PER_SECOND, ServerSettings
from app.suggestions import no_answer_reason
from env.questions.generate import match_question
from env.questions.templates import LEVELS
from env.questions.vocab import normalise
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv
from env.scene import ObjectSpec

ACTIONS = ("play", "pause", "step", "restart", "new_room")
COMPARE_SIZES = (2, 3)
"""How many agents a compare group holds."""
START_TIMEOUT_SECONDS = 60.0
FEATURES = ("hd", "knowledge")
"""Per-step work a session does only while someone wants it: the HD camera and the knowledge of every object."""
WANTED_SECONDS = 10.0
"""A REST request for a feature keeps it computed after every step this long (a stream client: while it is on)."""
log = logging.getLogger(__name__)


class SessionLimitError(RuntimeError):
    """Every session slot is taken."""


@dataclass(frozen=True)
class RoomPose:
    """Where the agent and the objects are after a step (for 3D views; privileged, never shown to the agent)."""

    agent_position: tuple[float, float]
    """The agent's (x, y) on the floor, metres."""
    agent_yaw: float
    """Heading, degrees (0 looks along +x)."""
    agent_pitch: float
    """Camera pitch, degrees (negative looks down)."""
    object_poses: np.ndarray
    """(n, 7): each object's shape-frame position, then quaternion (w, x, y, z); a held object moves."""
    held: int
    """Slot of the held object, -1 for none."""
    trajectory: np.ndarray
    """(steps + 1, 2): the agent's (x, y) path this episode."""


@dataclass(frozen=True)
class Snapshot:
    """What a session shows after one step (immutable: handed between threads as is)."""

    version: int
    episode: int
    step: int
    reward: float
    episode_return: float
    visits: int
    done: bool
    seed: int
    level: str
    suggested_question: str
    ego_jpeg: bytes
    map_jpeg: bytes
    state: CoreState
    objects: tuple[ObjectSpec, ...]
    pose: RoomPose | None = None
    live: LiveAnswers | None = None
    rgb: np.ndarray | None = None
    """The egocentric frame as the agent saw it (H, W, 3) uint8, not upscaled (for recordings)."""
    ego_hd_jpeg: bytes | None = None
    """The agent's camera rendered at display resolution (``hd_width`` wide), while someone wants it."""
    best_pixels: np.ndarray | None = None
    """(n,) each object's most visible pixels in one frame so far this episode (the seen-object protocol)."""
    knowledge: dict | None = None
    """What the probe knows of each object (:func:`app.knowledge.knowledge`), while someone wants it."""


def encode_jpeg(rgb: np.ndarray, quality: int, scale: int = 1) -> bytes:
    """JPEG bytes of an (H, W, 3) uint8 image, upscaled ``scale`` times with nearest-neighbour pixels."""
    if scale > 1:
        rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


class Session:
    """One episode at a time of the shared agent in a room of its own, stepped by its own thread."""

    def __init__(
        self,
        session_id: str,
        agent: InspectedAgent,
        settings: ServerSettings,
        seed: int,
        level: str | None,
        group: str | None = None,
    ) -> None:
        if level is not None and level not in LEVELS:
            raise ValueError(f"unknown level {level!r}; choose one of {', '.join(LEVELS)}")
        self.id = session_id
        self.token = secrets.token_urlsafe(16)
        """The capability every request about this session must present (:mod:`app.deps`)."""
        self.agent = agent
        self.settings = settings
        self.level = level
        self.seed = seed
        self.group = group
        self.question = QuestionTracker()
        self.created = time.time()
        self.last_active = time.monotonic()
        self.stream_clients = 0
        self._cond = threading.Condition()
        self._commands: deque[str] = deque()
        self._playing = settings.start_playing
        self._speed = settings.steps_per_second
        self._stop = False
        self._working = False
        self._snapshot: Snapshot | None = None
        self._listeners: list[Callable[[], None]] = []
        self._close_hooks: list[Callable[[], None]] = []
        self._ended = False
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._rng = np.random.default_rng(seed)
        self._truth_cache: dict[tuple[int, str], str | None] = {}
        self._reason_cache: dict[tuple[int, str], str | None] = {}
        self._auto_next = settings.auto_next
        self._done_at: float | None = None
        # The post-hoc probe answers where the agent ships one: it is the probe Table 2 scores, trained for
        # thousands of updates on the frozen agent, where the online one had a run's few hundred.
        self._probe: ProbeKind = "posthoc" if "posthoc" in agent.probe_kinds else "online"
        self._wanted = dict.fromkeys(FEATURES, 0)  # stream clients that want each feature
        self._wanted_until = dict.fromkeys(FEATURES, 0.0)  # and until when a REST request wants it
        self._best = np.zeros(0, np.int64)
        self._seen_from: int | None = None
        self._object_questions: ObjectQuestions | None = None
        self._thread = threading.Thread(target=self._run, name=f"session-{session_id}", daemon=True)

    # ------------------------------------------------------------------ control (any thread)
    def start(self) -> None:
        """Start the thread and wait for the first frame; re-raises an error of the room's start-up."""
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_SECONDS):
            self.close()
            raise RuntimeError(f"session {self.id} did not start within {START_TIMEOUT_SECONDS:.0f} s")
        if self._error is not None:
            self._thread.join()
            raise self._error

    def control(
        self, action: str | None, speed: float | None = None, auto_next: bool | None = None, probe: str | None = None
    ) -> None:
        """Apply ``play`` / ``pause`` / ``step`` / ``restart`` / ``new_room`` (None: none), and a new speed
        (steps/s), rolling on to a new room after an episode (``auto_next``) and the probe, each if given."""
        if action is not None and action not in ACTIONS:
            raise ValueError(f"unknown action {action!r}; choose one of {', '.join(ACTIONS)}")
        if speed is not None and not MIN_STEPS_PER_SECOND <= speed <= self.settings.max_steps_per_second:
            raise ValueError(
                f"speed must be in [{MIN_STEPS_PER_SECOND:g}, {self.settings.max_steps_per_second:g}] steps per second"
            )
        if probe is not None and probe not in self.agent.probe_kinds:
            kinds = ", ".join(self.agent.probe_kinds)
            raise ValueError(f"agent {self.agent.name!r} has no {probe!r} probe; choose {kinds}")
        if probe is not None and probe != self._probe:
            self._probe = probe  # type: ignore[assignment]
            self.question.new_episode()  # the timeline restarts: its points were the other probe's
            self._queue("question")
        if auto_next is not None:
            with self._cond:
                self._auto_next = bool(auto_next)
        self.touch()
        with self._cond:
            if speed is not None:
                self._speed = float(speed)
            done = self._snapshot is not None and self._snapshot.done
            if action is None:  # settings only
                self._cond.notify_all()
            elif action == "play":
                self._playing = True
                if done:  # playing a finished episode starts the next room
                    self._commands.append("new_room")
            elif action == "pause":
                self._playing = False
            else:
                if action == "step":
                    self._playing = False
                self._commands.append("new_room" if action == "step" and done else action)
            self._cond.notify_all()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Wait until every queued command has been applied (or the session stopped); False on timeout."""
        with self._cond:
            return self._cond.wait_for(
                lambda: self._stop or not self._thread.is_alive() or not (self._commands or self._working), timeout
            )

    def snapshot(self) -> Snapshot:
        """The latest published snapshot."""
        with self._cond:
            assert self._snapshot is not None, "start() publishes the first snapshot"
            return self._snapshot

    def status(self) -> dict[str, object]:
        """A JSON summary of the session."""
        snap = self.snapshot()
        with self._cond:
            playing, speed = self._playing and not snap.done, self._speed
        return {
            "id": self.id,
            "seed": snap.seed,
            "level": snap.level,
            "suggested_question": snap.suggested_question,
            "episode": snap.episode,
            "step": snap.step,
            "episode_steps": self.agent.env_config.episode_steps,
            "reward": snap.reward,
            "episode_return": snap.episode_return,
            "visits": snap.visits,
            "done": snap.done,
            "playing": playing,
            "speed": speed,
            "stream_clients": self.stream_clients,
            "untrained": not self.agent.trained,
            "agent": self.agent.name,
            "group": self.group,
            "auto_next": self._auto_next,
            "next_episode_in": self._next_episode_in(snap),
            "probe": self._probe,
        }

    def _next_episode_in(self, snap: Snapshot) -> float | None:
        """Seconds until a finished, playing episode rolls on to a new room; None when it will not by itself."""
        with self._cond:
            if not (snap.done and self._playing and self._auto_next and self._done_at is not None):
                return None
            return round(max(0.0, self._done_at + self.settings.auto_next_pause_seconds - time.monotonic()), 2)

    @property
    def probe(self) -> ProbeKind:
        """The probe answering this session's questions (``posthoc`` where the agent ships one, else ``online``)."""
        return self._probe

    def want(self, feature: str, on: bool = True) -> None:
        """A stream client starts (``on``) or stops wanting ``feature`` (:data:`FEATURES`) after every step."""
        with self._cond:
            self._wanted[feature] = max(0, self._wanted[feature] + (1 if on else -1))
        if on:
            self._queue(f"want_{feature}")  # the current snapshot gets it at once

    def keep(self, feature: str) -> bool:
        """Compute ``feature`` after every step for :data:`WANTED_SECONDS` from now, and for the latest snapshot
        soon if it lacks it (without waiting); True if it had it."""
        with self._cond:
            self._wanted_until[feature] = time.monotonic() + WANTED_SECONDS
        snap = self.snapshot()
        has = getattr(snap, "ego_hd_jpeg" if feature == "hd" else "knowledge") is not None
        if not has:
            self._queue(f"want_{feature}")
        return has

    def request(self, feature: str, timeout: float = 10.0) -> Snapshot:
        """The latest snapshot with ``feature`` computed (now, if it lacks it), and it kept for a while."""
        if not self.keep(feature):
            self.wait_idle(timeout)
        return self.snapshot()

    def wants(self, feature: str) -> bool:
        """Whether ``feature`` is computed after every step now."""
        with self._cond:
            return self._wanted[feature] > 0 or time.monotonic() < self._wanted_until[feature]

    def answer(self, question_ids: np.ndarray, snap: Snapshot | None = None) -> list[tuple[str, float]]:
        """The probe's top 5 on the agent's current state (or on ``snap``'s)."""
        self.touch()
        return self.agent.answer((snap or self.snapshot()).state, question_ids, probe=self._probe)

    def ground_truth(self, text: str, snap: Snapshot | None = None) -> str | None:
        """The correct answer of a template question in this room, None if it is none or ambiguous here."""
        snap = snap or self.snapshot()
        key = (snap.episode, normalise(text))
        if key not in self._truth_cache:
            if len(self._truth_cache) > 256:
                self._truth_cache.clear()
            q = match_question(text, snap.objects, self.agent.qcfg)
            self._truth_cache[key] = None if q is None else q.answer
        return self._truth_cache[key]

    def no_answer(self, text: str, snap: Snapshot | None = None) -> str | None:
        """Why ``text`` has no correct answer in this room ("there is no rubber duck in this room"), None if it has."""
        snap = snap or self.snapshot()
        if self.ground_truth(text, snap) is not None:
            return None
        key = (snap.episode, "why " + normalise(text))
        if key not in self._reason_cache:
            if len(self._reason_cache) > 256:
                self._reason_cache.clear()
            self._reason_cache[key] = no_answer_reason(text, snap.objects, self.agent.qcfg)
        return self._reason_cache[key]

    def follow_question(self, text: str, ids: np.ndarray) -> None:
        """Answer ``text`` (checked; ``ids`` its tokens) after every step and keep its timeline."""
        if self.question.set(text, ids):
            self._queue("question")

    def unfollow_question(self, text: str | None = None) -> None:
        """Stop following the question (only if it is ``text``, when given)."""
        if self.question.clear(text):
            self._queue("question")

    def _queue(self, command: str) -> None:
        with self._cond:
            self._commands.append(command)
            self._cond.notify_all()

    def subscribe(self, listener: Callable[[], None]) -> None:
        """Call ``listener()`` (from the session thread; keep it quick) after every new snapshot."""
        with self._cond:
            self._listeners.append(listener)

    def unsubscribe(self, listener: Callable[[], None]) -> None:
        with self._cond:
            if listener in self._listeners:
                self._listeners.remove(listener)

    def touch(self) -> None:
        """Mark the session as in use now (idle reaping)."""
        self.last_active = time.monotonic()

    def idle_seconds(self, now: float | None = None) -> float:
        """Seconds since the last request, 0 while a stream client is connected."""
        return 0.0 if self.stream_clients > 0 else (now or time.monotonic()) - self.last_active

    def request_stop(self) -> None:
        """Ask the thread to stop after its current step, without waiting."""
        with self._cond:
            self._stop = True
            self._listeners.clear()
            self._cond.notify_all()

    def close(self, timeout: float = 10.0) -> None:
        """Stop the thread and wait for it (it closes the room and its GL context)."""
        self.request_stop()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def on_close(self, hook: Callable[[], None]) -> Callable[[], None]:
        """Call ``hook()`` once when the session thread ends (at once if it has ended): recorders finish here.

        Returns a function that removes the hook again (a stream client that leaves before the session ends).
        """
        with self._cond:
            if not self._ended:
                self._close_hooks.append(hook)
                return lambda: self._remove_close_hook(hook)
        hook()
        return lambda: None

    def _remove_close_hook(self, hook: Callable[[], None]) -> None:
        with self._cond:
            if hook in self._close_hooks:
                self._close_hooks.remove(hook)

    @property
    def room(self) -> RoomEnv:
        """The room; only touch it on the session thread (in a listener), which owns its GL context."""
        return self._env.unwrapped

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def error(self) -> BaseException | None:
        """What stopped the session thread, if it crashed."""
        return self._error

    @property
    def stopping(self) -> bool:
        """Whether the session was asked to stop (deleted, reaped or shut down) or has ended."""
        return self._stop or self._ended

    # ------------------------------------------------------------------ the session thread
    def _run(self) -> None:
        torch.set_num_threads(1)
        try:
            self._env = QuestionWrapper(RoomEnv(self.agent.env_config), qcfg=self.agent.qcfg)
        except BaseException as e:  # noqa: BLE001 -- handed to start()
            self._error = e
            self._ready.set()
            return
        try:
            self._begin_episode(self.seed, episode=0)
            self._ready.set()
            while (command := self._next_command()) is not None:
                self._apply(command)
                with self._cond:
                    self._working = False
                    self._cond.notify_all()
        except BaseException as e:  # noqa: BLE001 -- a crashed session is logged, reported to its clients, reaped
            log.exception("session %s stopped after an error", self.id)
            self._error = e
        finally:
            self._ready.set()
            self._env.close()
            with self._cond:
                self._ended = True
                hooks, self._close_hooks = self._close_hooks, []
                self._cond.notify_all()
            for hook in hooks:
                hook()

    def _next_command(self) -> str | None:
        """The next thing to do: a queued command, a playback tick, or None to stop."""
        with self._cond:
            while True:
                if self._stop:
                    return None
                if self._commands:
                    self._working = True
                    return self._commands.popleft()
                if self._playing and not self._snapshot.done:
                    wait = self._next_tick - time.monotonic()
                    if wait <= 0:
                        self._next_tick = max(self._next_tick + 1.0 / self._speed, time.monotonic())
                        return "tick"
                    self._cond.wait(wait)
                elif self._playing and self._auto_next and self._done_at is not None:
                    # The finished episode stays on screen for a pause, then a new room starts by itself.
                    wait = self._done_at + self.settings.auto_next_pause_seconds - time.monotonic()
                    if wait <= 0:
                        return "new_room"
                    self._cond.wait(wait)
                else:
                    self._cond.wait()

    def _apply(self, command: str) -> None:
        snap = self._snapshot
        if command in ("tick", "step"):
            if not snap.done:
                self._step()
        elif command == "restart":
            self._begin_episode(snap.seed, snap.episode + 1)
        elif command == "new_room":
            self._begin_episode(int(self._rng.integers(2**31 - 1)), snap.episode + 1)
        elif command == "question":  # the followed question changed: answer it now, frames unchanged
            self._republish(replace(snap, live=self.question.record(self.agent, snap.state, snap.step, self._probe)))
        elif command == "want_hd" and snap.ego_hd_jpeg is None:  # the same step, rendered at display resolution
            self._republish(replace(snap, ego_hd_jpeg=self._render_hd()))
        elif command == "want_knowledge" and snap.knowledge is None:
            self._see(snap.step)
            self._republish(replace(snap, best_pixels=self._best.copy(), knowledge=self._knowledge(snap.step)))

    def _republish(self, snap: Snapshot) -> None:
        """Replace the latest snapshot by ``snap`` (the same step with more in it) and tell the listeners."""
        with self._cond:
            self._snapshot = snap
            listeners = list(self._listeners)
        for listener in listeners:
            listener()

    def _render_hd(self) -> bytes:
        """The agent's camera now, ``hd_width`` wide at the frame's aspect, as JPEG (the session thread's GL)."""
        room, cfg = self._env.unwrapped, self.agent.env_config
        width = self.settings.hd_width
        height = max(1, round(width * cfg.height / cfg.width))
        rgb = room.renderer.rgb(room.physics.data, room.physics.ego_camera, width, height)
        return encode_jpeg(rgb, self.settings.jpeg_quality)

    def _knowledge(self, step: int) -> dict:
        """What the probe knows of each object on the current state (:mod:`app.knowledge`)."""
        objects = self._episode[4]
        if self._object_questions is None:
            self._object_questions = object_questions(objects, self.agent.qcfg, self.agent.vocab)
        poses = self._env.unwrapped.physics.object_poses()[: len(objects)]
        return knowledge(
            self.agent, self._state, self._object_questions, objects, self._best, step,
            self.agent.env_config, poses[:, :2], self._probe, self._seen_from,
        )  # fmt: skip

    def _see(self, step: int) -> None:
        """Fold this frame's visible pixels per object into the episode's best so far, while knowledge is wanted.

        A segmentation render per step (about a millisecond here): done only while someone watches what the
        agent knows, so sessions nobody asks about (a benchmark's) do not pay for it; ``_seen_from`` is the
        step it began at this episode (0 for the page, which asks from its first frame).
        """
        if not self.wants("knowledge"):
            return
        room = self._env.unwrapped
        pixels = room.physics.visible_pixels(room.segmentation())[: len(self._best)]
        np.maximum(self._best, pixels, out=self._best)
        if self._seen_from is None:
            self._seen_from = step

    @torch.inference_mode()
    def _begin_episode(self, seed: int, episode: int) -> None:
        options = {"level": self.level} if self.level else None
        obs, info = self._env.reset(seed=seed, options=options)
        self._sampler = ActionSampler(generator=torch.Generator().manual_seed(seed))
        self._episode = (episode, seed, info["level"], info["question"], tuple(info["objects"]))
        self._return, self._action = 0.0, 0
        self._best = np.zeros(len(info["objects"]), np.int64)
        self._object_questions, self._done_at, self._seen_from = None, None, None
        self._see(0)
        self._state = self.agent.model.initial_state(1)
        self.question.new_episode()
        self._act(obs["rgb"], prev_action=0, prev_reward=0.0, first=True)
        self._next_tick = time.monotonic()
        self._publish(step=0, reward=0.0, visits=int(info["visits"]), done=False)

    @torch.inference_mode()
    def _step(self) -> None:
        obs, reward, terminated, truncated, info = self._env.step(self._action)
        self._return += float(reward)
        step = self._snapshot.step + 1
        self._see(step)
        self._act(obs["rgb"], prev_action=self._action, prev_reward=float(reward), first=False)
        if terminated or truncated:
            with self._cond:
                self._done_at = time.monotonic()
        self._publish(step=step, reward=float(reward), visits=int(info["visits"]), done=terminated or truncated)

    def _act(self, rgb: np.ndarray, prev_action: int, prev_reward: float, first: bool) -> None:
        """Feed one frame to the agent: its new state, and the next action sampled from its policy."""
        step = self.agent.model.act(
            torch.from_numpy(np.ascontiguousarray(rgb)).view(1, *rgb.shape),
            torch.tensor([prev_action]),
            torch.tensor([prev_reward]),
            torch.tensor([first]),
            self._state,
            self._sampler,
        )
        self._state = step.state
        self._rgb = rgb
        self._action = int(step.action)

    def _pose(self) -> RoomPose:
        room = self._env.unwrapped
        p = room.physics
        return RoomPose(
            agent_position=(float(p.position[0]), float(p.position[1])),
            agent_yaw=float(p.yaw),
            agent_pitch=float(p.pitch),
            object_poses=p.object_poses()[: len(p.objects)],
            held=-1 if p.held is None else p.held.slot,
            trajectory=np.asarray(room.trajectory, dtype=float).reshape(-1, 2),
        )

    def _publish(self, step: int, reward: float, visits: int, done: bool) -> None:
        episode, seed, level, question, objects = self._episode
        s = self.settings
        snap = Snapshot(
            version=(self._snapshot.version + 1) if self._snapshot else 0,
            episode=episode,
            step=step,
            reward=reward,
            episode_return=self._return,
            visits=visits,
            done=done,
            seed=seed,
            level=level,
            suggested_question=question,
            ego_jpeg=encode_jpeg(self._rgb, s.jpeg_quality, s.display_scale),
            map_jpeg=encode_jpeg(self._env.unwrapped.render_map(), s.jpeg_quality),
            state=self._state,
            objects=objects,
            pose=self._pose(),
            live=self.question.record(self.agent, self._state, step, self._probe),
            rgb=self._rgb,
            ego_hd_jpeg=self._render_hd() if self.wants("hd") else None,
            best_pixels=self._best.copy(),
            knowledge=self._knowledge(step) if self.wants("knowledge") else None,
        )
        self._republish(snap)


class SessionManager:
    """The live sessions of a server: created up to a limit, reaped when idle, all closed on shutdown."""

    def __init__(
        self, agent: InspectedAgent, settings: ServerSettings, agents: Mapping[str, InspectedAgent] | None = None
    ) -> None:
        self.agent = agent
        self.agents: dict[str, InspectedAgent] = dict(agents) if agents else {agent.name: agent}
        """Every agent a session may run, by name; ``agent`` is the default."""
        self.settings = settings
        self._sessions: dict[str, Session] = {}
        self._stopping: list[Session] = []
        self._starting = 0
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(settings.seed)

    def create(self, seed: int | None = None, level: str | None = None, agent: str | None = None) -> Session:
        """Start a session of ``agent`` (by name; the default agent if None) in a room (random unless ``seed``).

        ``ValueError`` for an unknown level or agent, :class:`SessionLimitError` past ``max_sessions``.
        """
        chosen = self.agent if agent is None else self._agent(agent)
        return self._start([chosen], seed, level, group=None)[0]

    def create_group(
        self, agents: Sequence[str], seed: int | None = None, level: str | None = None
    ) -> tuple[str, list[Session]]:
        """Compare mode: one session per named agent, all in the same room (``seed``) and level; (group id, sessions).

        Each session takes a slot: :class:`SessionLimitError` unless ``len(agents)`` are free.
        """
        if len(agents) not in COMPARE_SIZES or len(set(agents)) != len(agents):
            raise ValueError(f"a compare group takes 2 or 3 different agents, got {list(agents)!r}")
        chosen = [self._agent(name) for name in agents]
        rooms = {a.env_config for a in chosen}
        if len(rooms) > 1:
            raise ValueError(f"agents {', '.join(agents)} act in different rooms (presets); compare agents of one room")
        return (group := secrets.token_urlsafe(6)), self._start(chosen, seed, level, group)

    def _agent(self, name: str) -> InspectedAgent:
        if name not in self.agents:
            raise ValueError(f"unknown agent {name!r}; choose one of {', '.join(self.agents)} (GET /api/agents)")
        return self.agents[name]

    def _start(
        self, agents: list[InspectedAgent], seed: int | None, level: str | None, group: str | None
    ) -> list[Session]:
        """Reserve a slot per agent, then start their sessions in one room; all or none."""
        if level is not None and level not in LEVELS:
            raise ValueError(f"unknown level {level!r}; choose one of {', '.join(LEVELS)}")
        n = len(agents)
        with self._lock:
            free = self.settings.max_sessions - len(self._sessions) - self._starting
            if free < n:
                raise SessionLimitError(
                    f"busy: all {self.settings.max_sessions} sessions are in use; close one or try again later"
                    if free <= 0
                    else f"busy: {n} sessions are needed and only {free} of {self.settings.max_sessions} are free"
                )
            self._starting += n
            if seed is None:
                seed = int(self._rng.integers(2**31 - 1))
            ids = [secrets.token_urlsafe(8) for _ in agents]
        sessions = [Session(i, a, self.settings, seed, level, group) for i, a in zip(ids, agents, strict=True)]
        try:
            if n == 1:
                sessions[0].start()
            else:  # rooms start in parallel: each builds its own scene and GL context
                with ThreadPoolExecutor(n, thread_name_prefix="session-start") as pool:
                    errors = [f.exception() for f in [pool.submit(s.start) for s in sessions]]
                if any(errors):
                    for s in sessions:
                        s.close()
                    raise next(e for e in errors if e is not None)
            with self._lock:
                self._sessions.update((s.id, s) for s in sessions)
            return sessions
        finally:
            with self._lock:
                self._starting -= n

    def get(self, session_id: str) -> Session:
        """The live session ``session_id``; ``KeyError`` if there is none."""
        with self._lock:
            return self._sessions[session_id]

    def list(self) -> list[Session]:
        """The live sessions, oldest first."""
        with self._lock:
            return sorted(self._sessions.values(), key=lambda s: s.created)

    def detach(self, session_id: str) -> Session | None:
        """Forget a session and ask it to stop, without waiting (safe on the event loop); None if there was none.

        Its thread is joined by :meth:`close`, by :meth:`shutdown` or when it ends on its own.
        """
        with self._lock:
            session = self._sessions.pop(session_id, None)
            if session is not None:
                self._stopping = [s for s in self._stopping if s.alive] + [session]
        if session is not None:
            session.request_stop()
        return session

    def close(self, session_id: str) -> bool:
        """Close and forget a session, waiting for its thread; False if there was none."""
        session = self.detach(session_id)
        if session is None:
            return False
        session.close()
        return True

    def reap_idle(self, now: float | None = None) -> list[str]:
        """Close sessions idle past ``idle_timeout_seconds``, older than ``max_session_seconds`` (even with a stream
        client: an open socket holds a slot for that long at most) and those whose thread died; their ids."""
        now = now or time.monotonic()
        oldest = time.time() - self.settings.max_session_seconds
        stale = [
            s.id
            for s in self.list()
            if s.idle_seconds(now) > self.settings.idle_timeout_seconds or s.created < oldest or not s.alive
        ]
        return [sid for sid in stale if self.close(sid)]

    def shutdown(self) -> None:
        """Close every session and join its thread."""
        for session in self.list():
            self.close(session.id)
        with self._lock:
            stopping, self._stopping = self._stopping, []
        for session in stopping:
            session.close()

    def __len__(self) -> int:
        with self._lock:
            return len(self._sessions)


async def reap_forever(manager: SessionManager, interval: float) -> None:
    """Close idle sessions every ``interval`` seconds until cancelled (the app's lifespan runs it)."""
    import asyncio

    while True:
        await asyncio.sleep(interval)
        await asyncio.to_thread(manager.reap_idle)

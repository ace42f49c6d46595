"""A session: one episode at a time of an agent in a room of its own, stepped by its own thread.

The parts, each in its module: :class:`~app.sessions.stepping.EpisodeStepper` steps the room and the
policy; :mod:`app.sessions.render` renders the frames and the pose a snapshot carries;
:class:`~app.sessions.control.Playback` holds the commands and the clock;
:class:`~app.sessions.questions.AnswerKey` and :class:`~app.sessions.questions.KnowledgeTracker` know
the ground truth and what the probe reads of each object; the followed question and its timeline are
:class:`app.live.QuestionTracker`'s; :class:`~app.sessions.snapshot.SnapshotBoard` hands the latest
snapshot to other threads.  :class:`Session` puts them together: its public methods are safe on any
thread, its ``_run`` is the session thread.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import replace

import numpy as np
import torch

from app.agent import InspectedAgent, ProbeKind
from app.live import QuestionTracker
from app.moments import Moment, Replay, encode_actions
from app.questions import TypedQuestion
from app.sessions.control import ACTIONS, DRIVERS, DriverConflict, FeatureWants, Playback
from app.sessions.history import StepHistory
from app.sessions.questions import AnswerKey, KnowledgeTracker
from app.sessions.render import encode_jpeg, render_hd, room_pose
from app.sessions.snapshot import Snapshot, SnapshotBoard
from app.sessions.stepping import EpisodeStart, EpisodeStepper
from app.settings import MIN_STEPS_PER_SECOND, ServerSettings
from env.actions import ACTIONS as ROOM_ACTIONS
from env.catalog import COLORS
from env.questions.templates import LEVELS
from env.room_env import RoomEnv
from env.scene import ObjectSpec

START_TIMEOUT_SECONDS = 60.0
log = logging.getLogger(__name__)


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
        policy_seed: int | None = None,
        probe: str | None = None,
        replay: Replay | None = None,
    ) -> None:
        if level is not None and level not in LEVELS:
            raise ValueError(f"unknown level {level!r}; choose one of {', '.join(LEVELS)}")
        if probe is not None and probe not in agent.probe_kinds:
            raise ValueError(f"agent {agent.name!r} has no {probe!r} probe; choose {', '.join(agent.probe_kinds)}")
        self.id = session_id
        self.token = secrets.token_urlsafe(16)
        """The capability every request about this session must present (:mod:`app.deps`)."""
        self.agent = agent
        self.settings = settings
        self.level = level
        self.seed = seed
        self.policy_seed = policy_seed
        """The seed of the policy's sampler in every episode, where one was given; None: each room's own seed."""
        self.group = group
        self.question = QuestionTracker()
        self.created = time.time()
        self.last_active = time.monotonic()
        self.stream_clients = 0
        self.playback = Playback(settings)
        self.features = FeatureWants()
        self._board = SnapshotBoard()
        self.history = StepHistory(settings.max_kept_steps)
        """The current episode's steps as they were shown, for rewinding."""
        self._taken: tuple[str, int] | None = None  # who picked the action that led to the shown step, and which
        self._answer_key = AnswerKey(agent)
        self._knowledge = KnowledgeTracker(agent)
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._rng = np.random.default_rng(seed)
        # The post-hoc probe answers where the agent ships one: it is the probe Table 2 scores, trained for
        # thousands of updates on the frozen agent, where the online one had a run's few hundred.
        self._probe: ProbeKind = probe or ("posthoc" if "posthoc" in agent.probe_kinds else "online")  # type: ignore
        self._replay = replay
        self._actions: tuple[int, list[int | None]] = (-1, [])  # (episode, a person's action or None per step)
        if replay is not None:  # a moment: shown paused at its step, the question followed from step 0
            self.playback.control("pause", None, None)
            if replay.question is not None:
                self.question.set(replay.question)
        self._stepper: EpisodeStepper | None = None
        self._episode: tuple[int, EpisodeStart] | None = None  # (episode number, its room)
        self._edits: deque[tuple[int, str | None, str | None, Future]] = deque()  # for the session thread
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
        self,
        action: str | None,
        speed: float | None = None,
        auto_next: bool | None = None,
        probe: str | None = None,
        driver: str | None = None,
    ) -> None:
        """Apply ``play`` / ``pause`` / ``step`` / ``restart`` / ``new_room`` (None: none), and a new speed
        (steps/s), rolling on to a new room after an episode (``auto_next``), the probe and the driver (``agent`` or
        ``human``: see :meth:`act`), each if given; the driver changes first, and the episode goes on as it is.

        :class:`~app.sessions.control.DriverConflict` for ``play`` or ``step`` while a person drives.
        """
        if action is not None and action not in ACTIONS:
            raise ValueError(f"unknown action {action!r}; choose one of {', '.join(ACTIONS)}")
        if driver is not None and driver not in DRIVERS:
            raise ValueError(f"unknown driver {driver!r}; choose one of {', '.join(DRIVERS)}")
        if speed is not None and not MIN_STEPS_PER_SECOND <= speed <= self.settings.max_steps_per_second:
            raise ValueError(
                f"speed must be in [{MIN_STEPS_PER_SECOND:g}, {self.settings.max_steps_per_second:g}] steps per second"
            )
        if probe is not None and probe not in self.agent.probe_kinds:
            kinds = ", ".join(self.agent.probe_kinds)
            raise ValueError(f"agent {self.agent.name!r} has no {probe!r} probe; choose {kinds}")
        if action in ("play", "step") and (driver or self.playback.driver) == "human":
            self.playback.control(action, None, None)  # raises DriverConflict, saying what to do instead
        if probe is not None and probe != self._probe:
            self._probe = probe  # type: ignore[assignment]
            self.question.new_episode()  # the timeline restarts: its points were the other probe's
            self.playback.queue("question")
        self.touch()
        if driver is not None:
            self.playback.drive(driver)
        self.playback.control(action, speed, auto_next)

    def act(self, action: str) -> None:
        """Have the room take ``action`` (a name of :data:`env.actions.ACTIONS`) in place of the policy's draw, while
        a person drives; the agent consumes the step as its own.  Without waiting (:meth:`wait_idle`).

        ``ValueError`` for an unknown action, :class:`~app.sessions.control.DriverConflict` while the agent drives or
        once the episode has ended.
        """
        if action not in ROOM_ACTIONS:
            raise ValueError(f"unknown action {action!r}; choose one of {', '.join(ROOM_ACTIONS)}")
        if self.playback.driver != "human":
            raise DriverConflict(
                'the agent drives this session: take the controls first with POST .../control {"driver": "human"}'
            )
        if self.snapshot().done:
            raise DriverConflict(
                'the episode has ended: start the next with POST .../control {"action": "restart"} or "new_room"'
            )
        self.touch()
        self.playback.queue(f"act:{ROOM_ACTIONS.index(action)}")

    def edit(self, index: int, color: str | None = None, shape: str | None = None, timeout: float = 10.0) -> ObjectSpec:
        """Give object ``index`` of the room another ``color`` and/or ``shape`` while the episode runs; its new spec.

        The room changes (what the agent sees from its next frame on), and with it the ground truth, the questions
        and the knowledge; the agent's state does not.  ``ValueError`` saying what to fix: an unknown colour, a shape
        the agent's rooms are not drawn from, no such object, nothing to change, or a shape that does not fit where
        the object stands; :class:`~app.sessions.control.DriverConflict` for a new shape of a held object.
        """
        objects = self.snapshot().objects
        if color is None and shape is None:
            raise ValueError('nothing to change: give "color" and/or "shape"')
        if not 0 <= index < len(objects):
            raise ValueError(f"no object {index}: this room has objects 0..{len(objects) - 1} (GET .../knowledge)")
        if color is not None and color not in COLORS:
            raise ValueError(f"unknown color {color[:40]!r}; choose one of {', '.join(COLORS)}")
        shapes = self.agent.env_config.shape_kinds
        if shape is not None and shape not in shapes:
            raise ValueError(f"shape {shape[:40]!r} is not one of this agent's rooms' shapes: {', '.join(shapes)}")
        self.touch()
        done: Future = Future()
        self._edits.append((index, color, shape, done))
        self.playback.queue("edit")
        return done.result(timeout)

    @property
    def driver(self) -> str:
        """Who picks the room's actions: ``agent`` or ``human``."""
        return self.playback.driver

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Wait until every queued command has been applied (or the session stopped); False on timeout."""
        return self.playback.wait_idle(self._thread.is_alive, timeout)

    def snapshot(self) -> Snapshot:
        """The latest published snapshot."""
        snap = self._board.latest
        assert snap is not None, "start() publishes the first snapshot"
        return snap

    def status(self) -> dict[str, object]:
        """A JSON summary of the session."""
        snap = self.snapshot()
        playing, speed = self.playback.playing_and_speed(snap.done)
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
            "auto_next": self.playback.auto_next,
            "next_episode_in": self.playback.next_episode_in(snap.done),
            "probe": self._probe,
            "driver": self.playback.driver,
            "policy_seed": snap.policy_seed,
        }

    def moment(self, step: int | None = None, question: str | None = None) -> Moment:
        """Step ``step`` (None: the current one) of the current episode as a link holds it (:mod:`app.moments`),
        asking ``question``; ``ValueError`` for a step the episode has not reached."""
        snap = self.snapshot()
        episode, actions = self._actions
        if episode != snap.episode:  # a new episode began between the two reads
            snap = self.snapshot()
            episode, actions = self._actions
        step = snap.step if step is None else step
        if not 0 <= step <= snap.step:
            raise ValueError(f"step {step} is not reached: episode {snap.episode} is at step {snap.step}")
        return Moment(
            agent=self.agent.name,
            probe=self._probe,
            seed=snap.seed,
            policy_seed=snap.policy_seed,
            level=self.level,
            actions=encode_actions(actions[:step]),
            step=step,
            question=question,
        )

    @property
    def probe(self) -> ProbeKind:
        """The probe answering this session's questions (``posthoc`` where the agent ships one, else ``online``)."""
        return self._probe

    # ------------------------------------------------------------------ per-step extras someone wants
    def want(self, feature: str, on: bool = True) -> None:
        """A stream client starts (``on``) or stops wanting ``feature`` (:data:`FEATURES`) after every step."""
        self.features.want(feature, on)
        if on:
            self.playback.queue(f"want_{feature}")  # the current snapshot gets it at once

    def keep(self, feature: str) -> bool:
        """Compute ``feature`` after every step for :data:`WANTED_SECONDS` from now, and for the latest snapshot
        soon if it lacks it (without waiting); True if it had it."""
        self.features.keep(feature)
        snap = self.snapshot()
        has = getattr(snap, "ego_hd_jpeg" if feature == "hd" else "knowledge") is not None
        if not has:
            self.playback.queue(f"want_{feature}")
        return has

    def request(self, feature: str, timeout: float = 10.0) -> Snapshot:
        """The latest snapshot with ``feature`` computed (now, if it lacks it), and it kept for a while."""
        if not self.keep(feature):
            self.wait_idle(timeout)
        return self.snapshot()

    def wants(self, feature: str) -> bool:
        """Whether ``feature`` is computed after every step now."""
        return self.features.wants(feature)

    # ------------------------------------------------------------------ questions
    def answer(self, question_ids: Sequence[int] | np.ndarray, snap: Snapshot | None = None) -> list[tuple[str, float]]:
        """The probe's top 5 for a question's token ids (a :class:`~app.questions.TypedQuestion`'s ``ids``) on the
        agent's current state (or on ``snap``'s)."""
        self.touch()
        return self.agent.answer((snap or self.snapshot()).state, np.asarray(question_ids), probe=self._probe)

    def ground_truth(self, question: TypedQuestion, snap: Snapshot | None = None) -> str | None:
        """The correct answer of a template question in this room, None if it is none or ambiguous here."""
        snap = snap or self.snapshot()
        return self._answer_key.ground_truth(question, snap.episode, snap.objects)

    def no_answer(self, question: TypedQuestion, snap: Snapshot | None = None) -> str | None:
        """Why ``question`` has no correct answer in this room ("there is no rubber duck in this room"), None if
        it has one."""
        snap = snap or self.snapshot()
        return self._answer_key.no_answer(question, snap.episode, snap.objects)

    def follow_question(self, question: TypedQuestion | str, ids: np.ndarray | None = None) -> None:
        """Answer ``question`` after every step and keep its timeline (checked: a
        :class:`~app.questions.TypedQuestion`, or its text and token ``ids``)."""
        if not isinstance(question, TypedQuestion):
            if ids is None:
                raise ValueError("follow_question takes a TypedQuestion (check_question's), or a text and its ids")
            question = TypedQuestion.read(question, ids)
        if self.question.set(question):
            self.playback.queue("question")

    def unfollow_question(self, text: str | None = None) -> None:
        """Stop following the question (only if it is ``text``, when given)."""
        if self.question.clear(text):
            self.playback.queue("question")

    # ------------------------------------------------------------------ listeners and lifetime
    def subscribe(self, listener: Callable[[], None]) -> None:
        """Call ``listener()`` (from the session thread; keep it quick) after every new snapshot."""
        self._board.subscribe(listener)

    def unsubscribe(self, listener: Callable[[], None]) -> None:
        self._board.unsubscribe(listener)

    def touch(self) -> None:
        """Mark the session as in use now (idle reaping)."""
        self.last_active = time.monotonic()

    def idle_seconds(self, now: float | None = None) -> float:
        """Seconds since the last request, 0 while a stream client is connected."""
        return 0.0 if self.stream_clients > 0 else (now or time.monotonic()) - self.last_active

    def request_stop(self) -> None:
        """Ask the thread to stop after its current step, without waiting."""
        self._board.clear_listeners()
        self.playback.stop()

    def close(self, timeout: float = 10.0) -> None:
        """Stop the thread and wait for it (it closes the room and its GL context)."""
        self.request_stop()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def on_close(self, hook: Callable[[], None]) -> Callable[[], None]:
        """Call ``hook()`` once when the session thread ends (at once if it has ended): recorders finish here.

        Returns a function that removes the hook again (a stream client that leaves before the session ends).
        """
        return self._board.on_close(hook)

    @property
    def room(self) -> RoomEnv:
        """The room; only touch it on the session thread (in a listener), which owns its GL context."""
        return self._stepper.room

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
        return self.playback.stopped or self._board.ended

    # ------------------------------------------------------------------ the session thread
    def _run(self) -> None:
        torch.set_num_threads(1)
        try:
            self._stepper = EpisodeStepper(self.agent)
        except BaseException as e:  # noqa: BLE001 -- handed to start()
            self._error = e
            self._ready.set()
            return
        try:
            self._begin_episode(self.seed, episode=0)
            if self._replay is not None:
                self._replay_to(self._replay)
            self._ready.set()
            while (command := self.playback.next_command()) is not None:
                self._apply(command)
                self.playback.applied()
        except BaseException as e:  # noqa: BLE001 -- a crashed session is logged, reported to its clients, reaped
            log.exception("session %s stopped after an error", self.id)
            self._error = e
        finally:
            self._ready.set()
            self._stepper.close()
            hooks = self._board.end()
            self.playback.wake()
            for hook in hooks:
                hook()

    def _apply(self, command: str) -> None:
        snap = self.snapshot()
        if command in ("tick", "step"):
            if not snap.done:
                self._step()
        elif command.startswith("act:"):  # a person's action; one queued past the episode's end is dropped
            if not snap.done:
                self._step(int(command.removeprefix("act:")))
        elif command == "restart":
            self._begin_episode(snap.seed, snap.episode + 1)
        elif command == "new_room":
            self._begin_episode(int(self._rng.integers(2**31 - 1)), snap.episode + 1)
        elif command == "question":  # the followed question changed: answer it now, frames unchanged
            live = self.question.record(self.agent, snap.state, snap.step, self._probe)
            self._republish(replace(snap, live=live))
        elif command == "want_hd" and snap.ego_hd_jpeg is None:  # the same step, rendered at display resolution
            self._republish(replace(snap, ego_hd_jpeg=self._render_hd()))
        elif command == "edit":
            index, color, shape, done = self._edits.popleft()
            try:
                done.set_result(self._edit(snap, index, color, shape))
            except (ValueError, DriverConflict) as e:
                done.set_exception(e)
        elif command == "want_knowledge" and snap.knowledge is None:
            self._see(snap.step)
            knows = self._knowledge.knowledge(self.room, self._stepper.state, snap.step, self._probe)
            self._republish(
                replace(
                    snap, best_pixels=self._knowledge.best.copy(), last_seen=self._knowledge.last_seen.copy(),
                    knowledge=knows,
                )
            )  # fmt: skip

    def _republish(self, snap: Snapshot) -> None:
        """Replace the latest snapshot by ``snap`` (the same step with more in it) and tell the listeners."""
        self.playback.published(snap.done)
        driver, action = self._taken if self._taken is not None else (None, None)
        self.history.keep(snap, self._probe, driver, action)
        self._board.publish(snap)

    def _edit(self, snap: Snapshot, index: int, color: str | None, shape: str | None) -> ObjectSpec:
        """Change object ``index`` in the room and in the episode's objects (what the ground truth reads), and show
        the same step again with it: the map, the HD camera and the knowledge; the agent's state and its frame as
        it saw it stay."""
        physics = self.room.physics
        if shape is not None and physics.held is not None and physics.held.slot == index:
            raise DriverConflict(f"object {index} is held: drop it (release GRAB) before changing its shape")
        placed = physics.replace_object(index, shape=shape, color=color)
        episode, start = self._episode
        objects = list(start.objects)
        old = objects[index]
        objects[index] = ObjectSpec(placed.shape, placed.color, old.size, old.position, old.yaw, placed.radius)
        start = start._replace(objects=tuple(objects))
        self._episode = (episode, start)
        self._knowledge.objects_changed(start.objects)
        knows = None
        if snap.knowledge is not None:
            knows = self._knowledge.knowledge(self.room, self._stepper.state, snap.step, self._probe)
        self._republish(
            replace(
                snap,
                version=snap.version + 1,  # new frames (the map, the HD camera): stream clients and viser redraw
                objects=start.objects,
                map_jpeg=encode_jpeg(self.room.render_map(), self.settings.jpeg_quality),
                pose=room_pose(self.room),
                ego_hd_jpeg=self._render_hd() if snap.ego_hd_jpeg is not None else None,
                knowledge=knows,
            )
        )
        return objects[index]

    def _render_hd(self) -> bytes:
        return render_hd(self.room, self.agent.env_config, self.settings)

    def _see(self, step: int) -> None:
        """Track what is in view of each object, while someone wants the knowledge (a render per step)."""
        if self.wants("knowledge"):
            self._knowledge.see(self.room, step)

    def _replay_to(self, replay: Replay) -> None:
        """Step the first episode through a moment's actions (the HD camera and the knowledge computed at each, as the
        page shows them), so the session starts at the moment's step with every step before it kept."""
        for t, action in enumerate(replay.actions, start=1):
            if self.snapshot().done:
                raise ValueError(f"this episode ended at step {t - 1}: a moment of it names a step in 0..{t - 1}")
            self.features.keep("hd")
            self.features.keep("knowledge")
            self._step(action)

    def _begin_episode(self, seed: int, episode: int) -> None:
        self.playback.episode_begins()
        if self._replay is not None and episode == 0:
            self.features.keep("hd")
            self.features.keep("knowledge")
        start = self._stepper.reset(seed, self.level, self.policy_seed)
        self._episode = (episode, start)
        self._actions = (episode, [])
        self._taken = None
        self._knowledge.new_episode(start.objects)
        self._see(0)
        self.question.new_episode()
        self.playback.ticks_from_now()
        self._publish(step=0, reward=0.0, visits=start.visits, done=False)

    def _step(self, action: int | None = None) -> None:
        """One step: the policy's action, or ``action`` (a person's)."""
        outcome = self._stepper.step(action)
        self._actions[1].append(action)
        self._taken = ("agent" if action is None else "human", outcome.action)
        step = self.snapshot().step + 1
        self._see(step)
        if outcome.done:
            self.playback.episode_ended()
        self._publish(step=step, reward=outcome.reward, visits=outcome.visits, done=outcome.done)

    def _publish(self, step: int, reward: float, visits: int, done: bool) -> None:
        episode, start = self._episode
        stepper, s = self._stepper, self.settings
        last = self._board.latest
        snap = Snapshot(
            version=(last.version + 1) if last else 0,
            episode=episode,
            step=step,
            reward=reward,
            episode_return=stepper.episode_return,
            visits=visits,
            done=done,
            seed=start.seed,
            policy_seed=start.policy_seed,
            level=start.level,
            suggested_question=start.question,
            ego_jpeg=encode_jpeg(stepper.rgb, s.jpeg_quality, s.display_scale),
            map_jpeg=encode_jpeg(self.room.render_map(), s.jpeg_quality),
            state=stepper.state,
            objects=start.objects,
            pose=room_pose(self.room),
            live=self.question.record(self.agent, stepper.state, step, self._probe),
            rgb=stepper.rgb,
            ego_hd_jpeg=self._render_hd() if self.wants("hd") else None,
            best_pixels=self._knowledge.best.copy(),
            last_seen=self._knowledge.last_seen.copy(),
            knowledge=self._knowledge.knowledge(self.room, stepper.state, step, self._probe)
            if self.wants("knowledge")
            else None,
        )
        self._republish(snap)

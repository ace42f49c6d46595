"""Playback of a session: the commands its thread applies, when it ticks, and the per-step work someone wants.

:class:`Playback` is the session's queue and clock: ``play`` / ``pause`` / ``step`` / ``restart`` /
``new_room`` from any thread become commands, and the session thread asks :meth:`Playback.next_command`
what to do next (a command, a ``tick`` at the session's speed, a new room after a finished episode's
pause, or None to stop).  :class:`FeatureWants` counts who wants the HD camera or the knowledge of every
object after each step.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from app.settings import ServerSettings

ACTIONS = ("play", "pause", "step", "restart", "new_room")
DRIVERS = ("agent", "human")
"""Who picks the room's actions: the agent's policy (playing on its clock), or a person (``POST .../act``)."""
FEATURES = ("hd", "knowledge")
"""Per-step work a session does only while someone wants it: the HD camera and the knowledge of every object."""
WANTED_SECONDS = 10.0
"""A REST request for a feature keeps it computed after every step this long (a stream client: while it is on)."""


class DriverConflict(RuntimeError):
    """A command for the other driver: ``play`` / ``step`` while a person drives, an action while the agent does."""


class Playback:
    """Playing, paused or stopped; the speed; and the queue of commands for the session thread."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self._cond = threading.Condition()
        self._commands: deque[str] = deque()
        self._playing = settings.start_playing
        self._speed = settings.steps_per_second
        self._auto_next = settings.auto_next
        self._driver = "agent"
        self._stop = False
        self._working = False
        self._done = False  # the published step ends its episode
        self._done_at: float | None = None
        self._next_tick = 0.0

    # ------------------------------------------------------------------ any thread
    def control(self, action: str | None, speed: float | None, auto_next: bool | None) -> None:
        """Apply an action (None: none; checked by the session) and a new speed and ``auto_next``, each if given."""
        if auto_next is not None:
            with self._cond:
                self._auto_next = bool(auto_next)
        with self._cond:
            if action in ("play", "step") and self._driver == "human":
                raise DriverConflict(
                    f"a person drives this session: {action!r} would step it with the agent's actions; send actions "
                    'with POST .../act, or hand it back with POST .../control {"driver": "agent"}'
                )
            if speed is not None:
                self._speed = float(speed)
            if action is None:  # settings only
                self._cond.notify_all()
            elif action == "play":
                self._playing = True
                if self._done:  # playing a finished episode starts the next room
                    self._commands.append("new_room")
            elif action == "pause":
                self._playing = False
            else:
                if action == "step":
                    self._playing = False
                self._commands.append("new_room" if action == "step" and self._done else action)
            self._cond.notify_all()

    def drive(self, driver: str) -> None:
        """Hand the room to ``driver`` (:data:`DRIVERS`); a person's session pauses: it steps only on their actions."""
        if driver not in DRIVERS:
            raise ValueError(f"unknown driver {driver!r}; choose one of {', '.join(DRIVERS)}")
        with self._cond:
            self._driver = driver
            if driver == "human":
                self._playing = False
            self._cond.notify_all()

    @property
    def driver(self) -> str:
        return self._driver

    def queue(self, command: str) -> None:
        """Have the session thread apply ``command`` next (after those already queued)."""
        with self._cond:
            self._commands.append(command)
            self._cond.notify_all()

    def wait_idle(self, alive: Callable[[], bool], timeout: float) -> bool:
        """Wait until every queued command has been applied (or the thread stopped, ``alive()`` False)."""
        with self._cond:
            return self._cond.wait_for(
                lambda: self._stop or not alive() or not (self._commands or self._working), timeout
            )

    def stop(self) -> None:
        """Have :meth:`next_command` return None from now on."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()

    def wake(self) -> None:
        """Wake every waiter (the session thread has ended)."""
        with self._cond:
            self._cond.notify_all()

    @property
    def stopped(self) -> bool:
        return self._stop

    @property
    def auto_next(self) -> bool:
        return self._auto_next

    def playing_and_speed(self, done: bool) -> tuple[bool, float]:
        """Whether a step showing ``done`` plays on, and the speed."""
        with self._cond:
            return self._playing and not done, self._speed

    def next_episode_in(self, done: bool) -> float | None:
        """Seconds until a finished (``done``), playing episode rolls on to a new room; None when it will not."""
        with self._cond:
            if not (done and self._playing and self._auto_next and self._done_at is not None):
                return None
            return round(max(0.0, self._done_at + self.settings.auto_next_pause_seconds - time.monotonic()), 2)

    # ------------------------------------------------------------------ the session thread
    def next_command(self) -> str | None:
        """The next thing to do: a queued command, a playback tick, ``new_room`` after a pause, or None to stop."""
        with self._cond:
            while True:
                if self._stop:
                    return None
                if self._commands:
                    self._working = True
                    return self._commands.popleft()
                if self._playing and not self._done and self._driver == "agent":
                    wait = self._next_tick - time.monotonic()
                    if wait <= 0:
                        self._next_tick = max(self._next_tick + 1.0 / self._speed, time.monotonic())
                        return "tick"
                    self._cond.wait(wait)
                elif self._playing and self._auto_next and self._done_at is not None and self._driver == "agent":
                    # The finished episode stays on screen for a pause, then a new room starts by itself.
                    wait = self._done_at + self.settings.auto_next_pause_seconds - time.monotonic()
                    if wait <= 0:
                        return "new_room"
                    self._cond.wait(wait)
                else:
                    self._cond.wait()

    def applied(self) -> None:
        """The command :meth:`next_command` gave has been applied."""
        with self._cond:
            self._working = False
            self._cond.notify_all()

    def episode_begins(self) -> None:
        """A new episode is being drawn: nothing is finished any more."""
        self._done_at = None

    def ticks_from_now(self) -> None:
        """The new episode's first step is shown: playing ticks count from now."""
        self._next_tick = time.monotonic()

    def episode_ended(self) -> None:
        """The episode ended at this step: a new room follows after the pause (while playing with auto_next)."""
        with self._cond:
            self._done_at = time.monotonic()

    def published(self, done: bool) -> None:
        """The step now shown ends its episode (``done``) or not."""
        with self._cond:
            self._done = done


class FeatureWants:
    """Who wants each of :data:`FEATURES` after every step: stream clients while on, REST requests for a while."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._clients = dict.fromkeys(FEATURES, 0)
        self._until = dict.fromkeys(FEATURES, 0.0)

    def want(self, feature: str, on: bool = True) -> None:
        """A stream client starts (``on``) or stops wanting ``feature``."""
        self._check(feature)
        with self._lock:
            self._clients[feature] = max(0, self._clients[feature] + (1 if on else -1))

    def keep(self, feature: str) -> None:
        """A REST request wants ``feature`` for :data:`WANTED_SECONDS` from now."""
        self._check(feature)
        with self._lock:
            self._until[feature] = time.monotonic() + WANTED_SECONDS

    def wants(self, feature: str) -> bool:
        """Whether ``feature`` is wanted now."""
        with self._lock:
            return self._clients[feature] > 0 or time.monotonic() < self._until[feature]

    @staticmethod
    def _check(feature: str) -> None:
        if feature not in FEATURES:
            raise ValueError(f"unknown feature {feature!r}; choose one of {', '.join(FEATURES)}")

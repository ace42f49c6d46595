"""The live sessions of a server: a session limit (a compare group takes one slot per agent), idle reaping and
every thread joined on shutdown."""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from app.agent import InspectedAgent
from app.moments import Replay
from app.sessions.session import Session
from app.settings import ServerSettings
from env.questions.templates import LEVELS

COMPARE_SIZES = (2, 3)
"""How many agents a compare group holds."""


class SessionLimitError(RuntimeError):
    """Every session slot is taken."""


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

    def create(
        self,
        seed: int | None = None,
        level: str | None = None,
        agent: str | None = None,
        policy_seed: int | None = None,
        probe: str | None = None,
        replay: Replay | None = None,
    ) -> Session:
        """Start a session of ``agent`` (by name; the default agent if None) in a room (random unless ``seed``),
        its policy's sampler seeded by ``policy_seed`` (None: each room's seed), answering with ``probe`` (None: the
        agent's default), replaying a moment's steps first where ``replay`` says (:mod:`app.moments`).

        ``ValueError`` for an unknown level, agent or probe, a replay past the episode's end,
        :class:`SessionLimitError` past ``max_sessions``.
        """
        chosen = self.agent if agent is None else self._agent(agent)
        if replay is not None and replay.step > chosen.env_config.episode_steps:
            raise ValueError(
                f"step {replay.step} is past the end of agent {chosen.name!r}'s episodes "
                f"({chosen.env_config.episode_steps} steps)"
            )
        extra = {"policy_seed": policy_seed, "probe": probe, "replay": replay}
        return self._start([chosen], seed, level, group=None, extra=extra)[0]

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
        self,
        agents: list[InspectedAgent],
        seed: int | None,
        level: str | None,
        group: str | None,
        extra: dict[str, Any] | None = None,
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
        try:
            sessions = [
                Session(i, a, self.settings, seed, level, group, **(extra or {}))
                for i, a in zip(ids, agents, strict=True)
            ]
        except ValueError:
            with self._lock:
                self._starting -= n
            raise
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

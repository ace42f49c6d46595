"""Tickets: short-lived, single-use stand-ins for session tokens where a browser cannot send a header.

A session token travels in the ``X-Session-Token`` header only (:mod:`app.deps`), because URLs end up in access
logs, browser histories and ``Referer`` headers.  A browser cannot put a header on a WebSocket handshake, on
viser's socket or on a plain download link, so it asks for a ticket with a REST call that carries the header
(``POST /api/sessions/{id}/ticket``, ``POST /api/viser/ticket``) and puts the ticket in the URL instead:

* a ticket is opaque (32 random bytes, URL-safe) and names the sessions and the one purpose it was issued for
  (:data:`PURPOSES`): a stream ticket opens a stream, never a download or the 3D view;
* it is redeemed once: the first use removes it, so a ticket copied from a log or a history opens nothing;
* it expires ``ttl`` seconds after issue (``ServerSettings.ticket_seconds``) if it is never used;
* the access log writes every ``ticket=`` value as ``REDACTED`` anyway (:class:`app.security.RedactSecrets`).

The book keeps at most :data:`MAX_OUTSTANDING` unredeemed tickets (the oldest go first past it), so a client that
asks for tickets without end cannot grow the server's memory.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Literal

Purpose = Literal["stream", "download", "viser"]
PURPOSES: tuple[Purpose, ...] = ("stream", "download", "viser")
"""What a ticket opens: a session's stream WebSocket, one GET of a session route (a frame, an export), the 3D view."""
MAX_OUTSTANDING = 4096
"""Unredeemed tickets kept at most; issuing past it forgets the oldest."""


@dataclass(frozen=True)
class Ticket:
    """What a ticket stands for."""

    purpose: Purpose
    sessions: tuple[str, ...]
    """The ids of the sessions whose tokens the request that got it presented."""
    expires: float
    """``time.monotonic()`` past which it opens nothing."""


class TicketBook:
    """Issue and redeem tickets (any thread)."""

    def __init__(self, ttl: float = 30.0, clock=time.monotonic) -> None:
        self.ttl = ttl
        self._clock = clock
        self._lock = threading.Lock()
        self._tickets: OrderedDict[str, Ticket] = OrderedDict()

    def issue(self, purpose: Purpose, sessions: tuple[str, ...]) -> str:
        """A new ticket for ``purpose`` on ``sessions`` (at least one), valid :attr:`ttl` seconds, once."""
        if purpose not in PURPOSES:
            raise ValueError(f"no ticket purpose {purpose!r}; choose one of {', '.join(PURPOSES)}")
        if not sessions:
            raise ValueError("a ticket names at least one session")
        ticket = secrets.token_urlsafe(32)
        now = self._clock()
        with self._lock:
            self._purge(now)
            while len(self._tickets) >= MAX_OUTSTANDING:
                self._tickets.popitem(last=False)
            self._tickets[ticket] = Ticket(purpose, tuple(sessions), now + self.ttl)
        return ticket

    def redeem(self, ticket: str | None, purpose: Purpose) -> tuple[str, ...] | None:
        """The sessions ``ticket`` opens for ``purpose``, and it is spent; None if unknown, spent, expired or of
        another purpose (a ticket shown for the wrong purpose is spent too: it was exposed)."""
        if not ticket:
            return None
        with self._lock:
            found = self._tickets.pop(ticket, None)
        if found is None or found.expires < self._clock() or found.purpose != purpose:
            return None
        return found.sessions

    def outstanding(self) -> int:
        """How many tickets are issued and neither redeemed nor expired."""
        with self._lock:
            self._purge(self._clock())
            return len(self._tickets)

    def _purge(self, now: float) -> None:
        for key in [k for k, t in self._tickets.items() if t.expires < now]:
            del self._tickets[key]

"""Serving the app with uvicorn within bounds: the port bound first, and every connection time- and size-limited.

* :func:`bind_socket` takes the port before anything else starts, so a second server on a busy port
  fails at once with a message, instead of loading every agent and moving viser to the next port
  before failing.
* :func:`uvicorn_config` turns on uvicorn's own limits: ``timeout_keep_alive`` (an idle keep-alive
  connection closes), ``limit_concurrency`` (past it, 503), h11's ``max_incomplete_event_size`` (a
  request head over 16 kB is refused) and ``ws_max_size`` (a WebSocket message over
  ``max_body_bytes`` closes the socket).
* uvicorn has no limit on the time a client takes to send a request head: a connection that sends
  half a head and then nothing stays open for ever (300 such "slow-header" connections were held
  indefinitely).  :func:`head_timeout_protocol` adds one to uvicorn's h11 protocol: a connection
  whose request head is not complete ``header_timeout_seconds`` after it opened (or after its last
  response) is closed.
"""

from __future__ import annotations

import asyncio
import socket

import uvicorn
from uvicorn.protocols.http.h11_impl import H11Protocol

from app.settings import ServerSettings


class HeadTimeoutH11Protocol(H11Protocol):
    """uvicorn's h11 protocol, closing a connection that does not send a whole request head in time."""

    head_timeout_seconds: float = 10.0

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._head_timer: asyncio.TimerHandle | None = None
        super().connection_made(transport)
        self._arm_head_timer()

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        upgraded = self.transport.get_protocol() is not self  # a WebSocket now: its own ping timeouts apply
        if upgraded or (self.cycle is not None and not self.cycle.response_complete):
            self._cancel_head_timer()  # a whole head arrived: the request is being answered

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm_head_timer()  # the next request's head must come in time too

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_head_timer()
        super().connection_lost(exc)

    def _arm_head_timer(self) -> None:
        self._cancel_head_timer()
        self._head_timer = self.loop.call_later(self.head_timeout_seconds, self._head_timed_out)

    def _cancel_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timed_out(self) -> None:
        self._head_timer = None
        busy = self.cycle is not None and not self.cycle.response_complete
        if not busy and not self.transport.is_closing():
            self.transport.close()


def head_timeout_protocol(seconds: float) -> type[HeadTimeoutH11Protocol]:
    """:class:`HeadTimeoutH11Protocol` with a head timeout of ``seconds`` (uvicorn takes a protocol class)."""
    return type("HeadTimeoutH11Protocol", (HeadTimeoutH11Protocol,), {"head_timeout_seconds": seconds})


def bind_socket(host: str, port: int) -> socket.socket:
    """A socket bound to ``host:port`` (not yet listening); ``SystemExit`` saying so if the port is taken."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host.strip("[]"), port))
    except OSError as e:
        sock.close()
        raise SystemExit(
            f"python -m app: cannot listen on {host}:{port} ({e.strerror}); another server may be running there: "
            "stop it or pass --port"
        ) from None
    sock.set_inheritable(True)
    return sock


def uvicorn_config(app: object, settings: ServerSettings, **overrides: object) -> uvicorn.Config:
    """uvicorn's configuration of ``app`` with the limits of ``settings`` (``overrides``: e.g. ``log_level``)."""
    options: dict[str, object] = {
        "host": settings.host,
        "port": settings.port,
        "http": head_timeout_protocol(settings.header_timeout_seconds),
        "timeout_keep_alive": settings.keep_alive_seconds,
        "limit_concurrency": settings.max_connections,
        "ws_max_size": settings.max_body_bytes,
        "timeout_graceful_shutdown": 5,
        **overrides,
    }
    return uvicorn.Config(app, **options)

"""Host and Origin checks on viser's own server, which has none: every request and WebSocket to it is checked.

viser (1.1) serves its page and WebSocket with ``websockets.asyncio.server.serve`` and accepts any
``Origin`` and any ``Host``: a page of ``http://evil.example`` open in a browser on this machine
could drive the 3D view's panel (start sessions, step them) through ``ws://127.0.0.1:8080``, and
a name that resolves to 127.0.0.1 (DNS rebinding) reached it too.  viser offers no hook for this,
so :func:`guard_viser` gives viser's infrastructure module a ``websockets`` whose ``serve`` wraps
viser's ``process_request``: before viser's own handler, a request whose ``Host`` is not a
loopback name (viser listens on loopback only; the app relays it) or whose ``Origin`` is not the
server's own is answered 403.  A request without ``Origin`` (the app's relay, a script) passes.
Nothing else of ``websockets`` changes, for viser or anyone else.

A connection that is not a WebSocket handshake at all (a bare TCP connect, a port scan) made ``websockets`` log
a three-part traceback; :class:`QuietHandshakeFailures` turns that record into one warning line.
"""

from __future__ import annotations

import http
import logging
import threading
from typing import Any

import websockets
import websockets.asyncio.server

from app.security import origin_refusal
from app.settings import LOOPBACK_HOSTS

_lock = threading.Lock()
_original_serve = websockets.asyncio.server.serve


class _Overlay:
    """A module seen through ``overrides``: every other attribute is the module's own."""

    def __init__(self, target: Any, **overrides: Any) -> None:
        self._target = target
        self.__dict__.update(overrides)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._target, name)


def host_name(host: str | None) -> str | None:
    """The name of a ``Host`` header without its port (``[::1]:8080`` -> ``[::1]``)."""
    if not host:
        return None
    if host.startswith("["):
        return host.split("]", 1)[0] + "]"
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def refusal(host: str | None, origin: str | None) -> str | None:
    """Why viser refuses a request with these headers, None if it serves it."""
    name = host_name(host)
    if name is None or name.lower() not in LOOPBACK_HOSTS:
        return "viser answers to localhost only; open the 3D view through the app's page"
    return origin_refusal(origin, host)


def _guarded_serve(handler: Any, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
    def checked(connection: Any, request: Any) -> Any:
        why = refusal(request.headers.get("Host"), request.headers.get("Origin"))
        if why is not None:
            return connection.respond(http.HTTPStatus.FORBIDDEN, why + "\n")
        return process_request(connection, request) if process_request is not None else None

    return _original_serve(handler, *args, process_request=checked, **kwargs)


class QuietHandshakeFailures(logging.Filter):
    """``websockets.server``'s "opening handshake failed" with its traceback, as one line without it."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.getMessage() == "opening handshake failed" and record.exc_info:
            cause = record.exc_info[1]
            record.msg, record.args = "viser: a connection that was not a WebSocket handshake was closed (%s)", (cause,)
            record.exc_info, record.exc_text, record.levelno, record.levelname = None, None, logging.INFO, "INFO"
        return True


def guard_viser() -> None:
    """Make viser's servers (those started from now on) check Host and Origin; idempotent."""
    from viser.infra import _infra

    server_log = logging.getLogger("websockets.server")
    if not any(isinstance(f, QuietHandshakeFailures) for f in server_log.filters):
        server_log.addFilter(QuietHandshakeFailures())
    with _lock:
        if isinstance(_infra.websockets, _Overlay):
            return
        server = _Overlay(websockets.asyncio.server, serve=_guarded_serve)
        _infra.websockets = _Overlay(websockets, asyncio=_Overlay(websockets.asyncio, server=server))

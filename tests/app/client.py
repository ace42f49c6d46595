"""A TestClient that acts as the page does with session tokens: it keeps each new session's token and sends it.

Every session route needs the session's token (:mod:`app.deps`).  :class:`AppClient` remembers the
``token`` of each session that ``POST /api/sessions`` or ``POST /api/compare`` returns, and adds it as
the ``X-Session-Token`` header to requests under ``/api/sessions/<id>`` (all of them to ``GET
/api/sessions``) and to stream WebSockets (a script may send a header on a handshake; a browser asks for a
ticket), unless the request names a token itself.  Its host is ``127.0.0.1``, a name the app answers to.

``AppClient(app, tokens=False)`` sends no token of its own (another browser, a script): pass a
session's headers from :func:`new_session` explicitly, or none to see the 401.
"""

from __future__ import annotations

import re
import socket
import threading
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

with warnings.catch_warnings():  # starlette's TestClient asks for httpx2; httpx still works
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

TOKEN_HEADER = "X-Session-Token"
BASE_URL = "http://127.0.0.1"
_SESSION_PATH = re.compile(r"^(?:https?://[^/]+)?/api/sessions/([^/?#]+)")


LIT_PIXELS = """(canvas) => {
  const d = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
  let lit = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i + 3] > 100) lit++;
  return lit;
}"""
"""A page function: how many pixels of a canvas are drawn (alpha > 100), for browser tests of a drawing."""


class AppClient(TestClient):
    """A TestClient on ``http://127.0.0.1`` that sends the tokens of the sessions it created."""

    def __init__(self, app: Any, *, tokens: bool = True, **kwargs: Any) -> None:
        kwargs.setdefault("base_url", BASE_URL)
        super().__init__(app, **kwargs)
        self.send_tokens = tokens
        self.tokens: dict[str, str] = {}
        """Session id -> token, of every session this client created."""

    def request(self, method: str, url: Any, **kwargs: Any) -> Any:  # type: ignore[override]
        path = str(url)
        headers = dict(kwargs.pop("headers", None) or {})
        if self.send_tokens and not any(k.lower() == TOKEN_HEADER.lower() for k in headers):
            token = self._token_for(path)
            if token:
                headers[TOKEN_HEADER] = token
        response = super().request(method, url, headers=headers, **kwargs)
        if (
            method.upper() == "POST"
            and response.status_code == 201
            and path.rstrip("/")
            in (
                "/api/sessions",
                "/api/compare",
            )
        ):
            body = response.json()
            for s in body.get("sessions", [body]):
                self.tokens[s["id"]] = s["token"]
        return response

    def websocket_connect(self, url: str, *args: Any, **kwargs: Any) -> Any:  # type: ignore[override]
        token = self._token_for(url) if self.send_tokens else None
        headers = dict(kwargs.pop("headers", None) or {})
        if token and "ticket=" not in url and not any(k.lower() == TOKEN_HEADER.lower() for k in headers):
            headers[TOKEN_HEADER] = token
        kwargs["headers"] = headers
        if url.startswith("/"):  # starlette's TestClient would send it to ws://testserver
            url = "ws://" + BASE_URL.split("://", 1)[1] + url
        return super().websocket_connect(url, *args, **kwargs)

    def _token_for(self, path: str) -> str | None:
        if path.split("?")[0].rstrip("/") == "/api/sessions" or path.startswith("/api/recordings"):
            return ",".join(self.tokens.values()) or None
        m = _SESSION_PATH.match(path)
        return self.tokens.get(m.group(1)) if m else None


def new_session(client: TestClient, **body: Any) -> tuple[str, dict[str, str]]:
    """Create a session (201 expected); its id and the headers that carry its token."""
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    s = r.json()
    return s["id"], {TOKEN_HEADER: s["token"]}


def free_port() -> int:
    """A loopback port no one listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def serving(server: Any, timeout: float = 60.0, **run_kwargs: Any) -> Iterator[None]:
    """Run a ``uvicorn.Server`` in a daemon thread until the block ends; a clear error if it does not start."""
    thread = threading.Thread(target=server.run, kwargs=run_kwargs, daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the app server did not start")
        time.sleep(0.1)
    try:
        yield
    finally:
        server.should_exit = True
        thread.join(timeout=30)

"""Who may talk to the app, and what a browser may do with its pages: ASGI middleware around the whole app.

* Host names: starlette's ``TrustedHostMiddleware`` answers 400 to a ``Host`` the server does not
  serve (:attr:`~app.settings.ServerSettings.served_hosts`), so a page of ``evil.example`` that
  resolves to 127.0.0.1 (DNS rebinding) cannot talk to a loopback server.
* Origins (:class:`OriginCheckMiddleware`): a WebSocket or a state-changing request (POST, PUT,
  PATCH, DELETE) whose ``Origin`` is not the server's own (the scheme-less ``Host`` it was sent to)
  is refused, 403 or close code 4403.  A request without ``Origin`` (curl, a script) is let through:
  browsers always send one on these requests.
* The app-wide token (:class:`AppTokenMiddleware`), as Jupyter does beyond loopback: every request
  needs it, from ``?app_token=`` (which sets an HttpOnly, SameSite=Strict cookie, so the page's own
  requests carry it), the cookie, or ``Authorization: Bearer``.
* Security headers (:class:`SecurityHeadersMiddleware`) on every HTTP response: ``nosniff``, no
  referrer (tickets and signed links travel in URLs), framing by the app's own pages only, and a content security
  policy that keeps the page to the app's own origin (no CDN, no inline script).
* Session tokens in URLs (:class:`TokenInUrlMiddleware`): an ``/api/`` request with a ``token`` query parameter
  answers 401 saying to send the ``X-Session-Token`` header (or, where no header can be sent, a ticket): a
  token in a URL would reach logs and histories even where the log redacts it.
* Logs (:class:`RedactSecrets`): uvicorn's access and error loggers print request lines with their query strings;
  every ``token``, ``app_token``, ``key`` or ``ticket`` value in them is written as ``REDACTED``, so whoever reads
  the log holds no session.
* Request size: a body over ``max_body_bytes`` answers 413, at once when its ``Content-Length`` says
  so (:class:`DeclaredSizeMiddleware`), else when starlette's ``RequestBodyLimitMiddleware`` has
  counted that much of a streamed one.
"""

from __future__ import annotations

import http.cookies
import json
import logging
import re
import secrets
from collections.abc import Iterable
from urllib.parse import parse_qs, urlsplit

from fastapi import FastAPI
from starlette.datastructures import Headers
from starlette.middleware.body_limit import RequestBodyLimitMiddleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.settings import ServerSettings

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
APP_TOKEN_QUERY = "app_token"
PAGE_POLICY = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; connect-src 'self'; "
    "frame-src 'self' http: https:; object-src 'none'; base-uri 'self'; form-action 'self'; frame-ancestors 'self'"
)
"""The page's content security policy: its own scripts, styles and sockets; frames (viser's may be on its port)."""
VIEWER_POLICY = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; worker-src 'self' blob:; connect-src 'self' data: blob:; font-src 'self' data:; "
    "object-src 'none'; base-uri 'self'; frame-ancestors 'self'"
)
"""rerun's bundled web viewer (``/rerun/``): wasm and its inline start-up script; its page's Google fonts and
analytics script are blocked, and it reaches recordings and the live stream through the app's own origin."""
FRAMED_APP_POLICY = "frame-ancestors 'self'; object-src 'none'"
"""Pages of bundled apps relayed through the app (viser under ``/viser/``): framed by the app's page only."""


SECRET_PARAMETERS = ("token", "app_token", "key", "ticket")
"""Query parameters whose values are secrets (session and app tokens, signed-link keys, stream tickets)."""
_SECRET_VALUE = re.compile(
    r"(?i)((?:^|[?&;\s]|%3F|%26)(?:" + "|".join(SECRET_PARAMETERS) + r")(?:=|%3D))(?:[^&;\s\"'%]|%(?!26|3F|3D))*"
)
"""A secret parameter's value, also inside a percent-encoded URL (viser's ``?websocket=ws%3A...%3Fticket%3D...``)."""
REDACTED = "REDACTED"
REDACTED_LOGGERS = ("uvicorn.access", "uvicorn.error", "uvicorn")


def redact(text: str) -> str:
    """``text`` with the value of every secret query parameter (:data:`SECRET_PARAMETERS`) replaced."""
    return _SECRET_VALUE.sub(lambda m: m.group(1) + REDACTED, text)


class RedactSecrets(logging.Filter):
    """Rewrites a log record's message and string arguments through :func:`redact` (uvicorn passes the request
    line, query string included, as an argument of ``'%s - "%s %s HTTP/%s" %d'``)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {k: redact(v) if isinstance(v, str) else v for k, v in record.args.items()}
        return True


def redact_server_logs() -> None:
    """Install :class:`RedactSecrets` on uvicorn's loggers (once; a filter on a logger sees its own records)."""
    for name in REDACTED_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactSecrets) for f in logger.filters):
            logger.addFilter(RedactSecrets())


def app_token_cookie(settings: ServerSettings) -> str:
    """The cookie that carries the app-wide token (one per port, as two servers on one host would clash)."""
    return f"probing_app_token_{settings.port}"


def same_origin(origin: str, host: str | None) -> bool:
    """Whether ``Origin`` names the ``Host`` the request was sent to (scheme aside: TLS may end at a proxy)."""
    if not host or origin == "null":
        return False
    try:
        netloc = urlsplit(origin).netloc
    except ValueError:
        return False
    return netloc.lower() == host.lower()


def origin_refusal(origin: str | None, host: str | None) -> str | None:
    """Why a browser request from ``origin`` to ``host`` is refused, None if it is allowed (no Origin: allowed)."""
    if origin is None or same_origin(origin, host):
        return None
    shown = origin if len(origin) <= 80 else origin[:80] + "..."
    return f"cross-origin request from {shown} refused: only pages of this server may use it"


def token_in(headers: Headers, query_string: bytes, cookie_name: str) -> tuple[str | None, bool]:
    """The app-wide token a request carries and whether it came in the query (then a cookie is set)."""
    query = parse_qs(query_string.decode("latin-1")).get(APP_TOKEN_QUERY)
    if query:
        return query[0], True
    auth = headers.get("authorization", "")
    if auth[:7].lower() == "bearer ":
        return auth[7:].strip(), False
    cookie = http.cookies.SimpleCookie()
    try:
        cookie.load(headers.get("cookie", ""))
    except http.cookies.CookieError:
        return None, False
    morsel = cookie.get(cookie_name)
    return (morsel.value if morsel else None), False


async def refuse(scope: Scope, send: Send, status: int, message: str) -> None:
    """Answer a JSON ``{"detail": message}`` with ``status``, or close a WebSocket with ``4000 + status``."""
    if scope["type"] == "websocket":
        await send({"type": "websocket.close", "code": 4000 + status, "reason": message.encode()[:123].decode()})
        return
    body = json.dumps({"detail": message}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class OriginCheckMiddleware:
    """Refuse WebSockets and state-changing requests sent by another origin's page (403 / close 4403)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        checked = scope["type"] == "websocket" or (scope["type"] == "http" and scope["method"] not in SAFE_METHODS)
        if checked:
            headers = Headers(scope=scope)
            why = origin_refusal(headers.get("origin"), headers.get("host"))
            if why is not None:
                await refuse(scope, send, 403, why)
                return
        await self.app(scope, receive, send)


class TokenInUrlMiddleware:
    """401 to an ``/api/`` HTTP request whose URL carries ``?token=`` (WebSockets: the stream route closes 4401)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["path"].startswith("/api/"):
            if "token" in parse_qs(scope.get("query_string", b"").decode("latin-1"), keep_blank_values=True):
                from app.deps import TOKEN_IN_URL  # app.deps imports the sessions; this module stays light

                await refuse(scope, send, 401, TOKEN_IN_URL)
                return
        await self.app(scope, receive, send)


class DeclaredSizeMiddleware:
    """Answer 413 at once, saying the limit, to a request whose ``Content-Length`` is over it (before its body).

    Bodies without a length (chunked) are counted by starlette's ``RequestBodyLimitMiddleware`` inside.
    """

    def __init__(self, app: ASGIApp, max_body_size: int) -> None:
        self.app = app
        self.max_body_size = max_body_size

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            length = Headers(scope=scope).get("content-length", "")
            if length.isdigit() and int(length) > self.max_body_size:
                limit = self.max_body_size
                await refuse(
                    scope, send, 413, f"the request body is over {limit} bytes; send at most {limit // 1024} kB"
                )
                return
        await self.app(scope, receive, send)


class AppTokenMiddleware:
    """Every request needs the app-wide token (Jupyter's scheme): 401 / close 4401 without it."""

    def __init__(self, app: ASGIApp, token: str, cookie_name: str) -> None:
        self.app = app
        self.token = token
        self.cookie_name = cookie_name

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        given, from_query = token_in(Headers(scope=scope), scope.get("query_string", b""), self.cookie_name)
        if not given or not secrets.compare_digest(given.encode(), self.token.encode()):
            await refuse(
                scope, send, 401, "this server needs its access token: open the URL it printed at start-up "
                f"(.../?{APP_TOKEN_QUERY}=...) or send 'Authorization: Bearer <token>'"
            )  # fmt: skip
            return
        if not from_query or scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        cookie = f"{self.cookie_name}={self.token}; Path=/; HttpOnly; SameSite=Strict".encode()

        async def send_with_cookie(message: Message) -> None:
            if message["type"] == "http.response.start":
                message = {**message, "headers": [*message.get("headers", []), (b"set-cookie", cookie)]}
            await send(message)

        await self.app(scope, receive, send_with_cookie)


class SecurityHeadersMiddleware:
    """``nosniff``, no referrer, same-origin framing and a content security policy on every HTTP response."""

    def __init__(self, app: ASGIApp, policies: Iterable[tuple[str, str]] = ()) -> None:
        self.app = app
        self.policies = tuple(policies)  # (path prefix, policy), first match wins; else PAGE_POLICY

    def policy_for(self, path: str) -> str:
        return next((policy for prefix, policy in self.policies if path.startswith(prefix)), PAGE_POLICY)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = [
            (b"x-content-type-options", b"nosniff"),
            (b"referrer-policy", b"no-referrer"),
            (b"x-frame-options", b"SAMEORIGIN"),
            (b"content-security-policy", self.policy_for(scope["path"]).encode()),
        ]

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                present = {k.lower() for k, _ in message.get("headers", [])}
                added = [(k, v) for k, v in extra if k not in present]
                message = {**message, "headers": [*message.get("headers", []), *added]}
            await send(message)

        await self.app(scope, receive, send_with_headers)


def add_protection(app: FastAPI, settings: ServerSettings) -> None:
    """Put the checks around ``app``, outermost first: headers, Host, app token, Origin, tokens in URLs, body size;
    and keep secrets out of the server's logs."""
    redact_server_logs()
    app.add_middleware(RequestBodyLimitMiddleware, max_body_size=settings.max_body_bytes)  # added first: innermost
    app.add_middleware(DeclaredSizeMiddleware, max_body_size=settings.max_body_bytes)
    app.add_middleware(TokenInUrlMiddleware)
    app.add_middleware(OriginCheckMiddleware)
    if settings.app_token:
        app.add_middleware(AppTokenMiddleware, token=settings.app_token, cookie_name=app_token_cookie(settings))
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(settings.served_hosts), www_redirect=False)
    app.add_middleware(SecurityHeadersMiddleware, policies=[("/rerun", VIEWER_POLICY), ("/viser", FRAMED_APP_POLICY)])

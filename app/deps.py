"""FastAPI dependencies as ``Annotated`` aliases (the FastAPI template's style), and sessions as capabilities.

Every session has a random token (:attr:`app.sessions.Session.token`), returned once by
``POST /api/sessions`` and ``POST /api/compare``.  A request about a session must present it as the
``X-Session-Token`` header: without it the answer is 401, with a wrong one 403.  Knowing a session's id alone
gives nothing.  A token in the URL (``?token=``) is refused with 401 saying to use the header: URLs reach access
logs, histories and ``Referer`` headers.  Where a browser cannot send a header it presents a ticket
(:mod:`app.tickets`) instead: the stream WebSocket (``?ticket=`` of purpose ``stream``, checked in
:mod:`app.routes.stream`) and a plain ``GET`` link of a session route (an export, a frame: ``?ticket=`` of purpose
``download``, checked here, so every route that takes :data:`LiveSession` accepts it).
"""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, HTTPException
from fastapi.security import APIKeyHeader
from starlette.requests import HTTPConnection

from app.agent import InspectedAgent
from app.sessions import Session, SessionManager
from app.settings import ServerSettings
from app.tickets import TicketBook

TOKEN_HEADER = "X-Session-Token"
TOKEN_QUERY = "token"
"""A query parameter that is refused (401): a token in a URL would reach the logs."""
TICKET_QUERY = "ticket"
SHOWN_ID_CHARS = 40
"""How much of a client's session id an error message repeats (a 60 kB id is not echoed back)."""

_token_header = APIKeyHeader(
    name=TOKEN_HEADER, auto_error=False, description="the session's token (POST /api/sessions returns it)"
)
TOKEN_IN_URL = (
    f"a session token in the URL ('?{TOKEN_QUERY}=') is refused, as URLs reach logs and histories: send it as the "
    f"{TOKEN_HEADER} header, or where a header cannot be sent use a ticket from POST /api/sessions/{{id}}/ticket"
)


def get_settings(conn: HTTPConnection) -> ServerSettings:
    return conn.app.state.settings


def get_agent(conn: HTTPConnection) -> InspectedAgent:
    return conn.app.state.agent


def get_manager(conn: HTTPConnection) -> SessionManager:
    return conn.app.state.manager


def get_agents(conn: HTTPConnection) -> dict[str, InspectedAgent]:
    return conn.app.state.manager.agents


def get_tickets(conn: HTTPConnection) -> TicketBook:
    return conn.app.state.tickets


Settings = Annotated[ServerSettings, Depends(get_settings)]
Agent = Annotated[InspectedAgent, Depends(get_agent)]
Manager = Annotated[SessionManager, Depends(get_manager)]
Agents = Annotated[dict[str, InspectedAgent], Depends(get_agents)]
Tickets = Annotated[TicketBook, Depends(get_tickets)]


class SessionRefused(Exception):
    """A request about a session that may not have it: ``status`` (404, 401, 403 or 410) and why."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def shown_id(session_id: str) -> str:
    """A client's session id as error messages repeat it: cut to :data:`SHOWN_ID_CHARS` characters."""
    return repr(session_id if len(session_id) <= SHOWN_ID_CHARS else session_id[:SHOWN_ID_CHARS] + "...")


def token_matches(session: Session, token: str | None) -> bool:
    """Whether ``token`` is the session's (compared in constant time)."""
    return bool(token) and secrets.compare_digest(token.encode(), session.token.encode())


def session_for(manager: SessionManager, session_id: str, token: str | None, crashed_ok: bool = False) -> Session:
    """The live session ``session_id`` if ``token`` is its token; :class:`SessionRefused` otherwise.

    A session whose thread crashed is refused with 410 and the error, unless ``crashed_ok`` (to delete it).
    """
    try:
        session = manager.get(session_id)
    except KeyError:
        raise SessionRefused(404, f"no session {shown_id(session_id)}; create one with POST /api/sessions") from None
    if not token:
        raise SessionRefused(
            401, f"send the session's token (from POST /api/sessions) as the {TOKEN_HEADER} header"
        )  # fmt: skip
    if not token_matches(session, token):
        raise SessionRefused(403, f"that is not the token of session {shown_id(session_id)}")
    if session.error is not None and not crashed_ok:
        raise SessionRefused(
            410, f"session {session.id} stopped after an error ({type(session.error).__name__}: {session.error}); "
            "create a new one with POST /api/sessions"
        )  # fmt: skip
    return session


def token_in_url(conn: HTTPConnection) -> bool:
    """Whether the request's URL carries a ``token`` query parameter (refused: :data:`TOKEN_IN_URL`)."""
    return TOKEN_QUERY in conn.query_params


def presented_tokens(conn: HTTPConnection) -> set[str]:
    """The session tokens a request presents in its ``X-Session-Token`` header (comma-separated)."""
    return {t.strip() for t in conn.headers.get(TOKEN_HEADER, "").split(",") if t.strip()}


def _token_or_download_ticket(conn: HTTPConnection, session_id: str, header: str | None) -> str | None:
    """The header's token; else, on a ``GET`` with a ``download`` ticket for this session, the session's own token
    (the ticket is spent); else None.  A ``?token=`` is refused with 401."""
    if token_in_url(conn):
        raise HTTPException(401, TOKEN_IN_URL)
    if header:
        return header
    ticket = conn.query_params.get(TICKET_QUERY)
    if ticket and conn.scope.get("method") in ("GET", "HEAD"):
        opened = conn.app.state.tickets.redeem(ticket, "download")
        if opened is None:
            raise HTTPException(
                401, "that ticket is spent, expired or not a download ticket: get a new one with "
                "POST /api/sessions/{id}/ticket {\"purpose\": \"download\"}"
            )  # fmt: skip
        if session_id in opened:
            try:
                return conn.app.state.manager.get(session_id).token
            except KeyError:
                return None
        raise HTTPException(403, f"that ticket is not one of session {shown_id(session_id)}")
    return None


def get_session(
    session_id: str, manager: Manager, conn: HTTPConnection, header: Annotated[str | None, Depends(_token_header)]
) -> Session:
    """The session of the path if the request carries its token (or a download ticket for it); else 404, 401,
    403 or 410 saying why.  Every session route takes it, so a new route gets the same check."""
    token = _token_or_download_ticket(conn, session_id, header)
    session = _session_or_http_error(manager, session_id, token, crashed_ok=False)
    session.touch()
    return session


def get_any_session(
    session_id: str, manager: Manager, conn: HTTPConnection, header: Annotated[str | None, Depends(_token_header)]
) -> Session:
    """As :func:`get_session`, a crashed session included."""
    token = _token_or_download_ticket(conn, session_id, header)
    return _session_or_http_error(manager, session_id, token, crashed_ok=True)


def _session_or_http_error(manager: SessionManager, session_id: str, token: str | None, crashed_ok: bool) -> Session:
    try:
        return session_for(manager, session_id, token, crashed_ok=crashed_ok)
    except SessionRefused as e:
        raise HTTPException(e.status, e.message) from None


LiveSession = Annotated[Session, Depends(get_session)]
AnySession = Annotated[Session, Depends(get_any_session)]

"""FastAPI dependencies as ``Annotated`` aliases (the FastAPI template's style), and sessions as capabilities.

Every session has a random token (:attr:`app.sessions.Session.token`), returned once by
``POST /api/sessions`` and ``POST /api/compare``.  A request about a session must present it,
as the ``X-Session-Token`` header or, where a browser cannot set a header (the stream
WebSocket, ``<img>`` frame URLs), as the ``token`` query parameter: without it the answer is
401, with a wrong one 403.  Knowing a session's id alone gives nothing.
"""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, HTTPException
from fastapi.security import APIKeyHeader, APIKeyQuery
from starlette.requests import HTTPConnection

from app.agent import InspectedAgent
from app.sessions import Session, SessionManager
from app.settings import ServerSettings

TOKEN_HEADER = "X-Session-Token"
TOKEN_QUERY = "token"
SHOWN_ID_CHARS = 40
"""How much of a client's session id an error message repeats (a 60 kB id is not echoed back)."""

_token_header = APIKeyHeader(
    name=TOKEN_HEADER, auto_error=False, description="the session's token (POST /api/sessions returns it)"
)
_token_query = APIKeyQuery(
    name=TOKEN_QUERY, auto_error=False, description="the session's token, where a header cannot be sent"
)


def get_settings(conn: HTTPConnection) -> ServerSettings:
    return conn.app.state.settings


def get_agent(conn: HTTPConnection) -> InspectedAgent:
    return conn.app.state.agent


def get_manager(conn: HTTPConnection) -> SessionManager:
    return conn.app.state.manager


def get_agents(conn: HTTPConnection) -> dict[str, InspectedAgent]:
    return conn.app.state.manager.agents


Settings = Annotated[ServerSettings, Depends(get_settings)]
Agent = Annotated[InspectedAgent, Depends(get_agent)]
Manager = Annotated[SessionManager, Depends(get_manager)]
Agents = Annotated[dict[str, InspectedAgent], Depends(get_agents)]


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
            401, f"send the session's token (from POST /api/sessions) as the {TOKEN_HEADER} header "
            f"or the '{TOKEN_QUERY}' query parameter"
        )  # fmt: skip
    if not token_matches(session, token):
        raise SessionRefused(403, f"that is not the token of session {shown_id(session_id)}")
    if session.error is not None and not crashed_ok:
        raise SessionRefused(
            410, f"session {session.id} stopped after an error ({type(session.error).__name__}: {session.error}); "
            "create a new one with POST /api/sessions"
        )  # fmt: skip
    return session


def presented_tokens(conn: HTTPConnection) -> set[str]:
    """The session tokens a request presents: its ``X-Session-Token`` header (comma-separated) and ``token``."""
    values = [conn.headers.get(TOKEN_HEADER, ""), conn.query_params.get(TOKEN_QUERY, "")]
    return {t.strip() for v in values for t in v.split(",") if t.strip()}


def get_session(
    session_id: str,
    manager: Manager,
    header: Annotated[str | None, Depends(_token_header)],
    query: Annotated[str | None, Depends(_token_query)],
) -> Session:
    """The session of the path if the request carries its token; else 404, 401, 403 or 410 saying why."""
    session = _session_or_http_error(manager, session_id, header or query, crashed_ok=False)
    session.touch()
    return session


def get_any_session(
    session_id: str,
    manager: Manager,
    header: Annotated[str | None, Depends(_token_header)],
    query: Annotated[str | None, Depends(_token_query)],
) -> Session:
    """As :func:`get_session`, a crashed session included."""
    return _session_or_http_error(manager, session_id, header or query, crashed_ok=True)


def _session_or_http_error(manager: SessionManager, session_id: str, token: str | None, crashed_ok: bool) -> Session:
    try:
        return session_for(manager, session_id, token, crashed_ok=crashed_ok)
    except SessionRefused as e:
        raise HTTPException(e.status, e.message) from None


LiveSession = Annotated[Session, Depends(get_session)]
AnySession = Annotated[Session, Depends(get_any_session)]

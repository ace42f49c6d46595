"""FastAPI dependencies as ``Annotated`` aliases (the FastAPI template's style)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException
from starlette.requests import HTTPConnection

from app.agent import InspectedAgent
from app.sessions import Session, SessionManager
from app.settings import ServerSettings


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


def get_session(session_id: str, manager: Manager) -> Session:
    """The session of the path, or 404."""
    try:
        session = manager.get(session_id)
    except KeyError:
        raise HTTPException(404, f"no session {session_id!r}; create one with POST /api/sessions") from None
    session.touch()
    return session


LiveSession = Annotated[Session, Depends(get_session)]

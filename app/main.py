"""The inspection web app's factory: lifespan, routers and the static page, nothing else."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from app.agent import InspectedAgent, load_agents
from app.errors import add_error_handlers
from app.insight.room_copy import RoomWorker
from app.recording_service import RecordingService
from app.routes import agents as agents_route
from app.routes import (
    compare,
    health,
    insight,
    knowledge,
    moments,
    recordings,
    rerun_relay,
    sessions,
    steps,
    stream,
    trust,
    viser_relay,
    vocabulary,
)
from app.routes import viser as viser_route
from app.security import add_protection
from app.sessions import SessionManager, reap_forever
from app.settings import ServerSettings
from app.tickets import TicketBook

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"


def create_app(settings: ServerSettings | None = None, agents: dict[str, InspectedAgent] | None = None) -> FastAPI:
    """The FastAPI app serving ``settings``'s agents; its lifespan owns the sessions and frees them all.

    ``agents`` is a registry already built by :func:`app.agent.load_agents` (``python -m app`` loads it
    before serving, to report a bad checkpoint plainly); without it the lifespan builds one.
    """
    settings = settings or ServerSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        registry = agents or await asyncio.to_thread(load_agents, settings)
        agent = next(iter(registry.values()))  # the main agent comes first
        manager = SessionManager(agent, settings, registry)
        app.state.settings, app.state.agent, app.state.manager = settings, agent, manager
        app.state.tickets = TicketBook(settings.ticket_seconds)
        app.state.recordings = RecordingService(settings)  # rerun's viewer and gRPC server start on first use
        app.state.insight = RoomWorker()  # the insight views' copies of the rooms, on a thread of their own
        app.state.viser = None
        if settings.viser:  # imported here: apps without the 3D view never load viser
            from app.viser_view import ViserView

            app.state.viser = await asyncio.to_thread(ViserView, manager, settings, insight=app.state.insight)
        reaper = asyncio.create_task(reap_forever(manager, settings.reap_interval_seconds))
        try:
            yield
        finally:
            reaper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reaper
            if app.state.viser is not None:  # stops viser's server and frees its port
                await asyncio.to_thread(app.state.viser.close)
            await asyncio.to_thread(manager.shutdown)  # each session's end finishes its recordings
            await asyncio.to_thread(app.state.recordings.close)
            await asyncio.to_thread(app.state.insight.close)

    app = FastAPI(
        title="Probing emergent semantics: agent inspector",
        description="Ask an agent what it knows about the room it explores (Das, Carnevale et al., ICML 2020).",
        version="0.1.0",
        lifespan=lifespan,
        docs_url=None,  # FastAPI's /docs and /redoc pages load their scripts from CDNs; /openapi.json stays
        redoc_url=None,
    )
    add_protection(app, settings)
    add_error_handlers(app)
    for module in (
        health,
        sessions,
        steps,
        knowledge,
        insight,
        stream,
        vocabulary,
        agents_route,
        compare,
        viser_route,
        recordings,
        moments,
        trust,
    ):
        app.include_router(module.router)
    app.include_router(recordings.viewer_router)
    app.include_router(viser_relay.router)
    app.include_router(rerun_relay.router)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html")

    return app

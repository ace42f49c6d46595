"""The inspection web app's factory (issue 5): lifespan, routers and the static page, nothing else."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from app.agent import load_inspected_agent
from app.routes import health, sessions, stream, vocabulary
from app.sessions import SessionManager, reap_forever
from app.settings import ServerSettings

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"


def create_app(settings: ServerSettings | None = None) -> FastAPI:
    """The FastAPI app serving ``settings``'s agent; its lifespan owns the sessions and frees them all."""
    settings = settings or ServerSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        agent = await asyncio.to_thread(load_inspected_agent, settings)
        manager = SessionManager(agent, settings)
        app.state.settings, app.state.agent, app.state.manager = settings, agent, manager
        reaper = asyncio.create_task(reap_forever(manager, settings.reap_interval_seconds))
        try:
            yield
        finally:
            reaper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reaper
            await asyncio.to_thread(manager.shutdown)

    app = FastAPI(
        title="Probing emergent semantics: agent inspector",
        description="Ask an agent what it knows about the room it explores (Das, Carnevale et al., ICML 2020).",
        version="0.1.0",
        lifespan=lifespan,
    )
    for module in (health, sessions, stream, vocabulary):
        app.include_router(module.router)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html")

    return app

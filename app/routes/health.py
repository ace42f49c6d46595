"""``GET /api/health``: the server is up, which agent it runs, how many sessions are open."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import Agent, Manager, Settings

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health")
def health(agent: Agent, manager: Manager, settings: Settings) -> dict[str, object]:
    """Liveness, the agent (``untrained`` is true without a checkpoint) and the session count."""
    return {
        "status": "ok",
        "agent": agent.describe(),
        "sessions": len(manager),
        "max_sessions": settings.max_sessions,
    }

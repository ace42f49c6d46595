"""``GET /api/agents``: the agents a session can run (the default first), for the picker and compare mode."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import Agent, Agents
from app.schemas import AgentList
from app.sessions import COMPARE_SIZES

router = APIRouter(prefix="/api", tags=["agents"])


@router.get("/agents", response_model=AgentList)
def list_agents(agents: Agents, agent: Agent) -> dict[str, object]:
    """Every loaded agent: its name (what ``agent`` takes elsewhere), kind, and whether it and its probe are trained."""
    return {"agents": [a.describe() for a in agents.values()], "default": agent.name, "compare_sizes": COMPARE_SIZES}

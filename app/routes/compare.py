"""``POST /api/compare``: compare mode, 2 or 3 agents in the same room answering the same question side by side.

Each agent gets a session of its own (its own thread, policy and stream) in a room of the same
seed and level, so the objects are identical; every session takes a slot of ``max_sessions``.
The page then streams each session and sends the same question to each.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from app.deps import Manager
from app.schemas import CompareGroup, CompareRequest
from app.sessions import SessionLimitError

router = APIRouter(prefix="/api", tags=["compare"])


@router.post(
    "/compare",
    status_code=201,
    response_model=CompareGroup,
    responses={503: {"description": "not enough free session slots for the group"}},
)
def create_compare_group(body: CompareRequest, manager: Manager) -> dict[str, object]:
    """Start one session per agent, all in the room of ``seed`` (random if absent) suggesting a ``level`` question."""
    try:
        group, sessions = manager.create_group(body.agents, seed=body.seed, level=body.level)
    except SessionLimitError as e:
        raise HTTPException(503, str(e), headers={"Retry-After": "10"}) from None
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    statuses = [{**s.status(), "token": s.token} for s in sessions]
    return {"group": group, "seed": statuses[0]["seed"], "level": statuses[0]["level"], "sessions": statuses}

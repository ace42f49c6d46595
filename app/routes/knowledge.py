"""What the room holds and what the agent knows of it: ``/suggestions`` and ``/knowledge`` of a session.

* ``GET /api/sessions/{id}/suggestions``: valid questions of this episode's room across the levels, each
  with exactly one correct answer here (the page shows them as chips).
* ``GET /api/sessions/{id}/knowledge``: for every object of the room, whether the agent has seen it and the
  probability the probe gives the right answer to its colour and shape questions, on the current state.

Both take the session's token like every session route (:data:`app.deps.LiveSession`).
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from app.deps import LiveSession
from app.schemas import Knowledge, Suggestions
from app.suggestions import room_suggestions

router = APIRouter(prefix="/api/sessions", tags=["sessions"])
_NOT_FOUND = {404: {"description": "no such session"}, 401: {"description": "no session token"}}


@router.get("/{session_id}/suggestions", response_model=Suggestions, responses=_NOT_FOUND)
def suggest_questions(session: LiveSession) -> dict[str, object]:
    """Questions this room answers (one or two per level it has), drawn afresh for every episode."""
    snap = session.snapshot()
    questions = room_suggestions(snap.objects, session.agent.qcfg, seed=snap.seed)
    return {
        "episode": snap.episode,
        "questions": [q.text for q in questions],
        "levels": [q.level for q in questions],
    }


@router.get("/{session_id}/knowledge", response_model=Knowledge, responses=_NOT_FOUND)
def read_knowledge(session: LiveSession) -> dict[str, object]:
    """Each object: seen or not, and the probe's probability of the right colour and shape (null: no valid question).

    Asking keeps the session computing it after every step for a few seconds (the page's stream asks for it
    while it shows the rings).
    """
    snap = session.request("knowledge")
    if snap.knowledge is None:  # the session stopped before it could compute it
        raise HTTPException(503, "the session could not read the probe now; try again", headers={"Retry-After": "1"})
    return {**snap.knowledge, "episode": snap.episode, "probe": session.probe}

"""Rewinding a session: the steps of its current episode as they were shown live (:mod:`app.sessions.history`).

* ``GET /api/sessions/{id}/steps``: the kept steps, oldest first, and the bytes they hold;
* ``GET /api/sessions/{id}/steps/{t}``: step t's counters, the followed question's top 5 and the knowledge;
* ``GET /api/sessions/{id}/steps/{t}/frames/{ego,ego_hd,map}.jpg``: its images.

``POST /api/sessions/{id}/answer`` with ``"step": t`` asks a new question on step t's state;
see :mod:`app.routes.sessions`.
Each takes the session's token like every session route (:data:`app.deps.LiveSession`).
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response

from app.answers import answer_update
from app.deps import LiveSession, Settings
from app.questions import check_question
from app.schemas import StepList, StepView
from app.sessions import Session
from app.sessions.history import KeptStep
from env.actions import ACTIONS

router = APIRouter(prefix="/api/sessions", tags=["rewind"])
VIEWS = ("ego", "ego_hd", "map")
_ERRORS = {
    404: {"description": "no such session, or that step is not kept"},
    401: {"description": "no session token"},
    403: {"description": "not this session's token"},
}


def kept_step(session: Session, step: int) -> KeptStep:
    """Step ``step`` of the session's current episode; 404 saying which steps are kept if it is not."""
    kept = session.history.get(step)
    if kept is None:
        raise HTTPException(404, session.history.describe_missing(step))
    return kept


def _action_name(action: int | None) -> str | None:
    return None if action is None else ACTIONS[action]


@router.get("/{session_id}/steps", response_model=StepList, responses=_ERRORS)
def list_steps(session: LiveSession, settings: Settings) -> dict[str, object]:
    """The steps of the current episode kept for rewinding (the oldest go past ``max_kept_steps``)."""
    kept = session.history.steps()
    return {
        "episode": session.snapshot().episode if not kept else kept[0].snapshot.episode,
        "steps": [
            {
                "step": k.snapshot.step,
                "action": _action_name(k.action),
                "driver": k.driver,
                "reward": k.snapshot.reward,
                "done": k.snapshot.done,
                "hd": k.snapshot.ego_hd_jpeg is not None,
                "knowledge": k.snapshot.knowledge is not None,
            }
            for k in kept
        ],
        "max_kept_steps": settings.max_kept_steps,
        "bytes": sum(k.nbytes() for k in kept),
    }


@router.get("/{session_id}/steps/{step}", response_model=StepView, responses=_ERRORS)
def read_step(step: int, session: LiveSession, settings: Settings) -> dict[str, object]:
    """Step ``step`` as it was streamed: the session's counters then, the followed question's top 5 (the fields of
    ``POST .../answer``; all null if none was followed) and the knowledge (null unless it was computed then)."""
    kept = kept_step(session, step)
    snap = kept.snapshot
    question, top = None, None
    if snap.live is not None:  # the question was checked when it was followed
        question = check_question(snap.live.question, session.agent.vocab, settings.max_question_chars)
        top = snap.live.answers
    answer = answer_update(session, question, snap, top).model_copy(update={"probe": kept.probe})
    base = f"/api/sessions/{session.id}/steps/{snap.step}/frames"
    return {
        "id": session.id,
        **{k: getattr(snap, k) for k in ("episode", "step", "seed", "level", "suggested_question", "reward")},
        **{k: getattr(snap, k) for k in ("episode_return", "visits", "done")},
        "action": _action_name(kept.action),
        "driver": kept.driver,
        "answer": answer,
        "knowledge": None
        if snap.knowledge is None
        else {**snap.knowledge, "episode": snap.episode, "probe": kept.probe},
        "frames": {
            "ego": f"{base}/ego.jpg",
            "ego_hd": f"{base}/ego_hd.jpg" if snap.ego_hd_jpeg is not None else None,
            "map": f"{base}/map.jpg",
        },
    }


@router.get("/{session_id}/steps/{step}/frames/{view}.jpg", responses={**_ERRORS, 200: {"content": {"image/jpeg": {}}}})
def read_step_frame(step: int, view: str, session: LiveSession) -> Response:
    """Step ``step``'s egocentric view (``ego``), its HD camera (``ego_hd``, if rendered then) or map, as JPEG."""
    if view not in VIEWS:
        raise HTTPException(404, f"no view {view!r}; choose {', '.join(VIEWS)}")
    snap = kept_step(session, step).snapshot
    frame = {"ego": snap.ego_jpeg, "ego_hd": snap.ego_hd_jpeg, "map": snap.map_jpeg}[view]
    if frame is None:
        raise HTTPException(
            404, f"step {step} has no ego_hd view: the HD camera is rendered only while a client wants it"
        )
    # The URL names the step, not the episode: the next episode's step t is another image.
    return Response(frame, media_type="image/jpeg", headers={"Cache-Control": "no-store"})

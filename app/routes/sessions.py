"""Sessions under ``/api/sessions``: create, list, read, delete, control, a person's actions, frames and answers."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, Response
from pydantic import Field

from app.answers import answer_update
from app.deps import AnySession, LiveSession, Manager, Settings, Tickets, presented_tokens, token_matches
from app.moments import Replay, decode_actions
from app.questions import QuestionRejected, check_question
from app.routes.steps import kept_step
from app.schemas import (
    Act,
    AnswerUpdate,
    AskQuestion,
    Control,
    CreatedSession,
    CreateSession,
    QuestionProblem,
    RequestBody,
    SessionInfo,
    SessionList,
)
from app.sessions import DriverConflict, SessionLimitError
from app.tickets import Purpose

router = APIRouter(prefix="/api/sessions", tags=["sessions"])

_BUSY = {503: {"description": "every session slot is in use"}}
_CONFLICT = {
    409: {"description": "a command for the other driver (play or step while a person drives, or the reverse)"}
}
_NOT_FOUND = {
    404: {"description": "no such session"},
    401: {"description": "no session token (the X-Session-Token header; a `token` query parameter is refused)"},
    403: {"description": "not this session's token"},
}


@router.post("", status_code=201, response_model=CreatedSession, responses=_BUSY)
def create_session(body: CreateSession, manager: Manager, settings: Settings, response: Response) -> dict[str, object]:
    """Start an episode of ``agent`` (the default one if absent) in a room (random, or ``seed``) asking ``level``, its
    policy's sampler seeded by ``policy_seed`` (else the room's seed); with ``step``, ``actions`` or ``question`` (a
    moment, ``GET .../moment``) the first episode is replayed to ``step`` (a person's ``actions`` in place of the
    policy's draws, ``question`` followed from step 0) and the session waits there, paused.

    The reply's ``token`` is the session's capability: every request about the session must send it.
    """
    replay = None
    if body.step is not None or body.actions is not None or body.question is not None:
        try:
            actions = decode_actions(body.actions or "", body.step)
        except ValueError as e:
            raise HTTPException(422, str(e)) from None
        question = None
        if body.question is not None:
            vocab = manager.agents[body.agent].vocab if body.agent in manager.agents else manager.agent.vocab
            try:
                question = check_question(body.question, vocab, settings.max_question_chars)
            except QuestionRejected as e:
                raise HTTPException(422, e.detail()) from None
        replay = Replay(len(actions), tuple(actions), question)
    try:
        session = manager.create(
            seed=body.seed, level=body.level, agent=body.agent, policy_seed=body.policy_seed, probe=body.probe,
            replay=replay,
        )  # fmt: skip
    except SessionLimitError as e:
        raise HTTPException(503, str(e), headers={"Retry-After": "10"}) from None
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    response.headers["Location"] = f"/api/sessions/{session.id}"
    return {**session.status(), "token": session.token}


@router.get("", response_model=SessionList)
def list_sessions(manager: Manager, settings: Settings, request: Request) -> dict[str, object]:
    """The caller's sessions (those whose tokens ``X-Session-Token`` names, comma-separated) and how many are open."""
    tokens = presented_tokens(request)
    sessions = manager.list()
    mine = [s for s in sessions if any(token_matches(s, t) for t in tokens)]
    return {"sessions": [s.status() for s in mine], "open": len(sessions), "max_sessions": settings.max_sessions}


@router.get("/{session_id}", response_model=SessionInfo, responses=_NOT_FOUND)
def read_session(session: LiveSession) -> dict[str, object]:
    """A session's counters and playback state."""
    return session.status()


@router.delete("/{session_id}", status_code=204, responses=_NOT_FOUND)
def delete_session(session: AnySession, manager: Manager) -> Response:
    """Stop a session and free its slot (its stream sockets close)."""
    manager.close(session.id)
    return Response(status_code=204)


@router.post("/{session_id}/control", response_model=SessionInfo, responses={**_NOT_FOUND, **_CONFLICT})
def control_session(body: Control, session: LiveSession, settings: Settings) -> dict[str, object]:
    """Play, pause, single-step, restart the room or draw a new one; ``speed`` sets steps per second, ``auto_next``
    whether a finished episode rolls on to a new room, ``probe`` which probe answers (online or post hoc),
    ``driver`` who picks the actions (``human``: the session pauses and steps only on ``POST .../act``)."""
    try:
        session.control(body.action, body.speed, auto_next=body.auto_next, probe=body.probe, driver=body.driver)
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    except DriverConflict as e:
        raise HTTPException(409, str(e)) from None
    if body.action in ("step", "restart", "new_room"):
        session.wait_idle()
    return session.status()


@router.post("/{session_id}/act", response_model=SessionInfo, responses={**_NOT_FOUND, **_CONFLICT})
def act(body: Act, session: LiveSession) -> dict[str, object]:
    """While a person drives: the room takes ``action`` (GET /api/vocabulary's ``actions``) instead of the policy's,
    the agent consumes the new frame as after its own action, and the reply is the session after the step."""
    try:
        session.act(body.action)
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    except DriverConflict as e:
        raise HTTPException(409, str(e)) from None
    session.wait_idle()
    return session.status()


@router.get("/{session_id}/frames/{view}.jpg", responses={**_NOT_FOUND, 200: {"content": {"image/jpeg": {}}}})
def read_frame(view: str, session: LiveSession) -> Response:
    """The latest egocentric view (``ego``: the agent's input, upscaled; ``ego_hd``: its camera rendered at display
    resolution, ``hd_width`` wide) or top-down map (``map``) as JPEG."""
    if view not in ("ego", "ego_hd", "map"):
        raise HTTPException(404, f"no view {view!r}; choose ego, ego_hd or map")
    snap = session.request("hd") if view == "ego_hd" else session.snapshot()
    frames = {"ego": snap.ego_jpeg, "ego_hd": snap.ego_hd_jpeg, "map": snap.map_jpeg}
    if frames[view] is None:  # the session stopped before it could render it
        raise HTTPException(503, "the session could not render that view now; try again", headers={"Retry-After": "1"})
    return Response(frames[view], media_type="image/jpeg", headers={"Cache-Control": "no-store"})


@router.post(
    "/{session_id}/answer",
    response_model=AnswerUpdate,
    responses={**_NOT_FOUND, 422: {"model": dict[str, QuestionProblem], "description": "a question to fix"}},
)
def answer_question(body: AskQuestion, session: LiveSession, settings: Settings) -> AnswerUpdate:
    """The probe's top-5 answers on the agent's current state (or on kept step ``step``'s: GET .../steps), and the
    ground truth where there is one."""
    try:
        question = check_question(body.question, session.agent.vocab, settings.max_question_chars)
    except QuestionRejected as e:
        raise HTTPException(422, e.detail()) from None
    snap = session.snapshot() if body.step is None else kept_step(session, body.step).snapshot
    return answer_update(session, question, snap)


class TicketRequest(RequestBody):
    """What a ticket is for."""

    purpose: Purpose = Field(
        "stream",
        description="stream: the stream WebSocket's ?ticket=; download: one GET of a session route (a frame, an "
        "export) as a plain link; viser: the 3D view of this session (POST /api/viser/ticket: of several)",
    )


@router.post("/{session_id}/ticket", status_code=201, responses=_NOT_FOUND)
def issue_ticket(session: LiveSession, tickets: Tickets, body: TicketRequest | None = None) -> dict[str, object]:
    """A single-use ticket that stands for the session's token in one URL (valid ``expires_in`` seconds unused):
    the stream WebSocket (``?ticket=``), a download link, or the 3D view.  The token itself never goes in a URL."""
    purpose = body.purpose if body is not None else "stream"
    ticket = tickets.issue(purpose, (session.id,))
    return {"ticket": ticket, "purpose": purpose, "session": session.id, "expires_in": tickets.ttl}

"""The insight views of a session (issue 33): what the agent imagines, which steps an answer rests on, room edits.

* ``GET /api/sessions/{id}/imagination.png``: truth, model and error rows of the next k steps (SimCore agents);
* ``GET /api/sessions/{id}/imagination.json``: their per-step error, from the agent's state and another room's;
* ``GET /api/sessions/{id}/attribution?question=...&step=t``: the change in P(top answer) per blanked frame;
* ``POST /api/sessions/{id}/edit``: another colour or shape for an object while the episode runs.

Each takes the session's token like every session route (:data:`app.deps.LiveSession`).  The views' copies of the
room live on one worker thread of the app (:class:`app.insight.room_copy.RoomWorker`), so they run one at a time.
"""

from __future__ import annotations

from concurrent.futures import TimeoutError as FutureTimeout
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response

from app.deps import LiveSession, Settings
from app.insight import attribution as attribution_view
from app.insight import imagination as imagination_view
from app.insight.room_copy import RoomWorker
from app.insight.schemas import AttributionReport, EditedObject, EditObject, ImaginationReport
from app.questions import QuestionRejected, check_question
from app.routes.steps import kept_step
from app.sessions import DriverConflict, Session
from app.sessions.snapshot import Snapshot

router = APIRouter(prefix="/api/sessions", tags=["insight"])
_ERRORS = {
    401: {"description": "no session token"},
    403: {"description": "not this session's token"},
    404: {"description": "no such session, or that step is not kept"},
    503: {"description": "the session or the worker did not answer in time"},
}
_NO_MODEL = {409: {"description": "the agent has no generative model (only SimCore agents imagine)"}}

K = Annotated[
    int | None,
    Query(ge=1, le=imagination_view.MAX_STEPS, description="steps ahead (default: a full turn, or len(actions))"),
]
ACTIONS = Annotated[
    str | None,
    Query(max_length=1000, description="comma-separated action names (GET /api/vocabulary); default: turn left"),
]
STEP = Annotated[int | None, Query(ge=0, description="start from this kept step's state (default: now)")]
SEED = Annotated[int, Query(ge=0, le=2**31 - 1, description="seed of the model's draws")]


def worker(request: Request) -> RoomWorker:
    return request.app.state.insight


def _start(session: Session, step: int | None) -> Snapshot:
    return session.snapshot() if step is None else kept_step(session, step).snapshot


def _imagine(
    request: Request, session: Session, k: int | None, actions: str | None, step: int | None, samples: int, seed: int,
    other_seed: int | None,
) -> imagination_view.Imagination:  # fmt: skip
    agent = session.agent
    if agent.generative is None:
        raise HTTPException(409, imagination_view.no_model(agent))
    try:
        chosen = imagination_view.parse_actions(actions, k, agent.env_config.agent.turn_step)
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    snap = _start(session, step)
    try:
        return imagination_view.imagine_on(worker(request), agent, snap, chosen, samples, seed, other_seed)
    except FutureTimeout:
        raise HTTPException(
            503, "the imagination took too long; try fewer steps", headers={"Retry-After": "5"}
        ) from None


@router.get(
    "/{session_id}/imagination.png",
    responses={**_ERRORS, **_NO_MODEL, 200: {"content": {"image/png": {}}}},
    response_class=Response,
)
def imagination_png(
    request: Request, session: LiveSession, k: K = None, actions: ACTIONS = None, step: STEP = None, seed: SEED = 0
) -> Response:
    """The model's predicted frames for the next k steps from the agent's state (one prior draw), beside the true
    frames of a copy of the room under the same actions and their error: rows truth, model, error."""
    im = _imagine(request, session, k, actions, step, 1, seed, None)
    return Response(imagination_view.picture(im), media_type="image/png", headers={"Cache-Control": "no-store"})


@router.get("/{session_id}/imagination.json", response_model=ImaginationReport, responses={**_ERRORS, **_NO_MODEL})
def imagination_json(
    request: Request,
    session: LiveSession,
    k: K = None,
    actions: ACTIONS = None,
    step: STEP = None,
    seed: SEED = 0,
    samples: Annotated[int, Query(ge=1, le=imagination_view.MAX_SAMPLES, description="prior draws to average")] = 1,
    other_seed: Annotated[
        int | None, Query(ge=0, le=2**31 - 1, description="the other room's seed (default: this room's + 1)")
    ] = None,
) -> dict[str, object]:
    """Per step ahead, the error of the model's frames from the agent's own state and from its state in another
    room (after as many steps there), and of copying the current frame: the gap says how much the state knows."""
    return _imagine(request, session, k, actions, step, samples, seed, other_seed).describe()


@router.get(
    "/{session_id}/attribution",
    response_model=AttributionReport,
    responses={**_ERRORS, 422: {"description": "a question to fix"}},
)
def attribution(
    request: Request,
    session: LiveSession,
    settings: Settings,
    question: Annotated[str, Query(max_length=1000, description="an English question")],
    step: STEP = None,
    window: Annotated[
        int, Query(ge=1, le=attribution_view.MAX_WINDOW, description="steps back (t included) to blank")
    ] = attribution_view.MAX_WINDOW,
) -> dict[str, object]:
    """Re-run the agent's network over the kept steps up to ``step`` (default: now) with one frame blanked at a
    time: per earlier step, the change in the probability of the top answer (and of the right one)."""
    try:
        typed = check_question(question, session.agent.vocab, settings.max_question_chars)
    except QuestionRejected as e:
        raise HTTPException(422, e.detail()) from None
    snap = _start(session, step)
    kept = [k for k in session.history.steps() if k.snapshot.episode == snap.episode]
    agent, probe = session.agent, session.probe
    try:
        att = worker(request).run(
            agent.env_config,
            lambda room: attribution_view.attribute(agent, room, kept, snap.step, typed.ids, probe, window),
        )
    except ValueError as e:
        raise HTTPException(404, str(e)) from None
    except FutureTimeout:
        raise HTTPException(
            503, "the attribution took too long; try a smaller window", headers={"Retry-After": "5"}
        ) from None
    truth = session.ground_truth(typed, snap)
    return {"question": typed.text, **attribution_view.describe(att, agent.vocab.answers, truth)}


@router.post("/{session_id}/edit", response_model=EditedObject, responses={**_ERRORS, 409: {"description": "held"}})
def edit_room(body: EditObject, session: LiveSession) -> dict[str, object]:
    """Give an object another colour and/or shape while the episode runs: the room, the ground truth and the
    questions follow at once, the agent's state does not (it sees the change from its next frame on)."""
    before = session.snapshot()
    try:
        placed = session.edit(body.object, color=body.color, shape=body.shape)
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    except DriverConflict as e:
        raise HTTPException(409, str(e)) from None
    except FutureTimeout:
        raise HTTPException(503, "the session did not apply the edit in time", headers={"Retry-After": "1"}) from None
    old = before.objects[body.object]
    after = session.snapshot()
    return {
        "object": body.object,
        "shape": placed.shape,
        "color": placed.color,
        "previous": {"shape": old.shape, "color": old.color},
        "episode": after.episode,
        "step": after.step,
    }

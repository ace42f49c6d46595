"""Moments and exports of a session's episode (issue 32, items 3 and 4).

* ``GET /api/sessions/{id}/moment``: a step of the current episode as a link holds it (:mod:`app.moments`); the page
  at its ``url`` (``POST /api/sessions`` with its fields) replays the episode to that step;
* ``GET /api/sessions/{id}/export.{mp4,gif}``: the kept steps as a clip (:func:`app.exports.render_clip`);
* ``GET /api/sessions/{id}/timeline.{png,svg}``: the answer-over-time plot (:func:`app.exports.render_timeline`).

Each takes the session's token like every session route (:data:`app.deps.LiveSession`).  One export is drawn at a
time on the server (a second gets 503 with ``Retry-After``): drawing and encoding take a core.
"""

from __future__ import annotations

import threading
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response

from app.deps import LiveSession, Settings
from app.exports import (
    CLIP_FORMATS,
    MEDIA_TYPES,
    PLOT_FORMATS,
    ExportLimits,
    ExportTooLarge,
    render_clip,
    render_timeline,
    select_steps,
)
from app.questions import QuestionRejected, TypedQuestion, check_question
from app.schemas import Moment, QuestionProblem
from app.sessions import Session
from app.settings import ServerSettings

router = APIRouter(prefix="/api/sessions", tags=["moments"])
_EXPORTING = threading.BoundedSemaphore(1)
_ERRORS = {
    404: {"description": "no such session, or no kept step in the range"},
    401: {"description": "no session token"},
    403: {"description": "not this session's token"},
    422: {"model": dict[str, QuestionProblem], "description": "a question or a parameter to fix"},
}
_EXPORT_ERRORS = {
    **_ERRORS,
    413: {"description": "past the export's bounds (steps, pixels, seconds): ask for fewer steps"},
    503: {"description": "another export is being drawn; try again shortly"},
}
QuestionParam = Annotated[
    str | None, Query(max_length=200, description="the question; the episode's suggested one if absent")
]
StartParam = Annotated[int | None, Query(ge=0, description="first step (default: the first kept)")]
StopParam = Annotated[int | None, Query(ge=0, description="last step, included (default: the last kept)")]


def _question(session: Session, text: str | None, settings: ServerSettings) -> TypedQuestion:
    text = session.snapshot().suggested_question if text is None else text
    try:
        return check_question(text, session.agent.vocab, settings.max_question_chars)
    except QuestionRejected as e:
        raise HTTPException(422, e.detail()) from None


@router.get("/{session_id}/moment", response_model=Moment, responses=_ERRORS)
def read_moment(
    session: LiveSession,
    settings: Settings,
    step: Annotated[int | None, Query(ge=0, description="the step (default: the current one)")] = None,
    question: Annotated[str | None, Query(max_length=200, description="the question the link asks")] = None,
) -> dict[str, object]:
    """Step ``step`` of the current episode (agent, probe, room and policy seeds, a person's actions), asking
    ``question``, and the page's ``url`` that reopens it: a new session replays the episode to that step."""
    if question is not None:
        _question(session, question, settings)
    try:
        moment = session.moment(step, question)
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    return {**moment.__dict__, "url": moment.url()}


def _export(render, session: Session, settings: ServerSettings, start: int | None, stop: int | None, fmt: str):
    if not _EXPORTING.acquire(blocking=False):
        raise HTTPException(503, "another export is being drawn; try again in a few seconds", {"Retry-After": "5"})
    try:
        try:
            steps = select_steps(session, start, stop)
        except ValueError as e:
            raise HTTPException(404, str(e)) from None
        try:
            body = render(steps)
        except ExportTooLarge as e:
            raise HTTPException(413, str(e)) from None
    finally:
        _EXPORTING.release()
    first, last = steps[0].snapshot, steps[-1].snapshot
    name = f"session-{session.id}-episode-{first.episode}-steps-{first.step}-{last.step}"
    headers = {"Content-Disposition": f'attachment; filename="{name}.{fmt}"', "Cache-Control": "no-store"}
    return Response(body, media_type=MEDIA_TYPES[fmt], headers=headers)


@router.get(
    "/{session_id}/export.{fmt}",
    responses={**_EXPORT_ERRORS, 200: {"content": {"video/mp4": {}, "image/gif": {}}}},
    response_class=Response,
)
def export_clip(
    fmt: str,
    session: LiveSession,
    settings: Settings,
    question: QuestionParam = None,
    start: StartParam = None,
    stop: StopParam = None,
    fps: Annotated[float, Query(ge=1, le=30, description="frames (steps) per second of the clip")] = 10.0,
) -> Response:
    """The kept steps of the current episode (``start..stop``) as an MP4 or GIF, one frame per step at display
    resolution: the camera, the map, ``question``, the probe's top 5 and the ground truth drawn in."""
    if fmt not in CLIP_FORMATS:
        raise HTTPException(404, f"no export format {fmt!r}; choose {', '.join(CLIP_FORMATS)}")
    typed = _question(session, question, settings)
    limits = ExportLimits(settings.max_export_steps, settings.max_export_megapixels, settings.max_export_seconds)
    return _export(
        lambda steps: render_clip(session, typed, steps, fmt, fps, limits), session, settings, start, stop, fmt
    )


@router.get(
    "/{session_id}/timeline.{fmt}",
    responses={**_EXPORT_ERRORS, 200: {"content": {"image/png": {}, "image/svg+xml": {}}}},
    response_class=Response,
)
def export_timeline(
    fmt: str,
    session: LiveSession,
    settings: Settings,
    question: QuestionParam = None,
    start: StartParam = None,
    stop: StopParam = None,
) -> Response:
    """The answer-over-time plot of ``question`` over the kept steps (``start..stop``) as PNG or SVG: each answer the
    probe ranked first at some step and the right one, and the step where each object was first seen."""
    if fmt not in PLOT_FORMATS:
        raise HTTPException(404, f"no plot format {fmt!r}; choose {', '.join(PLOT_FORMATS)}")
    typed = _question(session, question, settings)
    return _export(lambda steps: render_timeline(session, typed, steps, fmt), session, settings, start, stop, fmt)

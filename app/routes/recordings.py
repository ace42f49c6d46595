"""Recordings: record or follow a session, list, download and delete ``.rrd`` files, the viewer.

* ``POST /api/sessions/{id}/recording`` (``{"name": ..., "question": ...}``, both optional) starts
  recording the session to ``<name>.rrd``; ``GET`` tells what it records; ``DELETE`` stops it.
* ``POST /api/sessions/{id}/live`` streams the session to the viewer's gRPC server; ``DELETE`` stops.
* ``GET /api/recordings`` lists the folder; ``GET /api/recordings/{name}.rrd`` downloads one,
  ``DELETE`` removes it.  A name that is not a plain file name of the folder answers 422.
* ``GET /rerun/`` is rerun's web viewer (bundled in rerun-sdk, no internet needed; served from a
  cache fetched once, see :mod:`app.rerun_viewer`); each recording's ``viewer`` link opens it on
  the file, ``live.viewer`` on the live stream.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from fastapi.responses import FileResponse, RedirectResponse
from pydantic import Field
from starlette.requests import HTTPConnection

from app.deps import LiveSession, Settings
from app.paths import UnsafeNameError
from app.questions import QuestionRejected, check_question
from app.recording_service import RecordingConflict, RecordingQuotaError, RecordingService
from app.rerun_viewer import ViewerFetchError, ViewerUnavailable
from app.schemas import RequestBody

router = APIRouter(tags=["recordings"])
viewer_router = APIRouter(tags=["recordings"], include_in_schema=False)


def get_recordings(conn: HTTPConnection) -> RecordingService:
    return conn.app.state.recordings


Recordings = Annotated[RecordingService, Depends(get_recordings)]


class StartRecording(RequestBody):
    """Start recording a session; every field is optional."""

    name: str | None = Field(None, description="file name without .rrd: 1-64 letters, digits, '_' or '-'")
    question: str | None = Field(
        None, description="question answered while the session follows none (default: the episode's suggested one)"
    )


class FollowLive(RequestBody):
    question: str | None = Field(None, description="question answered while the session follows none")


def _checked_question(text: str | None, session, settings) -> tuple[str, object] | None:
    if text is None:
        return None
    try:
        return text, check_question(text, session.agent.vocab, settings.max_question_chars)
    except QuestionRejected as e:
        raise HTTPException(422, e.detail()) from None


def _viewer_link(url: str) -> str:
    return f"/rerun/?url={quote(url, safe='')}"


def _with_links(item: dict, request: Request) -> dict:
    base = str(request.base_url).rstrip("/")
    return {**item, "viewer": _viewer_link(base + item["url"])}


def _status(status: dict, request: Request, service: RecordingService) -> dict:
    out = dict(status)
    if out["recording"] is not None:
        out["recording"] = {
            **out["recording"],
            "viewer": _viewer_link(str(request.base_url).rstrip("/") + out["recording"]["url"]),
        }
    if out["live"]:
        # Through the app's own port: app.routes.rerun_relay pipes the viewer's stream to the loopback gRPC server.
        scheme = "rerun+https" if request.url.scheme == "https" else "rerun+http"
        out["live_viewer"] = _viewer_link(f"{scheme}://{request.url.netloc}/proxy")
    return out


@router.post("/api/sessions/{session_id}/recording", status_code=201)
def start_recording(
    body: StartRecording, session: LiveSession, service: Recordings, settings: Settings, request: Request
) -> dict:
    """Record the session to ``<name>.rrd`` from its current step on (409 if it already records)."""
    question = _checked_question(body.question, session, settings)
    try:
        status = service.start(session, body.name, question)
    except UnsafeNameError as e:
        raise HTTPException(422, str(e)) from None
    except RecordingConflict as e:
        raise HTTPException(409, str(e)) from None
    except RecordingQuotaError as e:
        raise HTTPException(409, str(e)) from None
    return _status(status, request, service)


@router.get("/api/sessions/{session_id}/recording")
def recording_status(session: LiveSession, service: Recordings, request: Request) -> dict:
    """What the session records: the file recording (or null) and whether it is followed live."""
    return _status(service.status(session.id), request, service)


@router.delete("/api/sessions/{session_id}/recording")
def stop_recording(session: LiveSession, service: Recordings, request: Request) -> dict:
    """Stop the file recording; the finished recording's entry (404 if it was not recording)."""
    done = service.stop(session.id)
    if done is None:
        raise HTTPException(404, f"session {session.id} is not recording; start with POST .../recording")
    return _with_links(done, request)


@router.post("/api/sessions/{session_id}/live")
def follow_live(
    body: FollowLive, session: LiveSession, service: Recordings, settings: Settings, request: Request
) -> dict:
    """Stream the session to rerun's gRPC server; ``live_viewer`` opens it in the web viewer (503 if unavailable)."""
    question = _checked_question(body.question, session, settings)
    try:
        status = service.follow_live(session, question)
    except ViewerUnavailable as e:
        raise HTTPException(503, str(e)) from None
    return _status(status, request, service)


@router.delete("/api/sessions/{session_id}/live", status_code=204)
def unfollow_live(session: LiveSession, service: Recordings) -> Response:
    """Stop streaming the session live (404 if it was not)."""
    if not service.unfollow_live(session.id):
        raise HTTPException(404, f"session {session.id} is not followed live")
    return Response(status_code=204)


@router.get("/api/recordings")
def list_recordings(service: Recordings, request: Request) -> dict:
    """Every recording of the folder, newest first, with download and viewer links."""
    return {
        "recordings": [_with_links(r, request) for r in service.list()],
        "viewer": service.viewer.describe(),
    }


def _path_or_error(service: RecordingService, name: str):
    try:
        return service.path_of(name)
    except UnsafeNameError as e:
        raise HTTPException(422, str(e)) from None
    except FileNotFoundError as e:
        raise HTTPException(404, str(e)) from None


@router.get("/api/recordings/{name:path}", responses={200: {"content": {"application/octet-stream": {}}}})
def download_recording(name: str, service: Recordings) -> FileResponse:
    """The ``.rrd`` file (409 while it is still being written)."""
    path = _path_or_error(service, name)
    if service.in_progress(path.stem) is not None:
        raise HTTPException(409, f"recording {path.stem!r} is still being written; stop it first")
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)


@router.delete("/api/recordings/{name:path}", status_code=204)
def delete_recording(name: str, service: Recordings) -> Response:
    """Remove a finished recording and its summary."""
    _path_or_error(service, name)
    try:
        service.delete(name)
    except RecordingConflict as e:
        raise HTTPException(409, str(e)) from None
    return Response(status_code=204)


@viewer_router.get("/rerun")
def viewer_redirect(request: Request) -> RedirectResponse:
    query = f"?{request.url.query}" if request.url.query else ""
    return RedirectResponse(f"/rerun/{query}")


@viewer_router.get("/rerun/{asset:path}")
def viewer_asset(asset: str, service: Recordings) -> FileResponse:
    """A file of rerun's web viewer (``/rerun/`` is its page), from the cache (fetched on first use: 503 if it fails).

    A plain ``def``: FastAPI runs it in a worker thread, so the first request's fetch (about 2 s)
    does not hold up the event loop.
    """
    try:
        path, media_type = service.viewer.asset(asset or "index.html")
    except ViewerUnavailable as e:
        raise HTTPException(404, str(e)) from None
    except ViewerFetchError as e:
        raise HTTPException(503, str(e)) from None
    except KeyError:
        raise HTTPException(404, f"the rerun viewer has no file {asset!r}") from None
    return FileResponse(path, media_type=media_type, headers={"Cache-Control": "public, max-age=3600"})

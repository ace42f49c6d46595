"""Recordings: record or follow a session, list, download and delete ``.rrd`` files, the viewer.

* ``POST /api/sessions/{id}/recording`` (``{"name": ..., "question": ...}``, both optional) starts
  recording the session to ``<name>.rrd``; ``GET`` tells what it records; ``DELETE`` stops it.
* ``POST /api/sessions/{id}/live`` streams the session to a gRPC server of its own; ``DELETE`` stops.  The reply
  sets an HttpOnly, SameSite=Strict cookie (:func:`live_cookie`, its path the relay's only) holding the session's
  *live pass*, which the viewer's requests to the relay (:mod:`app.routes.rerun_relay`) carry: only a browser that
  started following (with the token) reads that session's stream.
* ``GET /api/recordings`` lists the recordings the request may see: those of the sessions whose tokens it presents
  (``X-Session-Token``, comma-separated) and the published ones.  ``GET /api/recordings/{name}.rrd`` downloads
  one: a published one by its plain link, one's own by the signed link the list gives (``?expires=&key=``, valid
  for ten minutes, so that a plain ``<a href>`` and rerun's viewer can fetch it) or with its token.  ``POST
  /api/recordings/{name}/publish`` makes one's own readable by everyone; ``DELETE`` removes one's own.  Another
  session's unpublished recording answers 404 as a missing one does; changing another's published one, 403.  A
  name that is not a plain file name of the folder answers 422.
* ``GET /rerun/`` is rerun's web viewer (bundled in rerun-sdk, no internet needed; served from a
  cache fetched once, see :mod:`app.rerun_viewer`); each recording's ``viewer`` link opens it on
  the file, ``live.viewer`` on the live stream.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse, RedirectResponse
from pydantic import Field
from starlette.requests import HTTPConnection

from app.deps import TOKEN_HEADER, LiveSession, Settings
from app.paths import UnsafeNameError
from app.questions import QuestionRejected, TypedQuestion, check_question
from app.recording_service import (
    RecordingConflict,
    RecordingForbidden,
    RecordingQuotaError,
    RecordingService,
    owners_of,
)
from app.rerun_viewer import ViewerFetchError, ViewerUnavailable
from app.schemas import RequestBody
from app.settings import ServerSettings

router = APIRouter(tags=["recordings"])
viewer_router = APIRouter(tags=["recordings"], include_in_schema=False)


def get_recordings(conn: HTTPConnection) -> RecordingService:
    return conn.app.state.recordings


Recordings = Annotated[RecordingService, Depends(get_recordings)]


def get_owners(conn: HTTPConnection) -> frozenset[str]:
    """The owners whose recordings the request may manage: its ``X-Session-Token`` header's tokens (never the URL's)."""
    return owners_of(t.strip() for t in conn.headers.get(TOKEN_HEADER, "").split(","))


Owners = Annotated[frozenset[str], Depends(get_owners)]


class StartRecording(RequestBody):
    """Start recording a session; every field is optional."""

    name: str | None = Field(None, description="file name without .rrd: 1-64 letters, digits, '_' or '-'")
    question: str | None = Field(
        None, description="question answered while the session follows none (default: the episode's suggested one)"
    )


class FollowLive(RequestBody):
    question: str | None = Field(None, description="question answered while the session follows none")


LIVE_COOKIE_PATH = "/rerun.sdk_comms.v1alpha1.MessageProxyService/"
"""The relay's path (:mod:`app.routes.rerun_relay`): the live pass cookie goes with its requests only."""


def live_cookie(settings: ServerSettings) -> str:
    """The cookie that carries a live pass (one per app port, as two servers on one host would clash)."""
    return f"probing_live_{settings.port}"


def _checked_question(text: str | None, session, settings) -> TypedQuestion | None:
    if text is None:
        return None
    try:
        return check_question(text, session.agent.vocab, settings.max_question_chars)
    except QuestionRejected as e:
        raise HTTPException(422, e.detail()) from None


def _viewer_link(url: str, step: int | None = None) -> str:
    """rerun's viewer opening ``url``; at the episode's ``step`` where given (rerun's URI fragment
    ``#when=<timeline>@<time>`` on the recording's URL: the recordings' ``episode_step`` timeline)."""
    if step is not None:
        url = f"{url}#when=episode_step@{step}"
    return f"/rerun/?url={quote(url, safe='')}"


def _with_links(item: dict, request: Request, step: int | None = None) -> dict:
    base = str(request.base_url).rstrip("/")
    return {**item, "viewer": _viewer_link(base + item["url"], step)}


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
    body: FollowLive,
    session: LiveSession,
    service: Recordings,
    settings: Settings,
    request: Request,
    response: Response,
) -> dict:
    """Stream the session to a rerun gRPC server of its own; ``live_viewer`` opens it in the web viewer (503 if
    unavailable).  The reply's cookie lets this browser's viewer read that stream, and no other session's."""
    question = _checked_question(body.question, session, settings)
    try:
        status = service.follow_live(session, question)
    except ViewerUnavailable as e:
        raise HTTPException(503, str(e)) from None
    live_pass = service.live_pass(session.id)
    if live_pass is not None:
        response.set_cookie(
            live_cookie(settings), live_pass, path=LIVE_COOKIE_PATH, httponly=True, samesite="strict",
            secure=request.url.scheme == "https",
        )  # fmt: skip
    return _status(status, request, service)


@router.delete("/api/sessions/{session_id}/live", status_code=204)
def unfollow_live(session: LiveSession, service: Recordings) -> Response:
    """Stop streaming the session live (404 if it was not)."""
    if not service.unfollow_live(session.id):
        raise HTTPException(404, f"session {session.id} is not followed live")
    return Response(status_code=204)


@router.get("/api/recordings")
def list_recordings(
    service: Recordings,
    owners: Owners,
    request: Request,
    step: Annotated[int | None, Query(ge=0, description="open the viewer links at this step of the episode")] = None,
) -> dict:
    """The request's own recordings and the published ones, newest first, with download and viewer links (at the
    episode's ``step`` where given)."""
    return {
        "recordings": [_with_links(r, request, step) for r in service.list(owners)],
        "viewer": service.viewer.describe(),
    }


def _refused(e: Exception) -> HTTPException:
    if isinstance(e, UnsafeNameError):
        return HTTPException(422, str(e))
    if isinstance(e, FileNotFoundError):
        return HTTPException(404, str(e))
    if isinstance(e, RecordingForbidden):
        return HTTPException(403, str(e))
    if isinstance(e, RecordingConflict):
        return HTTPException(409, str(e))
    raise e


@router.post("/api/recordings/{name}/publish")
def publish_recording(name: str, service: Recordings, owners: Owners, request: Request) -> dict:
    """Make one's own finished recording listed to everyone and readable by its plain link (never deletable)."""
    try:
        return _with_links(service.publish(name, owners), request)
    except (UnsafeNameError, FileNotFoundError, RecordingForbidden, RecordingConflict) as e:
        raise _refused(e) from None


@router.get("/api/recordings/{name:path}", responses={200: {"content": {"application/octet-stream": {}}}})
def download_recording(
    name: str,
    service: Recordings,
    owners: Owners,
    expires: Annotated[int | None, Query(description="the signed link's expiry (from the list)")] = None,
    key: Annotated[str | None, Query(max_length=64, description="the signed link's key (from the list)")] = None,
) -> FileResponse:
    """The ``.rrd`` file, if published, one's own, or named by a valid signed link (409 while being written)."""
    try:
        path = service.readable(name, owners, expires, key)
    except (UnsafeNameError, FileNotFoundError) as e:
        raise _refused(e) from None
    if service.in_progress(path.stem) is not None:
        raise HTTPException(409, f"recording {path.stem!r} is still being written; stop it first")
    return FileResponse(path, media_type="application/octet-stream", filename=path.name)


@router.delete("/api/recordings/{name:path}", status_code=204)
def delete_recording(name: str, service: Recordings, owners: Owners) -> Response:
    """Remove one's own finished recording and its summary."""
    try:
        service.delete(name, owners)
    except (UnsafeNameError, FileNotFoundError, RecordingForbidden, RecordingConflict) as e:
        raise _refused(e) from None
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

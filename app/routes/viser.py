"""``GET /api/viser`` and ``POST /api/viser/follow``: where the viser 3D view is and which session it shows.

The view runs on a port of its own (:mod:`app.viser_view`); the page links to it or embeds it,
and asks it to follow the page's own session.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import APIRouter, HTTPException, Request
from pydantic import Field

from app.deps import TOKEN_HEADER, TOKEN_QUERY, SessionRefused, session_for
from app.schemas import RequestBody

if TYPE_CHECKING:
    from app.viser_view import ViserView

router = APIRouter(prefix="/api/viser", tags=["viser"])
OFF = "the viser view is off: start the server without --no-viser (or with ServerSettings(viser=True))"


class FollowRequest(RequestBody):
    """Which session the viser view shows."""

    session: str | None = Field(None, description="a live session's id; null follows the newest session")


def _view(request: Request) -> ViserView | None:
    return getattr(request.app.state, "viser", None)


@router.get("")
def get_viser(request: Request) -> dict[str, object]:
    """Whether the 3D view runs, its URL as seen from this request's host, and the session it shows."""
    view = _view(request)
    if view is None:
        return {"enabled": False, "port": None, "url": None, "following": None, "pinned": False, "hint": OFF}
    return view.describe(request.url.hostname)


@router.post("/follow")
def follow(body: FollowRequest, request: Request) -> dict[str, object]:
    """Show ``session`` in the 3D view until it closes (null: the newest session); 404 for an unknown session.

    A named session needs its token (``X-Session-Token``), as every request about a session does.
    """
    view = _view(request)
    if view is None:
        raise HTTPException(409, OFF)
    if body.session is not None:
        try:
            token = request.headers.get(TOKEN_HEADER) or request.query_params.get(TOKEN_QUERY)
            session_for(request.app.state.manager, body.session, token)
        except SessionRefused as e:
            raise HTTPException(e.status, e.message) from None
    try:
        view.follow(body.session)
    except KeyError:
        raise HTTPException(404, "that session has closed; create one with POST /api/sessions") from None
    return view.describe(request.url.hostname)

"""``GET /api/viser``, ``POST /api/viser/ticket`` and ``POST /api/viser/follow``: the 3D view of one's own sessions.

The view (:mod:`app.viser_view`) runs on a loopback port of its own, relayed under ``/viser/``; each viser
client sees only the sessions it was granted.  All three routes need session tokens in the ``X-Session-Token``
header (comma-separated for several: compare mode) and speak only of those sessions: 401 without a token, 403
when none of the tokens is a live session's.

* ``POST /api/viser/ticket`` gives a single-use ``viser`` ticket for those sessions and the ``url`` of the 3D view
  that presents it (``/viser/?websocket=<ws://host/viser?ticket=...>``: viser's page takes its socket's URL
  from ``?websocket=``); the page embeds that URL.
* ``POST /api/viser/follow`` makes the viser clients granted those sessions show ``session`` (null: their newest).
* ``GET /api/viser`` says where the view is and, for each presented session, how many viser clients show it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fastapi import APIRouter, HTTPException, Request
from pydantic import Field

from app.deps import TOKEN_HEADER, Tickets, presented_tokens, token_matches
from app.schemas import RequestBody
from app.sessions import Session

if TYPE_CHECKING:
    from app.viser_view import ViserView

router = APIRouter(prefix="/api/viser", tags=["viser"])
OFF = "the viser view is off: start the server without --no-viser (or with ServerSettings(viser=True))"


class FollowRequest(RequestBody):
    """Which session the viser view shows."""

    session: str | None = Field(None, description="one of the presented sessions' ids; null follows the newest")


def _view(request: Request) -> ViserView | None:
    return getattr(request.app.state, "viser", None)


def presented_sessions(request: Request) -> list[Session]:
    """The live sessions whose tokens the request's ``X-Session-Token`` header names; 401 / 403 if none."""
    tokens = presented_tokens(request)
    if not tokens:
        raise HTTPException(
            401, f"send your session's token as the {TOKEN_HEADER} header (comma-separated for several)"
        )
    sessions = [s for s in request.app.state.manager.list() if any(token_matches(s, t) for t in tokens)]
    if not sessions:
        raise HTTPException(403, "none of those tokens is a live session's; create one with POST /api/sessions")
    return sessions


def ws_url(request: Request) -> str:
    """The relay's socket as the browser reaches it (``ws://`` or ``wss://`` and the host it asked)."""
    scheme = "wss" if request.url.scheme == "https" else "ws"
    return f"{scheme}://{request.url.netloc}/viser"


@router.get("")
def get_viser(request: Request) -> dict[str, object]:
    """Whether the 3D view runs, its URL, and how many viser clients show each of the presented sessions."""
    view = _view(request)
    if view is None:
        return {"enabled": False, "port": None, "url": None, "following": None, "pinned": False, "hint": OFF}
    return view.describe(s.id for s in presented_sessions(request))


@router.post("/ticket", status_code=201)
def viser_ticket(request: Request, tickets: Tickets) -> dict[str, object]:
    """A single-use ticket that opens the 3D view on the presented sessions, and the view's URL carrying it."""
    view = _view(request)
    if view is None:
        raise HTTPException(409, OFF)
    ids = tuple(s.id for s in presented_sessions(request))
    ticket = tickets.issue("viser", ids)
    # viser's page reads its socket's URL from ?websocket=, left unescaped (as viser writes it back), so that the
    # access log's redaction sees the "?ticket=" inside it.
    return {
        "ticket": ticket,
        "sessions": list(ids),
        "expires_in": tickets.ttl,
        "url": f"/viser/?websocket={ws_url(request)}?ticket={ticket}",
    }


@router.post("/follow")
def follow(body: FollowRequest, request: Request) -> dict[str, object]:
    """Show ``session`` (one of the presented ones; null: each client's newest) in the viser clients granted it."""
    view = _view(request)
    if view is None:
        raise HTTPException(409, OFF)
    sessions = presented_sessions(request)
    ids = [s.id for s in sessions]
    if body.session is not None and body.session not in ids:
        raise HTTPException(403, "send that session's token (X-Session-Token) to make the 3D view show it")
    view.follow(body.session, ids)
    return view.describe(ids)

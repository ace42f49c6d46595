"""The viser 3D view through the app's own port: its page under ``/viser/`` and its WebSocket at ``/viser``.

viser is not an ASGI app: :mod:`app.viser_view` runs its server on a loopback port of its own.  So that a
remote browser needs the app's port only, the app relays it:

* ``GET /viser/{path}`` fetches ``path`` from viser's HTTP server (its page is one self-contained
  ``index.html``) and returns it;
* ``WebSocket /viser`` (the URL viser's page derives from its own address, ``ws://<host>/viser``) opens a
  WebSocket to viser's server with the subprotocol the page offered (``viser-v<version>``) and pipes
  messages both ways until either side closes.

The socket is admitted only with a ``viser`` ticket (``?ticket=``, from ``POST /api/viser/ticket``: single use) or,
for a script, session tokens in the ``X-Session-Token`` header; it is accepted, then closed with 4401 without either
(or with a spent or expired ticket) and 4403 when the tokens are no live session's.  The relay asks the view for a
grant of those sessions (:meth:`app.viser_view.ViserView.admit`) and connects upstream with it, so viser's client
for this page sees only them.  viser sees one client per relayed page.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import TYPE_CHECKING

import httpx
import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import RedirectResponse, Response

from app.deps import TICKET_QUERY, TOKEN_IN_URL, TOKEN_QUERY, presented_tokens, token_matches

if TYPE_CHECKING:
    from app.viser_view import ViserView

router = APIRouter(include_in_schema=False)
log = logging.getLogger(__name__)
PREFIX = "/viser"
UPSTREAM_HOST = "127.0.0.1"
PASSED_HEADERS = ("content-type", "content-encoding", "cache-control")
SUBPROTOCOL_PREFIX = "viser-v"


def _view(conn: Request | WebSocket) -> ViserView | None:
    return getattr(conn.app.state, "viser", None)


def granted_sessions(websocket: WebSocket) -> tuple[int, str] | tuple[str, ...]:
    """The live sessions the socket may see (from its ticket, spent now, or its header's tokens), or why not as
    ``(close code, reason)``."""
    if TOKEN_QUERY in websocket.query_params:
        return 4401, TOKEN_IN_URL
    manager = websocket.app.state.manager
    live = {s.id: s for s in manager.list()}
    ticket = websocket.query_params.get(TICKET_QUERY)
    if ticket:
        opened = websocket.app.state.tickets.redeem(ticket, "viser")
        if opened is None:
            return 4401, "that ticket is spent, expired or not a viser ticket; reopen the 3D view from the page"
        ids = tuple(i for i in opened if i in live)
    else:
        tokens = presented_tokens(websocket)
        if not tokens:
            return 4401, "open the 3D view from the inspector page (it brings a ticket), or send X-Session-Token"
        ids = tuple(s.id for s in live.values() if any(token_matches(s, t) for t in tokens))
    if not ids:
        return 4403, "none of those sessions is live; start one from the inspector page"
    return ids


@router.get(PREFIX)
def viser_page_redirect(request: Request) -> RedirectResponse:
    query = f"?{request.url.query}" if request.url.query else ""
    return RedirectResponse(f"{PREFIX}/{query}")


@router.get(PREFIX + "/{path:path}")
async def viser_asset(path: str, request: Request) -> Response:
    """A file of viser's client (``/viser/`` is its page), fetched from viser's own server on loopback."""
    view = _view(request)
    if view is None:
        raise HTTPException(404, "the viser view is off: start the server without --no-viser")
    if any(part in ("..", ".") for part in path.split("/")):
        raise HTTPException(404, "no such file")
    headers = {"Accept-Encoding": request.headers.get("accept-encoding", "identity")}
    url = f"http://{UPSTREAM_HOST}:{view.port}/{path}"
    try:
        async with httpx.AsyncClient(timeout=30) as client, client.stream("GET", url, headers=headers) as r:
            body = b"".join([chunk async for chunk in r.aiter_raw()])  # as sent: gzip stays gzip
    except httpx.HTTPError as e:
        raise HTTPException(502, f"the viser server did not answer ({type(e).__name__})") from None
    passed = {k: v for k, v in r.headers.items() if k.lower() in PASSED_HEADERS}
    return Response(body, status_code=r.status_code, headers=passed)


@router.websocket(PREFIX)
async def viser_socket(websocket: WebSocket) -> None:
    """Pipe viser's WebSocket through the app: the page's messages to viser's server and back."""
    view = _view(websocket)
    if view is None:
        await websocket.accept()
        await websocket.close(code=4404, reason="the viser view is off")
        return
    granted = granted_sessions(websocket)
    if isinstance(granted[0], int):  # accepted first: a refused handshake reaches a browser as a bare 1006
        await websocket.accept()
        await websocket.close(code=granted[0], reason=str(granted[1]).encode()[:123].decode(errors="ignore"))
        return
    offered = websocket.scope.get("subprotocols") or []
    subprotocol = next((p for p in offered if p.startswith(SUBPROTOCOL_PREFIX)), None)
    try:
        upstream = await websockets.connect(
            view.upstream_url(granted),  # a one-time grant key: viser's client for this page sees these sessions
            subprotocols=[subprotocol] if subprotocol else None,  # type: ignore[list-item]
            max_size=None,
            compression=None,
            open_timeout=10,
        )
    except (OSError, websockets.WebSocketException, TimeoutError) as e:
        await websocket.close(code=1011, reason=f"the viser server did not answer ({type(e).__name__})")
        return
    await websocket.accept(subprotocol=subprotocol)
    async with upstream:
        await _pipe(websocket, upstream)


async def _pipe(websocket: WebSocket, upstream: websockets.ClientConnection) -> None:
    async def down() -> None:  # viser -> browser
        async for message in upstream:
            if isinstance(message, bytes):
                await websocket.send_bytes(message)
            else:
                await websocket.send_text(message)

    async def up() -> None:  # browser -> viser
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes") if message.get("bytes") is not None else message.get("text")
            if data is not None:
                await upstream.send(data)

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        results = await asyncio.gather(*tasks, return_exceptions=True)
        for result in results:
            if isinstance(result, Exception) and not isinstance(
                result, WebSocketDisconnect | websockets.ConnectionClosed | RuntimeError
            ):
                log.warning("viser relay ended: %r", result)
        with contextlib.suppress(RuntimeError, OSError, WebSocketDisconnect):
            await websocket.close()

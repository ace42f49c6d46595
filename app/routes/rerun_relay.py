"""Live rerun following through the app's own port: the viewer's gRPC-web stream relayed to rerun's gRPC server.

rerun's web viewer follows a live server given ``rerun+http://<host>:<port>/proxy`` by POSTing gRPC-web
(``application/grpc-web+proto`` over HTTP/1.1) to ``http://<host>:<port>/rerun.sdk_comms.v1alpha1.
MessageProxyService/ReadMessages`` and reading the streamed reply.  rerun 0.41's viewer takes no path prefix
before ``/proxy`` ("Failed to parse URL" for ``.../prefix/proxy``), so the relay answers that exact path at
the app's root: the page opens the viewer on ``rerun+http://<the app's host:port>/proxy`` and this route
pipes the request to the gRPC server (:class:`app.rerun_viewer.RerunViewer`, on loopback) and its reply
back as it streams.  Only ``ReadMessages`` is relayed: a browser can follow, not write into the server.

Each followed session streams to a gRPC server of its own (:class:`app.rerun_viewer.RerunViewer`), and the relay
pipes a request to the server of the one session it may read: the session whose live pass its cookie carries (set
by ``POST /api/sessions/{id}/live``; :func:`app.routes.recordings.live_cookie`), or whose token its
``X-Session-Token`` header carries (a script; the header wins).  Without either the answer is 401, for a session not
followed live 404.  rerun's web viewer in the browser sends the cookie (its wasm client's ``fetch`` is
same-origin), so the viewer the page opens in a new tab reads the page's session.  The viewer's URL cannot name the
session (rerun 0.41 takes no path before ``/proxy`` and drops its query), so a browser reads one followed session at
a time: the one it last started following.
"""

from __future__ import annotations

from collections.abc import AsyncIterator

import httpx
from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import StreamingResponse

from app.deps import TOKEN_HEADER, Settings, presented_tokens, token_matches
from app.routes.recordings import Recordings, live_cookie

SERVICE = "rerun.sdk_comms.v1alpha1.MessageProxyService"
READ = "ReadMessages"
PASSED_REQUEST_HEADERS = ("content-type", "x-grpc-web", "x-user-agent", "grpc-timeout", "grpc-accept-encoding")
PASSED_RESPONSE_HEADERS = ("content-type", "grpc-status", "grpc-message", "grpc-encoding", "grpc-accept-encoding")
UPSTREAM_HOST = "127.0.0.1"

router = APIRouter(include_in_schema=False)


def _readable_session(request: Request, service: Recordings, settings: Settings) -> str:
    """The session whose live stream the request may read (its header's token, else its cookie's live pass)."""
    tokens = presented_tokens(request)
    if tokens:
        for session in request.app.state.manager.list():
            if any(token_matches(session, t) for t in tokens):
                return session.id
        raise HTTPException(403, "that token is no live session's")
    session_id = service.live_session_of(request.cookies.get(live_cookie(settings)))
    if session_id is None:
        raise HTTPException(
            401, "follow a session live first (POST /api/sessions/{id}/live with its token sets this browser's "
            f"pass), or send the session's token as the {TOKEN_HEADER} header"
        )  # fmt: skip
    return session_id


@router.post(f"/{SERVICE}/{READ}")
async def read_messages(request: Request, service: Recordings, settings: Settings) -> StreamingResponse:
    """The live log stream of the session this request may read, for rerun's viewer."""
    viewer = service.viewer
    session_id = _readable_session(request, service, settings)
    port = viewer.live_port(session_id)
    if port is None:
        raise HTTPException(404, "that session is not followed live: start with POST /api/sessions/{id}/live")
    body = await request.body()
    headers = {k: v for k, v in request.headers.items() if k.lower() in PASSED_REQUEST_HEADERS}
    client = httpx.AsyncClient(timeout=httpx.Timeout(10.0, read=None))  # the stream stays open while followed
    url = f"http://{UPSTREAM_HOST}:{port}/{SERVICE}/{READ}"
    try:
        upstream = await client.send(client.build_request("POST", url, headers=headers, content=body), stream=True)
    except httpx.HTTPError as e:
        await client.aclose()
        raise HTTPException(502, f"rerun's gRPC server did not answer ({type(e).__name__})") from None

    async def relay() -> AsyncIterator[bytes]:
        try:
            async for chunk in upstream.aiter_raw():
                yield chunk
        finally:
            await upstream.aclose()
            await client.aclose()

    passed = {k: v for k, v in upstream.headers.items() if k.lower() in PASSED_RESPONSE_HEADERS}
    return StreamingResponse(relay(), status_code=upstream.status_code, headers=passed)

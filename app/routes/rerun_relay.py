"""Live rerun following through the app's own port: the viewer's gRPC-web stream relayed to rerun's gRPC server.

rerun's web viewer follows a live server given ``rerun+http://<host>:<port>/proxy`` by POSTing gRPC-web
(``application/grpc-web+proto`` over HTTP/1.1) to ``http://<host>:<port>/rerun.sdk_comms.v1alpha1.
MessageProxyService/ReadMessages`` and reading the streamed reply.  rerun 0.41's viewer takes no path prefix
before ``/proxy`` ("Failed to parse URL" for ``.../prefix/proxy``), so the relay answers that exact path at
the app's root: the page opens the viewer on ``rerun+http://<the app's host:port>/proxy`` and this route
pipes the request to the gRPC server (:class:`app.rerun_viewer.RerunViewer`, on loopback) and its reply
back as it streams.  Only ``ReadMessages`` is relayed: a browser can follow, not write into the server.
"""

from __future__ import annotations

from collections.abc import AsyncIterator

import httpx
from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import StreamingResponse

from app.routes.recordings import Recordings

SERVICE = "rerun.sdk_comms.v1alpha1.MessageProxyService"
READ = "ReadMessages"
PASSED_REQUEST_HEADERS = ("content-type", "x-grpc-web", "x-user-agent", "grpc-timeout", "grpc-accept-encoding")
PASSED_RESPONSE_HEADERS = ("content-type", "grpc-status", "grpc-message", "grpc-encoding", "grpc-accept-encoding")
UPSTREAM_HOST = "127.0.0.1"

router = APIRouter(include_in_schema=False)


@router.post(f"/{SERVICE}/{READ}")
async def read_messages(request: Request, service: Recordings) -> StreamingResponse:
    """The live server's log stream for rerun's viewer (503 until a session is followed live)."""
    viewer = service.viewer
    if not viewer.live:
        raise HTTPException(503, "no session is followed live: start one with POST /api/sessions/{id}/live")
    body = await request.body()
    headers = {k: v for k, v in request.headers.items() if k.lower() in PASSED_REQUEST_HEADERS}
    client = httpx.AsyncClient(timeout=httpx.Timeout(10.0, read=None))  # the stream stays open while followed
    url = f"http://{UPSTREAM_HOST}:{viewer.grpc_port}/{SERVICE}/{READ}"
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

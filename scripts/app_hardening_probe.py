"""Figures of the web app under hostile input (docs/notes/2026-12-16-app-hardening.md): what each probe gets now.

    MUJOCO_GL=egl python scripts/app_hardening_probe.py [--cycles 10]

In-process (FastAPI's TestClient) and one uvicorn server on a free loopback port; untrained agents, recordings
in a temporary folder.  It prints one line per probe; tests/app/test_reliability.py holds each behaviour.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's root: its tests' AppClient


def threads() -> int:
    return len(os.listdir("/proc/self/task"))


def rss_mb() -> float:
    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def recording_cycles(c, cycles: int) -> None:
    sid = c.post("/api/sessions", json={}).json()["id"]
    c.post(f"/api/sessions/{sid}/recording", json={})  # one first: rerun's runtime starts once per process
    c.delete(f"/api/sessions/{sid}/recording")
    gc.collect()
    t0, m0 = threads(), rss_mb()
    for _ in range(cycles):
        c.post(f"/api/sessions/{sid}/recording", json={})
        c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
        c.delete(f"/api/sessions/{sid}/recording")
    gc.collect()
    print(f"{cycles} recordings started and stopped: {threads() - t0:+d} threads, {rss_mb() - m0:+.1f} MB RSS")
    time.sleep(5)
    print(f"  5 s later: {threads() - t0:+d} threads, {rss_mb() - m0:+.1f} MB RSS")
    c.delete(f"/api/sessions/{sid}")


def bodies(c) -> None:
    big = b'{"x": "' + b"a" * 50_000_000 + b'"}'
    r = c.post("/api/sessions", content=big, headers={"Content-Type": "application/json"})
    print(f"50 MB body to POST /api/sessions: {r.status_code}, {len(r.content)} bytes back")
    r = c.post("/api/sessions", json={"seed": 1, "extra": "a" * 40_000})
    print(f"40 kB unknown field: {r.status_code}, {len(r.content)} bytes back")
    r = c.post("/api/compare", json={"agents": [f"a{i}" for i in range(5_000)]})
    print(f"compare naming 5,000 agents (60 kB): {r.status_code}, {len(r.content)} bytes back")
    r = c.get("/api/sessions/" + "a" * 60_000)
    print(f"60 kB session id: {r.status_code}, {len(r.content)} bytes back")
    sid = c.post("/api/sessions", json={}).json()["id"]
    for speed in ("NaN", "1e-12", "true"):
        body = f'{{"action": "play", "speed": {speed}}}'
        r = c.post(f"/api/sessions/{sid}/control", content=body, headers={"Content-Type": "application/json"})
        print(f"speed {speed}: {r.status_code}; the session lives: {c.get(f'/api/sessions/{sid}').status_code == 200}")
    c.delete(f"/api/sessions/{sid}")


def another_visitor(c, other) -> None:
    """What a second visitor (its own session, not the first's token) gets of the first's recordings and views."""
    sid = c.post("/api/sessions", json={}).json()["id"]
    c.post(f"/api/sessions/{sid}/recording", json={"name": "victims"})
    c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
    c.delete(f"/api/sessions/{sid}/recording")
    mine = other.post("/api/sessions", json={}).json()
    headers = {"X-Session-Token": mine["token"]}
    listed = [r["name"] for r in other.get("/api/recordings", headers=headers).json()["recordings"]]
    print(f"another visitor lists recordings: {listed}")
    get = other.get("/api/recordings/victims.rrd", headers=headers).status_code
    delete = other.delete("/api/recordings/victims.rrd", headers=headers).status_code
    print(f"  downloads the first's recording: {get}; deletes it: {delete}")
    c.post("/api/recordings/victims/publish")
    get = other.get("/api/recordings/victims.rrd", headers=headers).status_code
    delete = other.delete("/api/recordings/victims.rrd", headers=headers).status_code
    print(f"  once published: downloads it: {get}; deletes it: {delete}")
    from app.security import redact

    line = f"GET /api/sessions/{sid}/frames/ego.jpg?token={c.tokens[sid]}"
    print(f"an access-log line with a token: {redact(line).replace(sid, '<id>')}")
    other.delete(f"/api/sessions/{mine['id']}", headers=headers)
    c.delete(f"/api/sessions/{sid}")


def _viser_payload(data: bytes) -> bytes:
    """A viser message's msgpack, decompressed (viser 1.1: decompressed and compressed sizes, then zstd)."""
    import zstandard

    if len(data) < 16:
        return data
    size, compressed = int.from_bytes(data[:8], "little"), int.from_bytes(data[8:16], "little")
    try:
        return zstandard.ZstdDecompressor().decompress(data[16 : 16 + compressed], max_output_size=size)
    except zstandard.ZstdError:
        return data


def viser_and_relay(c, other) -> None:
    """What a second visitor gets of the first's session through the 3D view, the live relay and URLs."""
    import msgspec
    from viser import __version__ as viser_version
    from viser import _messages

    sid = c.post("/api/sessions", json={}).json()["id"]
    token = c.tokens[sid]
    mine = other.post("/api/sessions", json={}).json()
    headers = {"X-Session-Token": mine["token"]}
    r = other.get(f"/api/sessions/{sid}?token={token}")
    print(f"a session route with ?token= in its URL: {r.status_code}")
    r = other.get("/api/viser")
    print(f"GET /api/viser without a token: {r.status_code}; names the first's session: {sid in r.text}")
    r = other.post("/api/viser/follow", json={"session": None})
    print(f"POST /api/viser/follow {{session: null}} without a token: {r.status_code}")
    ticket = other.post("/api/viser/ticket", headers=headers)
    url = "/viser" + (f"?ticket={ticket.json()['ticket']}" if ticket.status_code == 201 else "")
    camera = _messages.ViewerCameraMessage(
        (1.0, 0.0, 0.0, 0.0), (0.0, -5.0, 5.0), 1.0, 0.01, 100.0, 480, 640, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    )
    seen, closed = b"", None
    with other.websocket_connect(url, subprotocols=[f"viser-v{viser_version}"]) as ws:
        ws.send_bytes(msgspec.msgpack.encode(camera.as_serializable_dict()))
        c.post(f"/api/sessions/{sid}/control", json={"action": "step"})  # the first's session changes meanwhile
        timer = threading.Timer(4.0, ws.close)  # the test client's receive() has no timeout: leave after 4 s
        timer.start()
        while True:
            message = ws.receive()
            if message["type"] == "websocket.close":
                closed = message.get("code")
                break
            seen += _viser_payload(message.get("bytes") or b"")
        timer.cancel()
    print(
        f"a viser client of the second visitor ({'its ticket' if '?' in url else 'no ticket'}): "
        f"{len(seen)} bytes in 4 s, the first's session id among them: {sid.encode() in seen}"
        + (f"; closed {closed}" if closed else "")
    )
    c.post(f"/api/sessions/{sid}/live", json={})
    c.post(f"/api/sessions/{sid}/control", json={"action": "play", "speed": 10})  # its stream goes on meanwhile
    other.cookies.clear()
    grpc = {"content-type": "application/grpc-web+proto", "x-grpc-web": "1"}
    got = b""
    with other.stream(
        "POST", "/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages", content=b"\x00" * 5, headers=grpc
    ) as r:
        status = r.status_code
        deadline = time.monotonic() + 4
        if status == 200:
            for chunk in r.iter_raw():
                got += chunk
                if time.monotonic() > deadline or len(got) > 4_000_000:
                    break
    print(f"the live relay, no token or pass, while the first's session is followed: {status}, {len(got)} bytes")
    c.post(f"/api/sessions/{sid}/control", json={"action": "pause"})
    c.delete(f"/api/sessions/{sid}/live")
    other.delete(f"/api/sessions/{mine['id']}", headers=headers)
    c.delete(f"/api/sessions/{sid}")


def slow_headers(settings, n: int = 50) -> None:
    import uvicorn

    from app.main import create_app
    from app.serving import bind_socket, uvicorn_config

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    served = dataclasses.replace(settings, port=port, header_timeout_seconds=2.0)
    server = uvicorn.Server(uvicorn_config(create_app(served), served, log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [bind_socket("127.0.0.1", port)]}, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.1)
    start = time.monotonic()
    socks = []
    for _ in range(n):
        sock = socket.create_connection(("127.0.0.1", port), timeout=60)
        sock.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
        socks.append(sock)
    closed = sum(1 for sock in socks if sock.recv(1) == b"")
    print(f"{n} slow-header connections: {closed} closed by the server within {time.monotonic() - start:.1f} s")
    for sock in socks:
        sock.close()
    server.should_exit = True
    thread.join(30)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cycles", type=int, default=10, help="recordings to start and stop")
    a = p.parse_args()
    from app.main import create_app
    from app.settings import ServerSettings
    from tests.app.client import AppClient

    folder = tempfile.mkdtemp(prefix="hardening-probe-")
    settings = ServerSettings(
        max_sessions=4,
        start_playing=False,
        seed=0,
        compare=("cpca",),
        recordings_dir=folder,
        rerun_grpc_port=0,
        viser=True,
        viser_port=0,
    )
    with AppClient(create_app(settings)) as c:
        recording_cycles(c, a.cycles)
        bodies(c)
        other = AppClient(c.app, tokens=False)
        c.post("/api/sessions", json={})
        listed = other.get("/api/sessions").json()
        print(f"GET /api/sessions from another client: {json.dumps(listed)}")
        another_visitor(c, other)
        viser_and_relay(c, other)
    slow_headers(settings)


if __name__ == "__main__":
    main()

"""The web app under hostile input and faults: each finding of a probe of the app, reproduced and held fixed.

Loopback only, small loops, no test that passes or fails on a timer.  The findings, what they did and what
the app does now are in docs/notes/2026-12-16-app-hardening.md.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import tempfile

import httpx
import pytest
from starlette.websockets import WebSocketDisconnect

from app.main import create_app
from app.settings import ServerSettings
from tests.app.client import TOKEN_HEADER, AppClient, free_port, new_session, serving

RECORDINGS = tempfile.mkdtemp(prefix="reliability-recordings-")
SETTINGS = ServerSettings(
    max_sessions=3,
    start_playing=False,
    seed=0,
    display_scale=1,
    idle_timeout_seconds=60,
    compare=("cpca",),
    recordings_dir=RECORDINGS,
    rerun_grpc_port=0,
    rerun_viewer_cache=os.path.join(RECORDINGS, "viewer-cache"),
)


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    yield SETTINGS
    shutil.rmtree(RECORDINGS, ignore_errors=True)


def until_closed(ws) -> tuple[int, dict | None]:
    """Read a stream until the server closes it: the close code and its last ``closed`` message, if any."""
    closed = None
    while True:
        message = ws.receive()
        if message["type"] == "websocket.close":
            return message.get("code", 1000), closed
        if message.get("text") and json.loads(message["text"]).get("type") == "closed":
            closed = json.loads(message["text"])


@pytest.fixture
def raw(client):
    """A client of the same app that sends no token of its own (another browser, a script)."""
    return AppClient(client.app, tokens=False)


# ---------------------------------------------------------------------- sessions as capabilities
def test_a_new_session_comes_with_a_token_and_every_route_of_it_needs_it(c, raw):
    sid, mine = new_session(c)
    other = {TOKEN_HEADER: "x" * 22}
    routes = [
        ("GET", f"/api/sessions/{sid}", None),
        ("POST", f"/api/sessions/{sid}/control", {"action": "pause"}),
        ("POST", f"/api/sessions/{sid}/answer", {"question": "What is the color of the chair?"}),
        ("GET", f"/api/sessions/{sid}/frames/ego.jpg", None),
        ("GET", f"/api/sessions/{sid}/recording", None),
        ("POST", f"/api/sessions/{sid}/recording", {}),
        ("DELETE", f"/api/sessions/{sid}", None),
    ]
    for method, url, body in routes:
        assert raw.request(method, url, json=body).status_code == 401, url
        r = raw.request(method, url, json=body, headers=other)
        assert r.status_code == 403 and "not the token" in r.json()["detail"], url
    assert raw.get(f"/api/sessions/{sid}", headers=mine).status_code == 200
    assert raw.get(f"/api/sessions/{sid}/frames/map.jpg", headers=mine).status_code == 200
    assert "X-Session-Token" in raw.get(f"/api/sessions/{sid}").json()["detail"]  # says what to send
    r = raw.get(f"/api/sessions/{sid}/frames/map.jpg?token={mine[TOKEN_HEADER]}")  # a token in a URL reaches logs
    assert r.status_code == 401 and "X-Session-Token header" in r.json()["detail"]
    assert raw.delete(f"/api/sessions/{sid}", headers=mine).status_code == 204


def test_the_session_list_shows_only_the_callers_sessions(c, raw):
    a, a_headers = new_session(c)
    b, b_headers = new_session(c)
    listed = raw.get("/api/sessions").json()
    assert listed["sessions"] == [] and listed["open"] == 2
    assert [s["id"] for s in raw.get("/api/sessions", headers=a_headers).json()["sessions"]] == [a]
    both = {TOKEN_HEADER: f"{a_headers[TOKEN_HEADER]},{b_headers[TOKEN_HEADER]}"}
    assert {s["id"] for s in raw.get("/api/sessions", headers=both).json()["sessions"]} == {a, b}
    assert "token" not in raw.get(f"/api/sessions/{a}", headers=a_headers).json()  # only its creation returns it


def test_the_stream_needs_the_token(c, raw):
    sid, mine = new_session(c)
    for url, headers, code in [
        (f"/api/sessions/{sid}/stream", {}, 4401),
        (f"/api/sessions/{sid}/stream", {TOKEN_HEADER: "wrong"}, 4403),
        (f"/api/sessions/{sid}/stream?token={mine[TOKEN_HEADER]}", {}, 4401),  # tokens stay out of URLs
        ("/api/sessions/nope/stream", {TOKEN_HEADER: "x"}, 4404),
    ]:
        with raw.websocket_connect(url, headers=headers) as ws:  # accepted, then closed with the code that says why
            message = ws.receive()
        assert message["type"] == "websocket.close" and message["code"] == code, (url, message)
    with raw.websocket_connect(f"/api/sessions/{sid}/stream", headers=mine) as ws:
        assert ws.receive_bytes()[:1] == b"\x01"


def test_compare_returns_a_token_per_session(c, raw):
    r = c.post("/api/compare", json={"agents": ["lstm", "cpca"]})
    assert r.status_code == 201, r.text
    sessions = r.json()["sessions"]
    assert len({s["token"] for s in sessions}) == 2
    for s in sessions:
        assert raw.get(f"/api/sessions/{s['id']}").status_code == 401
        assert raw.get(f"/api/sessions/{s['id']}", headers={TOKEN_HEADER: s["token"]}).status_code == 200


def test_a_long_session_id_is_not_echoed_back(raw):
    r = raw.get("/api/sessions/" + "a" * 20_000)
    assert r.status_code == 404 and len(r.content) < 400


# ---------------------------------------------------------------------- bounded, checked requests
def test_a_body_over_the_limit_is_refused_413_declared_or_streamed(c):
    big = b'{"seed": 1, "x": "' + b"a" * 1_000_000 + b'"}'
    r = c.post("/api/sessions", content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and "65536" in r.text
    chunks = (big[i : i + 65_536] for i in range(0, len(big), 65_536))  # no Content-Length: chunked
    r = c.post("/api/sessions", content=chunks, headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    assert len(c.app.state.manager) == 0  # nothing was created


def test_unknown_fields_are_refused_and_a_422_does_not_echo_the_input(c):
    r = c.post("/api/sessions", json={"seed": 1, "extra": "a" * 50_000})
    assert r.status_code == 422 and len(r.content) < 1_000
    assert r.json()["detail"][0]["loc"] == ["body", "extra"] and "50000 characters" in r.json()["detail"][0]["input"]
    r = c.post("/api/compare", json={"agents": [f"agent{i}" for i in range(5_000)]})
    assert r.status_code == 422 and len(r.content) < 1_000


@pytest.mark.parametrize(
    ("speed", "why"),
    [("NaN", "finite"), ("Infinity", "finite"), ("1e-12", "greater than or equal to 0.1"), ("true", "valid number")],
)
def test_a_speed_that_is_not_a_sane_number_is_422(c, speed, why):
    sid, headers = new_session(c)
    body = f'{{"action": "play", "speed": {speed}}}'
    r = c.post(f"/api/sessions/{sid}/control", content=body, headers={**headers, "Content-Type": "application/json"})
    assert r.status_code == 422 and why in r.text, r.text
    assert c.get(f"/api/sessions/{sid}").json()["speed"] != 1.0  # nothing was applied; the session lives
    r = c.post(f"/api/sessions/{sid}/control", json={"action": "play", "speed": 1000}, headers=headers)
    assert r.status_code == 422 and "steps per second" in r.json()["detail"]  # past the server's limit


def test_the_interactive_docs_that_load_from_cdns_are_gone_the_schema_stays(c):
    assert c.get("/docs").status_code == 404 and c.get("/redoc").status_code == 404
    assert c.get("/openapi.json").status_code == 200


# ---------------------------------------------------------------------- origins, host names, headers
def test_a_websocket_from_a_foreign_origin_is_refused(c):
    sid, headers = new_session(c)
    url = f"/api/sessions/{sid}/stream"
    evil = {**headers, "Origin": "http://evil.example"}
    with pytest.raises(WebSocketDisconnect) as e, c.websocket_connect(url, headers=evil):
        pass
    assert e.value.code == 4403
    with c.websocket_connect(url, headers={**headers, "Origin": "http://127.0.0.1"}) as ws:  # the page's own origin
        assert ws.receive_bytes()[:1] == b"\x01"


def test_state_changing_requests_from_a_foreign_origin_are_refused(c):
    sid, headers = new_session(c)
    evil = {**headers, "Origin": "http://evil.example"}
    r = c.post(f"/api/sessions/{sid}/control", json={"action": "step"}, headers=evil)
    assert r.status_code == 403 and "cross-origin" in r.json()["detail"]
    assert c.delete(f"/api/sessions/{sid}", headers=evil).status_code == 403
    assert c.post("/api/sessions", json={}, headers={"Origin": "http://evil.example"}).status_code == 403
    assert c.get(f"/api/sessions/{sid}", headers=evil).status_code == 200  # reading is not state-changing
    assert c.post(f"/api/sessions/{sid}/control", json={"action": "step"}, headers=headers).status_code == 200


def test_a_foreign_host_name_is_refused_dns_rebinding(c):
    r = c.get("/api/health", headers={"Host": "evil.example"})
    assert r.status_code == 400 and "evil.example" not in r.text
    assert c.get("/api/health", headers={"Host": "localhost:8000"}).status_code == 200


def test_responses_carry_security_headers(c):
    for path in ("/", "/api/health", "/static/app.js", "/api/sessions/nope"):
        h = c.get(path).headers
        assert h["x-content-type-options"] == "nosniff" and h["referrer-policy"] == "no-referrer", path
        assert (
            "frame-ancestors 'self'" in h["content-security-policy"]
            and "default-src 'self'" in h["content-security-policy"]
        ), path


def test_no_file_system_path_in_health_or_agents(c):
    import os

    text = c.get("/api/health").text + c.get("/api/agents").text
    assert os.getcwd() not in text and "/home/" not in text and "/root" not in text and "/tmp/" not in text


def test_beyond_loopback_every_request_needs_the_app_token():
    import dataclasses

    settings = dataclasses.replace(SETTINGS, host="0.0.0.0", app_token=None)
    token = settings.app_token
    assert token and len(token) >= 24  # generated, as Jupyter does
    with AppClient(create_app(settings)) as c:
        assert c.get("/api/health").status_code == 401
        r = c.get(f"/?app_token={token}")
        assert (
            r.status_code == 200
            and "HttpOnly" in r.headers["set-cookie"]
            and "SameSite=Strict" in r.headers["set-cookie"]
        )
        assert c.get("/api/health").status_code == 200  # the cookie now carries it
        c.cookies.clear()
        assert c.get("/api/health", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        assert c.get("/api/health", headers={"Authorization": "Bearer wrong-token"}).status_code == 401
        with pytest.raises(WebSocketDisconnect) as e, c.websocket_connect("/api/sessions/x/stream"):
            pass
        assert e.value.code == 4401


# ---------------------------------------------------------------------- recordings: no leaks, quotas
def _threads() -> int:
    return len(os.listdir("/proc/self/task"))  # native threads too (rerun's are not Python threads)


def test_six_recordings_started_and_stopped_leave_at_most_three_threads(c):
    sid, headers = new_session(c)
    before = _threads()
    for _ in range(6):
        assert c.post(f"/api/sessions/{sid}/recording", json={}, headers=headers).status_code == 201
        assert c.post(f"/api/sessions/{sid}/control", json={"action": "step"}, headers=headers).status_code == 200
        assert c.delete(f"/api/sessions/{sid}/recording", headers=headers).status_code == 200
    assert _threads() - before <= 3, f"{_threads() - before} more threads after six recordings"


def test_live_following_started_and_stopped_leaves_no_threads_behind(c):
    sid, headers = new_session(c)
    assert c.post(f"/api/sessions/{sid}/live", json={}, headers=headers).status_code == 200  # starts the gRPC hub
    assert c.delete(f"/api/sessions/{sid}/live", headers=headers).status_code == 204
    before = _threads()
    for _ in range(4):
        assert c.post(f"/api/sessions/{sid}/live", json={}, headers=headers).status_code == 200
        assert c.delete(f"/api/sessions/{sid}/live", headers=headers).status_code == 204
    assert _threads() - before <= 2


def test_recordings_have_a_quota(c):
    import dataclasses

    sid, headers = new_session(c)
    service = c.app.state.recordings
    in_folder = len(list(service.folder.glob("*.rrd")))  # every file counts, whoever owns it (list() shows one's own)
    service.settings = dataclasses.replace(service.settings, max_recordings=in_folder + 1)
    try:
        assert c.post(f"/api/sessions/{sid}/recording", json={}, headers=headers).status_code == 201
        assert c.delete(f"/api/sessions/{sid}/recording", headers=headers).status_code == 200
        r = c.post(f"/api/sessions/{sid}/recording", json={}, headers=headers)
        assert r.status_code == 409 and "full" in r.json()["detail"] and "DELETE" in r.json()["detail"]
    finally:
        service.settings = c.app.state.settings
    r = c.post(f"/api/sessions/{sid}/recording", json={}, headers=headers)
    assert r.status_code == 201 and sid not in r.json()["recording"]["name"]  # no session id in the shared list
    assert c.post(f"/api/sessions/{sid}/recording", json={}, headers=headers).status_code == 409  # one at a time
    assert c.post(f"/api/sessions/{sid}/recording", json={"name": "x", "size": 1}, headers=headers).status_code == 422


# ---------------------------------------------------------------------- lifecycle
def test_deleting_a_session_closes_its_open_stream(c):
    sid, headers = new_session(c)
    with c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        assert ws.receive_bytes()[:1] == b"\x01"
        assert AppClient(c.app, tokens=False).delete(f"/api/sessions/{sid}", headers=headers).status_code == 204
        code, closed = until_closed(ws)
    assert code == 4410 and "closed" in closed["reason"]


def test_a_session_past_its_lifetime_is_reaped_even_with_an_open_stream(c):
    sid, _ = new_session(c)
    manager = c.app.state.manager
    with c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        assert ws.receive_bytes()[:1] == b"\x01"
        assert manager.reap_idle() == []  # in use and young: kept
        manager.get(sid).created -= SETTINGS.max_session_seconds + 1  # as if it had run an hour
        assert manager.reap_idle() == [sid]
        assert until_closed(ws)[0] == 4410


def test_a_crashed_session_thread_is_logged_and_reported(c, caplog):
    sid, headers = new_session(c)
    session = c.app.state.manager.get(sid)

    def crash(command: str) -> None:
        raise OverflowError("timeout value is too large")

    session._apply = crash  # what a 1e-12 speed did in Condition.wait
    with caplog.at_level("ERROR", logger="app.sessions"), c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        assert ws.receive_bytes()[:1] == b"\x01"
        session.control("step")
        code, closed = until_closed(ws)
    assert code == 1011 and "error" in closed["reason"]
    assert any("stopped after an error" in r.message for r in caplog.records)
    r = c.get(f"/api/sessions/{sid}", headers=headers)
    assert (r.status_code == 410 and "OverflowError" in r.json()["detail"]) or r.status_code == 404  # or reaped


# ---------------------------------------------------------------------- a real server: connection limits
@pytest.fixture(scope="module")
def server(settings):
    """The app under uvicorn with :func:`app.serving.uvicorn_config`'s limits, a head timeout of 0.5 s."""
    import dataclasses

    import uvicorn

    from app.serving import bind_socket, uvicorn_config

    served = dataclasses.replace(settings, port=free_port(), header_timeout_seconds=0.5)
    sock = bind_socket("127.0.0.1", served.port)
    server = uvicorn.Server(uvicorn_config(create_app(served), served, log_level="warning"))
    with serving(server, timeout=60, sockets=[sock]):
        yield served.port


def _send(port: int, data: bytes) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    sock.sendall(data)
    return sock


def test_a_connection_that_sends_half_a_request_head_is_closed(server):
    socks = [_send(server, b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ") for _ in range(5)]
    for sock in socks:
        with sock:
            assert sock.recv(1024) == b""  # closed by the server (30 s would fail the recv instead)
    with _send(server, b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n") as sock:
        assert sock.recv(1024).startswith(b"HTTP/1.1 200")


def test_an_idle_keep_alive_connection_is_closed_too(server):
    with _send(server, b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n") as sock:
        assert sock.recv(65536).startswith(b"HTTP/1.1 200")
        sock.sendall(b"GET /api/health HTTP/1.1\r\n")  # a second request, never finished
        assert sock.recv(1024) == b""


def test_a_streamed_body_over_the_limit_is_refused_by_the_server(server):
    head = b"POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
    chunk = b"a" * 16_384
    body = b"".join(b"%x\r\n%s\r\n" % (len(chunk), chunk) for _ in range(8)) + b"0\r\n\r\n"
    with _send(server, head + b"Transfer-Encoding: chunked\r\n\r\n" + body) as sock:
        assert sock.recv(1024).startswith(b"HTTP/1.1 413")


def test_a_second_server_on_a_busy_port_fails_before_loading_any_agent(monkeypatch):
    import app.__main__ as entry

    def no_loading(settings):
        raise AssertionError("agents were loaded before the port was taken")

    monkeypatch.setattr(entry, "load_agents", no_loading)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        with pytest.raises(SystemExit, match="cannot listen on 127.0.0.1"):
            entry.serve(ServerSettings(port=busy.getsockname()[1]))


def test_the_printed_url_carries_the_app_token_beyond_loopback():
    from app.__main__ import parse_args, served_url

    s = parse_args(["--host", "0.0.0.0", "--untrained"])
    assert served_url(s, 8000) == f"http://localhost:8000/?app_token={s.app_token}"
    assert served_url(parse_args(["--untrained"]), 8000) == "http://localhost:8000/"
    assert parse_args(["--untrained", "--app-token", "a-token-of-mine"]).app_token == "a-token-of-mine"


# ---------------------------------------------------------------------- viser, rerun and start-up
def test_viser_refuses_foreign_origins_and_host_names():
    import http.client

    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from app.viser_guard import guard_viser

    guard_viser()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        port = server.get_port()
        with pytest.raises(InvalidStatus) as e:
            connect(f"ws://127.0.0.1:{port}/", origin="http://evil.example", open_timeout=30)
        assert e.value.response.status_code == 403
        connect(f"ws://127.0.0.1:{port}/", origin=f"http://127.0.0.1:{port}", open_timeout=30).close()
        connect(f"ws://127.0.0.1:{port}/", open_timeout=30).close()  # no Origin: the app's relay, a script
        for host, status in [("evil.example", 403), (f"127.0.0.1:{port}", 200), (f"localhost:{port}", 200)]:
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
            conn.request("GET", "/", headers={"Host": host})
            assert conn.getresponse().status == status, host
            conn.close()
    finally:
        server.stop()


def test_the_viewer_fetch_and_the_grpc_server_stay_on_loopback_and_the_apps_origins():
    from app.rerun_viewer import cors_origins, viewer_server_command

    command = viewer_server_command()
    assert command[command.index("--bind") + 1] == "127.0.0.1"
    assert cors_origins(8000) == ["http://127.0.0.1:8000", "http://localhost:8000"]
    assert not any("*" in origin for origin in cors_origins(8000))


def test_a_broken_export_under_checkpoints_dir_is_skipped_with_a_warning(tmp_path, caplog):
    from app.agent import load_agents

    broken = tmp_path / "broken_export"
    broken.mkdir()
    (broken / "model.safetensors").write_bytes(b"not safetensors")
    with caplog.at_level("WARNING", logger="app.agent"):
        registry = load_agents(ServerSettings(checkpoints_dir=str(tmp_path), seed=0))
    assert list(registry) == ["lstm"] and any("broken_export" in r.message for r in caplog.records)


def test_the_page_works_under_its_content_security_policy(server, browser):
    """The real page in Chromium, with its CSP enforced: it streams frames and no policy violation is reported."""
    page = browser.new_page()
    try:
        violations = []
        page.on("console", lambda m: violations.append(m.text) if "Content Security Policy" in m.text else None)
        page.goto(f"http://127.0.0.1:{server}/")
        page.wait_for_selector("#map[src^='blob:']", state="attached", timeout=60_000)  # over the token's socket
        assert violations == []
    finally:
        page.close()


def test_the_access_log_never_prints_a_token():
    """uvicorn's access line carries the query string; the filter the app installs writes every secret as REDACTED."""
    import logging

    from app.security import REDACTED, RedactSecrets, redact, redact_server_logs

    redact_server_logs()
    redact_server_logs()  # once only, however often apps are made
    access = logging.getLogger("uvicorn.access")
    assert sum(isinstance(f, RedactSecrets) for f in access.filters) == 1
    record = logging.LogRecord(
        "uvicorn.access", logging.INFO, __file__, 1, '%s - "%s %s HTTP/%s" %d',
        ("127.0.0.1:5000", "GET", "/api/sessions/ab/frames/ego.jpg?token=J8MXsecret&x=1", "1.1", 200), None,
    )  # fmt: skip
    for f in access.filters:
        f.filter(record)
    line = record.getMessage()
    assert "J8MXsecret" not in line and f"token={REDACTED}&x=1" in line
    assert redact("/a?app_token=s1&key=s2;ticket=s3 token=s4") == (
        f"/a?app_token={REDACTED}&key={REDACTED};ticket={REDACTED} token={REDACTED}"
    )
    assert redact("/api/recordings/monkey.rrd?expires=5") == "/api/recordings/monkey.rrd?expires=5"  # names stay


def test_a_served_request_with_a_token_in_its_url_logs_it_redacted(settings, caplog):
    """The real server's access log, at info level, for a request whose URL carries a session token."""
    import dataclasses

    import uvicorn

    from app.serving import bind_socket, uvicorn_config

    served = dataclasses.replace(settings, port=free_port())
    sock = bind_socket("127.0.0.1", served.port)
    server = uvicorn.Server(uvicorn_config(create_app(served), served, log_level="info"))
    secret = "J8MXdoNotLogMe"
    access = logging.getLogger("uvicorn.access")  # uvicorn's own config stops it propagating to the root
    access.addHandler(caplog.handler)
    try:
        with caplog.at_level(logging.INFO), serving(server, timeout=60, sockets=[sock]):
            assert httpx.get(f"http://127.0.0.1:{served.port}/api/health?token={secret}").status_code == 401
            assert httpx.get(f"http://127.0.0.1:{served.port}/?ticket={secret}").status_code == 200
    finally:
        access.removeHandler(caplog.handler)
    lines = [r.getMessage() for r in caplog.records if r.name.startswith("uvicorn")]
    assert any("/api/health?token=REDACTED" in line for line in lines), lines
    assert any("/?ticket=REDACTED" in line for line in lines), lines
    assert not any(secret in line for line in lines)


def test_a_browser_sees_the_documented_close_codes_and_a_session_outlives_its_stream(server):
    """Over a real socket (not the test client): a refused stream is accepted, then closed with 4404 / 4403 / 4401
    (a refused handshake would reach a browser as a bare 1006); and closing the last stream leaves the session."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    def close_code(path: str) -> int | None:
        with connect(f"ws://127.0.0.1:{server}{path}", open_timeout=30) as ws:
            with pytest.raises(ConnectionClosed):
                ws.recv(timeout=10)
            return ws.protocol.close_code

    r = httpx.post(f"http://127.0.0.1:{server}/api/sessions", json={})
    sid, token = r.json()["id"], r.json()["token"]
    assert close_code("/api/sessions/nope/stream?ticket=x") == 4404
    assert close_code(f"/api/sessions/{sid}/stream?ticket=wrong") == 4401
    assert close_code(f"/api/sessions/{sid}/stream") == 4401
    ticket = httpx.post(f"http://127.0.0.1:{server}/api/sessions/{sid}/ticket", headers={TOKEN_HEADER: token}).json()
    with connect(f"ws://127.0.0.1:{server}/api/sessions/{sid}/stream?ticket={ticket['ticket']}", open_timeout=30) as ws:
        assert isinstance(ws.recv(timeout=30), bytes)  # a frame: the stream works, then the client leaves
    headers = {TOKEN_HEADER: token}
    assert httpx.get(f"http://127.0.0.1:{server}/api/sessions/{sid}", headers=headers).status_code == 200
    assert httpx.delete(f"http://127.0.0.1:{server}/api/sessions/{sid}", headers=headers).status_code == 204

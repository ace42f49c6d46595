"""The web app under hostile input and faults: each finding of a probe of the app, reproduced and held fixed.

Loopback only, small loops, no test that passes or fails on a timer.  The findings, what they did and what
the app does now are in docs/notes/2026-12-16-app-hardening.md.
"""

from __future__ import annotations

import pytest
from starlette.websockets import WebSocketDisconnect

from app.main import create_app
from app.settings import ServerSettings
from tests.app.client import TOKEN_HEADER, AppClient, new_session

SETTINGS = ServerSettings(
    max_sessions=3, start_playing=False, seed=0, display_scale=1, idle_timeout_seconds=60, compare=("cpca",)
)


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    return SETTINGS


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
    assert raw.get(f"/api/sessions/{sid}/frames/map.jpg?token={mine[TOKEN_HEADER]}").status_code == 200
    assert "X-Session-Token" in raw.get(f"/api/sessions/{sid}").json()["detail"]  # says what to send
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
    for url, code in [
        (f"/api/sessions/{sid}/stream", 4401),
        (f"/api/sessions/{sid}/stream?token=wrong", 4403),
        ("/api/sessions/nope/stream?token=x", 4404),
    ]:
        with pytest.raises(WebSocketDisconnect) as e, raw.websocket_connect(url) as ws:
            ws.receive()
        assert e.value.code == code, url
    with raw.websocket_connect(f"/api/sessions/{sid}/stream?token={mine[TOKEN_HEADER]}") as ws:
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
    url = f"/api/sessions/{sid}/stream?token={headers[TOKEN_HEADER]}"
    with pytest.raises(WebSocketDisconnect) as e, c.websocket_connect(url, headers={"Origin": "http://evil.example"}):
        pass
    assert e.value.code == 4403
    with c.websocket_connect(url, headers={"Origin": "http://127.0.0.1"}) as ws:  # the page's own origin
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

"""The web app under hostile input and faults: each finding of a probe of the app, reproduced and held fixed.

Loopback only, small loops, no test that passes or fails on a timer.  The findings, what they did and what
the app does now are in docs/notes/2026-12-16-app-hardening.md.
"""

from __future__ import annotations

import pytest
from starlette.websockets import WebSocketDisconnect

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

"""One visitor cannot touch another's session (issue 34): tokens out of URLs, tickets, viser and the rerun relay.

Each test is an attack a second visitor (a session of its own, not the first's token) tried, and is refused; and
the legitimate form works.  viser clients connect through the app's relay with a raw WebSocket that sends one
camera message, which is what makes viser count it as a client (a browser does the same first).
"""

from __future__ import annotations

import dataclasses
import logging
import tempfile
import time

import httpx
import msgspec
import pytest
from viser import _messages

from app.main import create_app
from app.settings import ServerSettings
from app.tickets import TicketBook
from tests.app.client import TOKEN_HEADER, AppClient, free_port, new_session, serving

SETTINGS = ServerSettings(
    max_sessions=4, start_playing=False, seed=0, display_scale=1, idle_timeout_seconds=60, viser=True, viser_port=0,
    recordings_dir=tempfile.mkdtemp(prefix="visitors-"), rerun_grpc_port=0,
)  # fmt: skip
VISER_PROTOCOL = "viser-v" + __import__("viser").__version__
RELAY_READ = "/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages"
GRPC_WEB = {"content-type": "application/grpc-web+proto", "x-grpc-web": "1"}


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    return SETTINGS


@pytest.fixture
def raw(client):
    """A client that sends no token of its own (another visitor, a script)."""
    return AppClient(client.app, tokens=False)


# ---------------------------------------------------------------------- tokens in URLs, tickets
@pytest.mark.parametrize(
    "path", ["/api/sessions/{sid}", "/api/sessions/{sid}/frames/ego.jpg", "/api/sessions", "/api/recordings"]
)
def test_a_token_in_a_rest_url_is_refused_with_a_401_that_says_to_use_the_header(c, raw, path):
    sid, mine = new_session(c)
    r = raw.get(path.format(sid=sid) + f"?token={mine[TOKEN_HEADER]}")
    assert r.status_code == 401 and "X-Session-Token header" in r.json()["detail"]
    assert raw.get(path.format(sid=sid), headers=mine).status_code == 200


def test_a_stream_ticket_opens_its_sessions_stream_once_and_nothing_else(c, raw):
    sid, mine = new_session(c)
    other, theirs = new_session(c)
    assert raw.post(f"/api/sessions/{sid}/ticket").status_code == 401  # a ticket needs the token
    r = raw.post(f"/api/sessions/{sid}/ticket", headers=mine)
    assert r.status_code == 201 and r.json()["purpose"] == "stream" and r.json()["expires_in"] == 30.0
    ticket = r.json()["ticket"]
    assert raw.get(f"/api/sessions/{sid}", params={"ticket": ticket}).status_code == 401  # not a download ticket
    ticket = raw.post(f"/api/sessions/{sid}/ticket", headers=mine).json()["ticket"]
    with raw.websocket_connect(f"/api/sessions/{other}/stream?ticket={ticket}") as ws:  # another session's stream
        assert ws.receive()["code"] == 4403
    ticket = raw.post(f"/api/sessions/{sid}/ticket", headers=mine).json()["ticket"]
    with raw.websocket_connect(f"/api/sessions/{sid}/stream?ticket={ticket}") as ws:
        assert ws.receive_bytes()[:1] == b"\x01"  # the stream works with the ticket
    with raw.websocket_connect(f"/api/sessions/{sid}/stream?ticket={ticket}") as ws:  # spent: a copy opens nothing
        message = ws.receive()
    assert message["code"] == 4401 and "spent" in message["reason"]
    assert raw.post(f"/api/sessions/{sid}/ticket", json={"purpose": "admin"}, headers=mine).status_code == 422


def test_a_download_ticket_is_one_get_of_its_session(c, raw):
    sid, mine = new_session(c)
    other, _ = new_session(c)
    ticket = raw.post(f"/api/sessions/{sid}/ticket", json={"purpose": "download"}, headers=mine).json()["ticket"]
    assert (
        raw.post(f"/api/sessions/{sid}/control", params={"ticket": ticket}, json={"action": "step"}).status_code == 401
    )
    ticket = raw.post(f"/api/sessions/{sid}/ticket", json={"purpose": "download"}, headers=mine).json()["ticket"]
    assert raw.get(f"/api/sessions/{other}/frames/ego.jpg", params={"ticket": ticket}).status_code == 403
    ticket = raw.post(f"/api/sessions/{sid}/ticket", json={"purpose": "download"}, headers=mine).json()["ticket"]
    r = raw.get(f"/api/sessions/{sid}/frames/ego.jpg", params={"ticket": ticket})
    assert r.status_code == 200 and r.content[:2] == b"\xff\xd8"
    assert raw.get(f"/api/sessions/{sid}/frames/ego.jpg", params={"ticket": ticket}).status_code == 401  # spent


def test_tickets_expire_and_the_book_stays_bounded():
    now = [0.0]
    book = TicketBook(ttl=30, clock=lambda: now[0])
    ticket = book.issue("stream", ("a",))
    now[0] = 31.0
    assert book.redeem(ticket, "stream") is None  # expired unused
    ticket = book.issue("viser", ("a", "b"))
    assert book.redeem(ticket, "stream") is None and book.redeem(ticket, "viser") is None  # shown once: spent
    ticket = book.issue("viser", ("a", "b"))
    assert book.redeem(ticket, "viser") == ("a", "b") and book.outstanding() == 0
    for _ in range(5000):
        book.issue("stream", ("a",))
    assert book.outstanding() == 4096
    with pytest.raises(ValueError, match="purpose"):
        book.issue("admin", ("a",))  # type: ignore[arg-type]


# ---------------------------------------------------------------------- viser per visitor
def _camera() -> bytes:
    message = _messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -5.0, 5.0), fov=1.0, near=0.01, far=100.0,
        image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0),
    )  # fmt: skip
    return msgspec.msgpack.encode(message.as_serializable_dict())


def _gui_update(uuid: str, value: object) -> bytes:
    return msgspec.msgpack.encode(_messages.GuiUpdateMessage(uuid, {"value": value}).as_serializable_dict())


def _viser_client(c, url: str, **kwargs):
    return c.websocket_connect(url, subprotocols=[VISER_PROTOCOL], **kwargs)


def _wait_for_panel(view, known: set) -> object:
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        new = [p for p in view.panels() if id(p) not in known]
        if new:
            return new[0]
        time.sleep(0.05)
    raise AssertionError("viser never registered the relayed client")


def test_the_viser_socket_needs_a_ticket_or_a_token(c, raw):
    sid, mine = new_session(c)
    for url, headers, code in [
        ("/viser", {}, 4401),
        ("/viser?ticket=forged", {}, 4401),
        (f"/viser?token={mine[TOKEN_HEADER]}", {}, 4401),
        ("/viser", {TOKEN_HEADER: "x" * 22}, 4403),
    ]:
        with _viser_client(raw, url, headers=headers) as ws:
            message = ws.receive()
        assert message["type"] == "websocket.close" and message["code"] == code, (url, message)
    assert raw.get("/api/viser").status_code == 401  # the API says nothing without a token
    assert raw.post("/api/viser/ticket").status_code == 401
    assert raw.post("/api/viser/ticket", headers={TOKEN_HEADER: "x" * 22}).status_code == 403


def test_a_viser_client_sees_and_drives_only_the_sessions_it_presented(c, raw):
    view = c.app.state.viser
    victim, victims = new_session(c, seed=1)
    mine, my_headers = new_session(c, seed=2)
    c.post(f"/api/sessions/{victim}/control", json={"action": "play", "speed": 2})
    body = raw.post("/api/viser/ticket", headers=my_headers).json()
    assert body["sessions"] == [mine] and f"/viser?ticket={body['ticket']}" in body["url"]
    victim_ticket = raw.post("/api/viser/ticket", headers=victims).json()["ticket"]
    with _viser_client(raw, f"/viser?ticket={victim_ticket}") as victim_ws:
        victim_ws.send_bytes(_camera())
        victim_panel = _wait_for_panel(view, set())
        with _viser_client(raw, f"/viser?ticket={body['ticket']}") as ws:
            ws.send_bytes(_camera())
            panel = _wait_for_panel(view, {id(victim_panel)})
            assert panel.granted == {mine} and victim_panel.granted == {victim}
            assert victim not in panel.session_dropdown.options  # the dropdown lists no other session's id
            assert panel.following.id == mine
            # Forged GUI messages: pick the victim in its own dropdown, press the victim panel's Pause, type into
            # the victim panel's question box.  Then one to its own question box, which must arrive.
            ws.send_bytes(_gui_update(panel.session_dropdown._impl.uuid, victim))
            ws.send_bytes(_gui_update(victim_panel.playback._impl.uuid, "Pause"))
            ws.send_bytes(_gui_update(victim_panel.question._impl.uuid, "what is the color of the bed"))
            ws.send_bytes(_gui_update(panel.question._impl.uuid, "what is the color of the chair"))
            deadline = time.monotonic() + 10
            while panel._question != "what is the color of the chair" and time.monotonic() < deadline:
                time.sleep(0.05)
            assert panel._question == "what is the color of the chair"  # its own panel took its message
            assert panel.following is None or panel.following.id == mine
            assert victim_panel._question == "" and c.get(f"/api/sessions/{victim}").json()["playing"] is True
            described = raw.get("/api/viser", headers=my_headers).json()
            assert described["shown"] == {mine: 1} and described["clients"] == 1  # nothing of the victim's view
        with _viser_client(raw, f"/viser?ticket={body['ticket']}") as ws:  # the ticket was single-use
            assert ws.receive()["code"] == 4401
    r = raw.post("/api/viser/follow", json={"session": None}, headers=my_headers)
    assert r.status_code == 200 and set(r.json()["shown"]) == {mine}


# ---------------------------------------------------------------------- the rerun live relay
def test_the_live_relay_reads_only_the_session_the_request_may_read(c, raw):
    victim, victims = new_session(c, seed=3)
    mine, my_headers = new_session(c, seed=4)
    r = raw.post(f"/api/sessions/{victim}/live", json={}, headers=victims)
    assert r.status_code == 200, r.text
    victim_port = r.json()["grpc_port"]
    cookie = r.cookies.get(f"probing_live_{SETTINGS.port}")
    set_cookie = r.headers["set-cookie"].lower()
    assert cookie and "httponly" in set_cookie and "samesite=strict" in set_cookie
    raw.cookies.clear()
    assert raw.post(RELAY_READ, content=b"\x00" * 5, headers=GRPC_WEB).status_code == 401  # no pass, no token
    r = raw.post(RELAY_READ, content=b"\x00" * 5, headers={**GRPC_WEB, **my_headers})
    assert r.status_code == 404  # the other visitor's own session is not live; the victim's is not reachable
    r = raw.post(RELAY_READ, content=b"\x00" * 5, headers={**GRPC_WEB, TOKEN_HEADER: "x" * 22})
    assert r.status_code == 403
    mine_live = raw.post(f"/api/sessions/{mine}/live", json={}, headers=my_headers).json()
    assert mine_live["grpc_port"] != victim_port  # a gRPC server per session: one server never holds both
    service = c.app.state.recordings
    assert service.live_session_of(cookie) == victim and service.live_session_of("forged") is None
    raw.delete(f"/api/sessions/{victim}/live", headers=victims)
    assert service.live_session_of(cookie) is None  # the pass ends with the following
    raw.delete(f"/api/sessions/{mine}/live", headers=my_headers)


# ---------------------------------------------------------------------- the access log
def test_the_access_log_of_a_visit_holds_no_token_and_no_live_ticket(caplog):
    """A real server, at info level: a visit (create, ticket, stream, frames by header, the 3D view's ticket, a
    refused ?token=) leaves no session token in the log, and every ticket in it is REDACTED."""
    import uvicorn

    from app.serving import bind_socket, uvicorn_config

    served = dataclasses.replace(SETTINGS, port=free_port())
    sock = bind_socket("127.0.0.1", served.port)
    server = uvicorn.Server(uvicorn_config(create_app(served), served, log_level="info"))
    base = f"http://127.0.0.1:{served.port}"
    loggers = [logging.getLogger(n) for n in ("uvicorn.access", "uvicorn.error")]
    for logger in loggers:
        logger.addHandler(caplog.handler)
    secrets_seen: list[str] = []
    try:
        with caplog.at_level(logging.INFO), serving(server, timeout=60, sockets=[sock]):
            from websockets.sync.client import connect

            s = httpx.post(f"{base}/api/sessions", json={}).json()
            headers = {TOKEN_HEADER: s["token"]}
            secrets_seen.append(s["token"])
            ticket = httpx.post(f"{base}/api/sessions/{s['id']}/ticket", headers=headers).json()["ticket"]
            secrets_seen.append(ticket)
            with connect(f"ws://127.0.0.1:{served.port}/api/sessions/{s['id']}/stream?ticket={ticket}") as ws:
                assert isinstance(ws.recv(timeout=30), bytes)
            assert httpx.get(f"{base}/api/sessions/{s['id']}/frames/ego.jpg", headers=headers).status_code == 200
            viser = httpx.post(f"{base}/api/viser/ticket", headers=headers).json()
            secrets_seen.append(viser["ticket"])
            assert httpx.get(base + viser["url"]).status_code == 200  # the 3D view's page, its ticket in the URL
            assert httpx.get(f"{base}/api/sessions/{s['id']}?token={s['token']}").status_code == 401
            httpx.delete(f"{base}/api/sessions/{s['id']}", headers=headers)
    finally:
        for logger in loggers:
            logger.removeHandler(caplog.handler)
    lines = [r.getMessage() for r in caplog.records if r.name.startswith("uvicorn")]
    assert any("stream?ticket=REDACTED" in line for line in lines), lines
    assert any("ticket=REDACTED" in line and "/viser/" in line for line in lines), lines
    for secret in secrets_seen:
        assert not any(secret in line for line in lines), secret

"""The viser 3D view (issue 5, "viser"): started and stopped by the app's lifespan, built from a session's room.

No browser: the scene and the panel are checked through a panel drawn on the server (``view.open_panel``), and the
GUI's question box through its callback (assigning a GUI value in Python runs it at once).  Per-visitor grants
through the relay are in tests/app/test_visitors.py.
"""

from __future__ import annotations

import dataclasses
import io
import socket
import time

import numpy as np
import pytest
from PIL import Image

from app.main import create_app  # noqa: E402
from app.sessions import SessionManager  # noqa: E402
from app.settings import ServerSettings  # noqa: E402
from app.viser_geometry import geom_mesh  # noqa: E402
from app.viser_panel import DRIVE_BUTTONS, IMAGINE_HINT  # noqa: E402
from app.viser_view import NEWEST, ViserView  # noqa: E402
from env.room import GROUP_ROOM  # noqa: E402
from env.shapes import shape_parts  # noqa: E402
from tests.app.client import AppClient as TestClient  # sends each session's token, as the page does

SETTINGS = ServerSettings(
    max_sessions=3, start_playing=False, seed=0, display_scale=2, idle_timeout_seconds=60, viser=True, viser_port=0
)


def port_is_free(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((SETTINGS.host, port))
        except OSError:
            return False
        return True


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    return SETTINGS


@pytest.fixture
def c(c):
    """The shared client; the panels a test opened on the server are closed after it."""
    yield c
    view = c.app.state.viser
    with view._lock:
        for key in [k for k in view._panels if isinstance(k, str)]:
            view._panels.pop(key).close()


def new_session(c, **body) -> dict:
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def view_of(c) -> ViserView:
    return c.app.state.viser


def panel_of(c, *sessions: dict):
    """A panel on the server granted ``sessions`` (what a client that presented their tokens gets)."""
    return view_of(c).open_panel(s["id"] for s in sessions)


def test_lifespan_starts_viser_on_a_free_port_and_the_api_says_where(c):
    view = view_of(c)
    assert view.port > 0 and not port_is_free(view.port)  # 0 asked for a free port; viser holds it
    s = new_session(c)
    body = c.get("/api/viser", headers={"X-Session-Token": s["token"]}).json()
    assert body["enabled"] is True and body["port"] == view.port
    assert body["url"] == "/viser/"  # relayed through the app's own port (app.routes.viser_relay)
    assert body["direct_url"] == f"http://127.0.0.1:{view.port}/"  # viser itself listens on loopback only
    assert body["following"] is None and body["shown"] == {s["id"]: 0}


def test_the_scene_is_built_from_the_sessions_room(c):
    s = new_session(c, seed=4)
    view = panel_of(c, s)
    assert view.follow(None).id == s["id"]  # the newest granted session is followed
    assert view.refresh()
    snap = c.app.state.manager.get(s["id"]).snapshot()
    model = view._physics[view._cfg].model
    room_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == 0 and model.geom_group[g] == GROUP_ROOM]
    assert len(view.room) == len(room_geoms) and {"floor0", "wall0"} <= set(view.room)
    assert len(view._objects) == len(snap.objects) >= 1
    for i, obj in enumerate(snap.objects):
        parts = [h for h in view.target.scene._handle_from_node_name if h.startswith(f"/objects/obj{i}/part")]
        assert len(parts) == len(shape_parts(obj.shape)), obj.shape
        np.testing.assert_allclose(view._objects[i].position, snap.pose.object_poses[i, :3], atol=1e-6)
    assert "Episode 0" in view.status.content and s["id"] in view.status.content


def test_every_geom_kind_becomes_a_closed_mesh(c):
    view = view_of(c).open_panel()
    model = view._physics[view._cfg].model
    for g in range(model.ngeom):
        if model.geom_group[g] == GROUP_ROOM or model.geom_dataid[g] >= 0:
            vertices, faces = geom_mesh(model, g)
            assert vertices.shape[1] == 3 and faces.shape[1] == 3 and faces.max() < len(vertices)


def test_the_view_follows_the_session_as_it_steps(c):
    s = new_session(c, seed=5)
    session = c.app.state.manager.get(s["id"])
    view = panel_of(c, s)
    view.follow(s["id"])
    view.refresh()
    for _ in range(3):
        c.post(f"/api/sessions/{s['id']}/control", json={"action": "step"})
    assert view.refresh()
    snap = session.snapshot()
    assert snap.step == 3 and view._drawn == (s["id"], snap.version)
    eye = session.agent.env_config.agent.eye_height
    np.testing.assert_allclose(view.agent_frame.position, (*snap.pose.agent_position, eye), atol=1e-6)
    assert view._path is not None and len(view._path.points) == len(snap.pose.trajectory) - 1 == 3
    h, w = session.agent.env_config.height, session.agent.env_config.width
    hd = SETTINGS.hd_width  # the panel shows the camera at display resolution by default
    assert view.frustum.image.shape == (h, w, 3) and view.ego_image.image.shape == (hd * h // w, hd, 3)
    assert snap.knowledge is not None and view._rings is not None  # the floor rings of what the probe knows
    assert not view.refresh()  # nothing new: nothing sent
    view.show_hd.value = False  # the agent's own input, upscaled as the page shows it
    assert view.refresh() and view.ego_image.image.shape == (2 * h, 2 * w, 3)


def test_an_object_that_moves_moves_in_the_scene(c):
    s = new_session(c, seed=6)
    view = panel_of(c, s)
    view.follow(s["id"])
    view.refresh()
    snap = c.app.state.manager.get(s["id"]).snapshot()
    poses = snap.pose.object_poses.copy()
    poses[0, :3] += (0.0, 0.0, 0.3)  # as if held and lifted
    moved = dataclasses.replace(snap, pose=dataclasses.replace(snap.pose, object_poses=poses, held=0))
    with view._lock:
        view._draw_pose(moved, view.ego_image.image)
    np.testing.assert_allclose(view._objects[0].position, poses[0, :3], atol=1e-6)


def test_the_gui_answers_a_typed_question_and_explains_a_refusal(c):
    s = new_session(c, seed=3, level="color")
    view = panel_of(c, s)
    view.follow(s["id"])
    view.question.value = s["suggested_question"]  # what typing in the panel does
    assert len(view.answers) == 5 and view.answers == sorted(view.answers, key=lambda a: -a[1])
    assert view.answers[0][0] in view.answers_box.content
    view.show_truth.value = True
    assert "Ground truth" in view.answers_box.content
    view.question.value = "what is the colr of the chiar"
    assert view.answers == [] and "chiar" in view.answers_box.content and "chair" in view.answers_box.content
    view.ask("")
    assert view.answers == [] and "Type a question" in view.answers_box.content
    view.show_truth.value = False


def test_playback_buttons_and_the_session_dropdown_of_the_granted_sessions_only(c):
    first, second, stranger = new_session(c, seed=1), new_session(c, seed=2), new_session(c, seed=3)
    view = panel_of(c, first, second)
    view.follow(None)
    assert view.following.id == second["id"]  # the newest granted one, not the stranger's newer session
    assert set(view.session_dropdown.options) == {NEWEST, first["id"], second["id"]}  # no other id is listed
    view.session_dropdown.value = first["id"]  # what picking in the panel does
    assert view.following.id == first["id"] and view.pinned
    view.session_dropdown.value = stranger["id"]  # a forged pick of a session it was not granted: refused
    assert view.following.id != stranger["id"]
    with pytest.raises(KeyError):
        view.follow(stranger["id"])
    view.follow(first["id"])
    view._on_playback("Step")
    view.following.wait_idle()
    assert c.get(f"/api/sessions/{first['id']}").json()["step"] == 1
    c.delete(f"/api/sessions/{first['id']}")  # the pinned session closes: back to the newest granted
    view._sync_sessions()
    assert view.following.id == second["id"] and view.session_dropdown.value == NEWEST


def test_the_page_can_make_its_viser_clients_follow_its_session(c):
    first, second, stranger = new_session(c), new_session(c), new_session(c)
    mine = {"X-Session-Token": f"{first['token']},{second['token']}"}
    panel, strangers = panel_of(c, first, second), panel_of(c, stranger)
    assert c.post("/api/viser/follow", json={"session": first["id"]}).status_code == 401  # a session needs its token
    r = c.post("/api/viser/follow", json={"session": first["id"]}, headers=mine)
    assert r.status_code == 200 and r.json()["following"] == first["id"] and r.json()["pinned"] is True
    assert panel.following.id == first["id"] and strangers.following.id == stranger["id"]
    assert set(r.json()["shown"]) == {first["id"], second["id"]}  # nothing of the stranger's session
    r = c.post("/api/viser/follow", json={"session": stranger["id"]}, headers=mine)
    assert r.status_code == 403 and strangers.following.id == stranger["id"]
    r = c.post("/api/viser/follow", json={"session": None}, headers={"X-Session-Token": first["token"]})
    assert r.status_code == 200 and strangers.pinned is False and panel.following.id == second["id"]
    assert c.post("/api/viser/follow", json={"session": None}, headers={"X-Session-Token": "x"}).status_code == 403
    assert c.post("/api/viser/follow", json={"session": 3}, headers=mine).status_code == 422
    page = c.get("/").text
    assert 'id="viser-frame"' in page and "/api/viser/ticket" in c.get("/static/app.js").text


def test_with_no_session_the_scene_is_empty(c):
    s = new_session(c)
    view = panel_of(c, s)
    view.follow(None)
    view.refresh()
    assert view._objects
    c.delete(f"/api/sessions/{s['id']}")
    view._sync_sessions()
    view.refresh()
    assert view.following is None and view._objects == [] and "No session" in view.status.content
    assert "No session" in view_of(c).open_panel().status.content  # a client that presented no ticket


def test_the_updater_thread_draws_each_step_without_blocking_the_session():
    """A view that draws without a browser keeps up with a session playing at full speed."""
    from app.agent import load_agents

    settings = dataclasses.replace(SETTINGS, viser_max_hz=60.0)
    agent = next(iter(load_agents(settings).values()))
    manager = SessionManager(agent, settings)
    view = ViserView(manager, settings, only_when_watched=False)
    try:
        session = manager.create(seed=7)
        panel = view.open_panel([session.id])
        session.control("play", speed=settings.max_steps_per_second)
        deadline = time.monotonic() + 20
        while (panel._drawn is None or panel._drawn[1] < 5) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert panel._drawn is not None and panel._drawn[0] == session.id and panel._drawn[1] >= 5
        session.control("pause")
        assert session.wait_idle()
    finally:
        view.close()
        manager.shutdown()
    assert port_is_free(view.port)


def test_viser_s_port_is_freed_on_shutdown():
    with TestClient(create_app(SETTINGS)) as c:
        view = c.app.state.viser
        port = view.port
        new_session(c)
        assert not port_is_free(port)
    assert port_is_free(port)
    assert not view._thread.is_alive() and view.panels() == []


def test_viser_off_by_default_and_the_api_says_how_to_turn_it_on():
    assert ServerSettings().viser is False
    with TestClient(create_app(dataclasses.replace(SETTINGS, viser=False))) as c:
        assert c.app.state.viser is None
        body = c.get("/api/viser").json()
        assert body["enabled"] is False and "--no-viser" in body["hint"]
        assert c.post("/api/viser/ticket").status_code == 409
        assert c.post("/api/viser/follow", json={"session": None}).status_code == 409


@pytest.mark.parametrize("bad", [{"viser_port": -1}, {"viser_port": 70000}, {"viser_max_hz": 0}])
def test_bad_viser_settings_are_refused(bad):
    with pytest.raises(ValueError, match="viser"):
        ServerSettings(**bad)


def test_viser_starts_quietly_and_a_bare_connect_logs_one_line(c, capsys, caplog):
    """viser's start-up box (its internal port, which no browser uses) stays off the console, and a TCP connect that
    is no WebSocket handshake leaves one info line, not a traceback."""
    import logging

    view = ViserView(view_of(c).manager, dataclasses.replace(SETTINGS, viser_port=0))
    try:
        assert "Websocket" not in capsys.readouterr().out
        with caplog.at_level(logging.INFO, logger="websockets.server"):
            socket.create_connection(("127.0.0.1", view.port)).close()
            deadline = time.monotonic() + 5
            while not caplog.records and time.monotonic() < deadline:
                time.sleep(0.05)
        assert caplog.records, "websockets said nothing of the failed handshake"
        assert all(r.exc_info is None and "not a WebSocket handshake" in r.getMessage() for r in caplog.records)
    finally:
        view.close()


def test_a_person_drives_the_shown_session_from_the_panel(c):
    s = new_session(c, seed=4)
    view = panel_of(c, s)
    view.follow(s["id"])
    view._on_act("MOVE_FORWARD")  # the agent drives: refused, saying what to do
    assert "I drive" in view.status.content and c.get(f"/api/sessions/{s['id']}").json()["step"] == 0
    view.drive.value = True  # ticking the box (assigning a GUI value runs its callback)
    assert c.get(f"/api/sessions/{s['id']}").json()["driver"] == "human"
    for group, label in (("Look", "Left"), ("Move", "Forward")):
        view._on_act(DRIVE_BUTTONS[group][label])
        view.following.wait_idle()
    steps = c.get(f"/api/sessions/{s['id']}/steps").json()["steps"]
    assert [(k["action"], k["driver"]) for k in steps[1:]] == [("LOOK_LEFT", "human"), ("MOVE_FORWARD", "human")]
    view.drive.value = False  # back to the agent: the episode goes on from step 2
    status = c.get(f"/api/sessions/{s['id']}").json()
    assert status["driver"] == "agent" and status["step"] == 2
    stranger = new_session(c, seed=5)
    c.post(f"/api/sessions/{stranger['id']}/control", json={"driver": "human"})
    view.follow(s["id"])
    with pytest.raises(KeyError):  # a session it was not granted cannot be shown, so not driven either
        view.follow(stranger["id"])
    view._on_act("MOVE_FORWARD")  # acts on the shown (granted) session only
    view.following.wait_idle()
    assert c.get(f"/api/sessions/{stranger['id']}").json()["step"] == 0


def test_the_panel_draws_the_imagination_strip_on_a_button_and_says_when_an_agent_has_none(c):
    listed = {a["name"]: a for a in c.get("/api/agents").json()["agents"]}
    dreamer = next(name for name, a in listed.items() if a["imagination"])  # the shipped SimCore agent
    plain = next(name for name, a in listed.items() if not a["imagination"])  # e.g. the shipped LSTM agent
    s = new_session(c, agent=dreamer, seed=3)
    for _ in range(2):
        c.post(f"/api/sessions/{s['id']}/control", json={"action": "step"})
    view = panel_of(c, s)
    view.follow(s["id"])
    assert not view.imagination_image.visible and view.imagination_note.content == IMAGINE_HINT
    assert not view.imagine_button.disabled
    for press in view.imagine_button._impl.update_cb:  # what a click on "Imagine" runs (viser's thread pool)
        press(None)
    route = c.get(f"/api/sessions/{s['id']}/imagination.png")  # the page's picture at its defaults: a full turn
    assert route.status_code == 200
    drawn = np.asarray(Image.open(io.BytesIO(route.content)).convert("RGB"))
    assert view.imagination_image.visible and view.imagination_image.format == "png"  # lossless, as the route's
    np.testing.assert_array_equal(view.imagination_image.image, drawn)
    note = view.imagination_note.content
    assert note.startswith("From step 2 of episode") and "another room" in note
    c.post(f"/api/sessions/{s['id']}/control", json={"action": "step"})
    assert view.imagine() == c.get(f"/api/sessions/{s['id']}/imagination.png").content  # from the new step
    assert "From step 3" in view.imagination_note.content
    other = new_session(c, agent=plain)
    view.grant([other["id"]])
    view.follow(other["id"])  # another agent: the strip goes, and the panel says why there is none
    assert not view.imagination_image.visible and view.imagine_button.disabled
    assert "no generative model" in view.imagination_note.content and plain in view.imagination_note.content
    assert view.imagine() is None and "no generative model" in view.imagination_note.content

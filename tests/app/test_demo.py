"""The inspector as a demo (issue 18) through TestClient, on the default server's agent (the shipped checkpoint).

Rolling episodes, the camera at display resolution, room-aware questions, the accuracy read from the
checkpoint's evaluation, what the probe knows of each object, names instead of paths, and the viser view
relayed through the app's port.  The main agent is the one ``python -m app`` serves; compare mode gets one
untrained agent only, so the module starts quickly.
"""

from __future__ import annotations

import io
import itertools
import json
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.accuracy import EVAL_FILE
from app.main import create_app
from app.settings import ServerSettings, default_checkpoint
from app.suggestions import no_answer_reason, parse_question, room_suggestions
from env.questions.config import QuestionConfig
from env.questions.templates import LEVELS
from env.scene import ObjectSpec
from tests.app.client import AppClient, new_session

CHECKPOINT = default_checkpoint()
assert CHECKPOINT is not None, "the shipped checkpoint is committed under checkpoints/: a checkout without it is broken"


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    return ServerSettings(
        checkpoint=CHECKPOINT,
        compare=("lstm",),
        max_sessions=3,
        start_playing=False,
        seed=0,
        idle_timeout_seconds=60,
        max_steps_per_second=1000,
        auto_next_pause_seconds=0.2,
    )


def _session(c, **body) -> str:
    return new_session(c, **body)[0]


def _wait(predicate, what: str, deadline_seconds: float = 60.0):
    """Poll ``predicate`` until it returns something truthy (a bounded wait for the session thread, not a timing)."""
    deadline = time.monotonic() + deadline_seconds
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"gave up waiting for {what}")


# ---------------------------------------------------------------------- honest accuracy, names
def test_agents_carry_the_accuracy_their_evaluation_measured(c):
    agents = {a["name"]: a for a in c.get("/api/agents").json()["agents"]}
    main = agents[Path(CHECKPOINT).name]
    report = json.loads((Path(CHECKPOINT) / EVAL_FILE).read_text())
    assert main["probe_accuracy"] == {k: report[k]["accuracy"] for k in (*LEVELS, "overall")}
    assert set(main["question_only"]) == {*LEVELS, "overall"}
    assert main["question_only"]["color"] == pytest.approx(0.1) and main["question_only"]["existence_shape"] == 0.5
    assert main["accuracy_source"].startswith(EVAL_FILE) and main["accuracy_n"]["color"] == report["color"]["n"]
    untrained = agents["lstm"]
    assert untrained["probe_accuracy"] is None and untrained["accuracy_source"] is None  # the page: "not measured"
    assert set(untrained["question_only"]) == {*LEVELS, "overall"}


def test_replies_name_agents_and_never_show_a_path(c):
    body = c.get("/api/health").text + c.get("/api/agents").text
    assert str(Path(CHECKPOINT).parent) not in body and "checkpoints/" not in body
    assert c.get("/api/health").json()["agent"]["source"] == f"checkpoint {Path(CHECKPOINT).name}"


# ---------------------------------------------------------------------- rolling episodes
def test_an_episode_rolls_on_to_a_new_room_by_itself(c):
    sid = _session(c, seed=3)
    c.post(f"/api/sessions/{sid}/control", json={"action": "play", "speed": 1000})
    done = _wait(lambda: (s := c.get(f"/api/sessions/{sid}").json())["done"] and s, "the episode's end")
    assert done["auto_next"] is True and done["episode"] == 0
    rolled = _wait(lambda: (s := c.get(f"/api/sessions/{sid}").json())["episode"] >= 1 and s, "the next room")
    assert rolled["seed"] != 3  # a new room, not a restart of the same one


def test_auto_next_is_a_setting_of_the_sessions_controls(c):
    sid = _session(c, seed=4)
    off = c.post(f"/api/sessions/{sid}/control", json={"auto_next": False})
    assert off.status_code == 200 and off.json()["auto_next"] is False and off.json()["playing"] is False
    c.post(f"/api/sessions/{sid}/control", json={"action": "play", "speed": 1000})
    done = _wait(lambda: (s := c.get(f"/api/sessions/{sid}").json())["done"] and s, "the episode's end")
    assert done["next_episode_in"] is None and done["episode"] == 0  # it waits for Restart or New room
    assert c.post(f"/api/sessions/{sid}/control", json={"auto_next": "yes"}).status_code == 422


# ---------------------------------------------------------------------- a view people can see
def test_ego_hd_is_the_camera_at_display_resolution(c, settings):
    sid = _session(c, seed=5)
    r = c.get(f"/api/sessions/{sid}/frames/ego_hd.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    width, height = Image.open(io.BytesIO(r.content)).size
    assert width == settings.hd_width >= 320 and height == width * 36 // 48
    assert c.get(f"/api/sessions/{sid}/frames/ego_hd.jpg", headers={"X-Session-Token": "nope"}).status_code == 403


def test_the_stream_carries_the_hd_camera_and_knowledge_to_clients_that_ask(c):
    sid = _session(c, seed=6)
    with c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.send_text(json.dumps({"hd": True, "knowledge": True}))
        c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
        tags, update = set(), None
        while update is None or 3 not in tags or update.get("knowledge") is None:
            message = ws.receive()
            if message.get("bytes"):
                tags.add(message["bytes"][0])
            elif message.get("text"):
                update = json.loads(message["text"])
        assert {1, 2, 3} <= tags  # the agent's input, the map and the camera at display resolution
        assert len(update["knowledge"]["objects"]) == len(c.app.state.manager.get(sid).snapshot().objects)


def test_a_paused_session_sends_the_hd_camera_of_the_step_it_shows(c):
    """The page of a session started paused showed no camera until its first step: the HD render came as the same
    snapshot version, which the stream took for one it had sent."""
    sid = _session(c, seed=12)
    session = c.app.state.manager.get(sid)
    with c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.send_text(json.dumps({"hd": True}))
        _wait(lambda: session.snapshot().ego_hd_jpeg is not None, "the HD render of step 0")
        ws.send_text(json.dumps({"question": "How many purple objects are there?"}))  # an update after it
        tags = set()
        while True:
            message = ws.receive()
            if message.get("bytes"):
                tags.add(message["bytes"][0])
            elif message.get("text") and json.loads(message["text"]).get("question"):
                break
        assert 3 in tags and session.snapshot().step == 0  # the camera at display resolution, no step taken


# ---------------------------------------------------------------------- questions from the room at hand
def test_suggestions_are_questions_this_room_answers(c):
    sid = _session(c, seed=7)
    s = c.get(f"/api/sessions/{sid}/suggestions").json()
    assert len(s["questions"]) >= 5 and len(set(s["levels"])) >= 4
    for question, level in zip(s["questions"], s["levels"], strict=True):
        r = c.post(f"/api/sessions/{sid}/answer", json={"question": question}).json()
        assert r["ground_truth"] is not None and r["no_answer"] is None and r["level"] == level, question


def test_ball_is_refused_with_close_vocabulary(c):
    sid = _session(c)
    r = c.post(f"/api/sessions/{sid}/answer", json={"question": "What color is the ball?"})
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert detail["unknown_words"] == ["ball"]
    assert {"basketball", "football", "tennisball"} <= set(detail["suggestions"]["ball"])


def test_a_question_about_an_absent_object_says_so(c):
    sid = _session(c, seed=8)
    present = {o.shape for o in c.app.state.manager.get(sid).snapshot().objects}
    absent = next(s for s in ("rubber duck", "chair", "bed", "wardrobe") if s not in present)
    r = c.post(f"/api/sessions/{sid}/answer", json={"question": f"What is the color of the {absent}?"}).json()
    assert r["ground_truth"] is None and f"there is no {absent} in this room" in r["no_answer"]
    assert len(r["answers"]) == 5 and r["level"] == "color"  # the probe still answers; the page says why not


def _room(*specs: tuple[str, str, float, float]) -> list[ObjectSpec]:
    return [ObjectSpec(shape=s, color=c, size="small", position=(x, y), yaw=0.0, radius=0.3) for s, c, x, y in specs]


def test_no_answer_reasons_say_what_the_room_lacks():
    qcfg = QuestionConfig()
    room = _room(("chair", "red", 1.0, 1.0), ("chair", "blue", 3.0, 3.0), ("bed", "red", 1.0, 3.0))
    assert no_answer_reason("What is the color of the bed?", room, qcfg) is None
    assert "there are 2 chairs" in no_answer_reason("What is the color of the chair?", room, qcfg)
    assert "there is no green object" in no_answer_reason("What shape is the green object?", room, qcfg)
    assert "not one of the nine question templates" in no_answer_reason("Where is the bed?", room, qcfg)
    assert parse_question("what is the COLOR of the rubber duck") == ("color", ("rubber duck",))
    levels = {q.level for q in room_suggestions(room, qcfg, seed=1)}
    assert {"color", "existence_shape", "count_color"} <= levels


def test_every_template_question_gets_a_reason_exactly_when_the_room_has_no_answer():
    from env.config import preset
    from env.questions.generate import match_question
    from env.questions.templates import question_slots, render
    from env.scene import sample_scene

    env_cfg = preset("cpu10_small")
    qcfg = QuestionConfig.for_env(env_cfg)
    rng = np.random.default_rng(0)
    texts = [render(lv, slots) for lv in LEVELS for slots in itertools.islice(question_slots(lv, qcfg.shape_kinds), 12)]
    for _ in range(4):
        objects = sample_scene(rng, env_cfg).objects
        for text in texts:
            reason = no_answer_reason(text, objects, qcfg)
            assert (reason is None) == (match_question(text, objects, qcfg) is not None), text
            assert reason is None or reason[0].islower()  # a clause the page puts after "No answer in this room:"


# ---------------------------------------------------------------------- what the agent knows, on the map
def test_knowledge_lists_every_object_with_the_probes_probabilities(c):
    sid = _session(c, seed=9)
    for _ in range(5):
        c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
    k = c.get(f"/api/sessions/{sid}/knowledge").json()
    session = c.app.state.manager.get(sid)
    snap = session.snapshot()
    assert k["step"] == snap.step == 5 and len(k["objects"]) == len(snap.objects)
    agent = session.agent
    for o in k["objects"]:
        assert isinstance(o["seen"], bool) and o["seen"] == (o["pixels"] >= k["seen_pixels"])
        assert 0 <= o["map"][0] <= 1 and 0 <= o["map"][1] <= 1
        unique_shape = sum(x.shape == o["shape"] for x in snap.objects) == 1
        assert (o["p_color"] is not None) == unique_shape
        if unique_shape:  # the probability of the right colour, as the probe's own distribution gives it
            ids = agent.vocab.encode(f"What is the color of the {o['shape']}?")
            probs = agent.answer_probabilities(snap.state, ids[None], probe=session.probe)[0]
            assert o["p_color"] == pytest.approx(float(probs[agent.vocab.answers.index(o["color"])]), abs=1e-4)
        for p in (o["p_color"], o["p_shape"]):
            assert p is None or 0.0 <= p <= 1.0


def test_seen_pixels_only_grow_and_are_tracked_once_knowledge_is_asked_for(c):
    sid = _session(c, seed=10)
    session = c.app.state.manager.get(sid)
    c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
    assert not session.snapshot().best_pixels.any()  # nobody asked: no segmentation render per step
    assert c.get(f"/api/sessions/{sid}/knowledge").json()["seen_from"] == 1  # tracked from the step it was asked at
    c.post(f"/api/sessions/{sid}/control", json={"action": "restart"})
    best = []
    for _ in range(25):
        c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
        best.append(session.snapshot().best_pixels.copy())
    assert all(np.all(later >= earlier) for earlier, later in zip(best, best[1:], strict=False)) and best[-1].any()
    assert c.get(f"/api/sessions/{sid}/knowledge").json()["seen_from"] == 0  # the whole of the new episode


# ---------------------------------------------------------------------- one port: the viser view relayed
def test_the_viser_view_is_relayed_through_the_apps_port(settings):
    from dataclasses import replace

    with AppClient(create_app(replace(settings, viser=True, viser_port=0))) as c:
        sid = c.post("/api/sessions", json={}).json()["id"]
        headers = {"X-Session-Token": c.tokens[sid]}
        v = c.get("/api/viser", headers=headers).json()
        assert v["url"] == "/viser/" and v["direct_url"].startswith("http://127.0.0.1:")
        page = c.get(c.post("/api/viser/ticket", headers=headers).json()["url"])  # as the page embeds it
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert b"<html" in page.content[:2000].lower()
        import viser

        subprotocol = f"viser-v{viser.__version__}"
        ticket = c.post("/api/viser/ticket", headers=headers).json()["ticket"]
        with c.websocket_connect(f"/viser?ticket={ticket}", subprotocols=[subprotocol]) as ws:
            assert ws.accepted_subprotocol == subprotocol
            assert isinstance(ws.receive_bytes(), bytes)  # viser's first messages: the scene and the panel


# ---------------------------------------------------------------------- a post-hoc probe beside the checkpoint
def test_a_post_hoc_probe_saved_beside_a_checkpoint_is_served_with_its_own_figures(tmp_path):
    import shutil

    import torch

    from agents.probe import QAProbe
    from agents.probing.saved_probe import save_probe
    from app.agent import checkpoint_agent
    from app.sessions import SessionManager

    folder = tmp_path / "lstm_distinct"
    shutil.copytree(Path(CHECKPOINT).parent / "lstm_cpu_distinct", folder, ignore=shutil.ignore_patterns("posthoc"))
    online = checkpoint_agent(folder)
    assert online.probe_kinds == ("online",)
    torch.manual_seed(1)
    report = {"color": {"accuracy": 0.25, "n": 40, "ceiling": 0.1}, "overall": {"accuracy": 0.3, "n": 40}}
    save_probe(folder / "posthoc", QAProbe(online.probe.cfg), {**report, "test_episodes": 30})
    agent = checkpoint_agent(folder)
    info = agent.describe()
    assert info["probes"] == ["online", "posthoc"]
    assert info["posthoc"]["probe_accuracy"] == {"color": 0.25, "overall": 0.3}
    assert info["posthoc"]["question_only"]["color"] == 0.1 and "30 test rooms" in info["posthoc"]["source"]
    manager = SessionManager(agent, ServerSettings(start_playing=False, seed=0))
    try:
        session = manager.create(seed=2)
        assert session.status()["probe"] == "posthoc"  # the post-hoc probe answers where there is one
        ids = agent.vocab.encode("What is the color of the chair?")
        by_posthoc = session.answer(ids)
        session.control(None, probe="online")
        assert session.status()["probe"] == "online" and session.answer(ids) != by_posthoc  # other weights answer
    finally:
        manager.shutdown()
    manager = SessionManager(online, ServerSettings(start_playing=False, seed=0))
    try:
        session = manager.create(seed=2)
        assert session.status()["probe"] == "online"  # no post-hoc probe: the online one answers
        with pytest.raises(ValueError, match="no 'posthoc' probe"):
            session.control(None, probe="posthoc")
    finally:
        manager.shutdown()

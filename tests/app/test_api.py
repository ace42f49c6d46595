"""The web app's routes and WebSocket through FastAPI's TestClient (issue 5, "Tests"): tiny settings, cpu room."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agents.config import preset as train_preset  # noqa: E402
from app.main import create_app  # noqa: E402
from env.config import preset as env_preset  # noqa: E402
from env.shapes import SHAPES  # noqa: E402
from tests.app.client import AppClient as TestClient  # sends each session's token, as the page does

JPEG = b"\xff\xd8"


def new_session(c, **body) -> dict:
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def session_ids(c) -> set[str]:
    return {s["id"] for s in c.get("/api/sessions").json()["sessions"]}


def test_health_says_untrained(c):
    body = c.get("/api/health").json()
    assert body["status"] == "ok" and body["agent"]["untrained"] is True and body["agent"]["kind"] == "lstm"
    assert body["max_sessions"] == 2


def test_page_and_static_files_are_served(c):
    page = c.get("/")
    assert page.status_code == 200 and "untrained-banner" in page.text
    for name in ("app.js", "style.css"):
        assert c.get(f"/static/{name}").status_code == 200
    assert "/api/sessions/{session_id}/answer" in c.get("/openapi.json").json()["paths"]


def test_vocabulary_lists_words_and_examples(c):
    v = c.get("/api/vocabulary").json()
    assert {"what", "color", "chair", "near"} <= set(v["words"]) and "rubber duck" in v["answers"]
    assert set(v["examples"]) == set(v["levels"]) and v["max_question_chars"] == 200
    # The untrained agent plays the cpu training preset's room, ten shapes: shapes and examples are those.
    assert v["shapes"] == list(env_preset(train_preset("cpu").env_preset).shape_kinds) and len(v["shapes"]) == 10
    named = {s for examples in v["examples"].values() for q in examples for s in SHAPES if f" {s}" in q.lower()}
    assert named and named <= set(v["shapes"])


def test_create_list_read_delete(c):
    s = new_session(c, seed=5, level="color")
    assert s["seed"] == 5 and s["level"] == "color" and s["step"] == 0 and s["untrained"] is True
    assert s["suggested_question"].startswith("What is the color of")
    assert session_ids(c) == {s["id"]}
    assert c.get(f"/api/sessions/{s['id']}").json()["id"] == s["id"]
    assert c.delete(f"/api/sessions/{s['id']}").status_code == 204
    assert session_ids(c) == set()
    assert c.get(f"/api/sessions/{s['id']}").status_code == 404
    assert c.delete(f"/api/sessions/{s['id']}").status_code == 404


@pytest.mark.parametrize("body", [{"level": "colour"}, {"seed": -1}, {"seed": "x"}])
def test_create_rejects_bad_input(c, body):
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 422, r.text


def test_busy_past_the_limit_and_delete_frees_a_slot(c):
    first, _ = new_session(c), new_session(c)
    r = c.post("/api/sessions", json={})
    assert r.status_code == 503 and "busy" in r.json()["detail"]
    c.delete(f"/api/sessions/{first['id']}")
    new_session(c)


def test_controls(c):
    s = new_session(c, seed=7)
    url = f"/api/sessions/{s['id']}/control"
    assert c.post(url, json={"action": "step"}).json()["step"] == 1
    assert c.post(url, json={"action": "step"}).json()["step"] == 2
    restarted = c.post(url, json={"action": "restart"}).json()
    assert restarted["step"] == 0 and restarted["seed"] == 7 and restarted["episode"] == 1
    assert c.post(url, json={"action": "new_room"}).json()["seed"] != 7
    c.post(url, json={"action": "play", "speed": 120})
    deadline = time.monotonic() + 10
    while c.get(f"/api/sessions/{s['id']}").json()["step"] < 3 and time.monotonic() < deadline:
        time.sleep(0.02)
    paused = c.post(url, json={"action": "pause"}).json()
    assert paused["step"] >= 3 and paused["playing"] is False and paused["speed"] == 120
    for bad in ({"action": "jump"}, {"action": "play", "speed": 0}, {"action": "play", "speed": 1e6}):
        assert c.post(url, json=bad).status_code == 422
    assert c.post("/api/sessions/nope/control", json={"action": "play"}).status_code == 404


def test_frames_are_jpeg(c):
    s = new_session(c)
    for view in ("ego", "map"):
        r = c.get(f"/api/sessions/{s['id']}/frames/{view}.jpg")
        assert r.status_code == 200 and r.content[:2] == JPEG
    assert c.get(f"/api/sessions/{s['id']}/frames/side.jpg").status_code == 404


def test_answer_gives_five_answers_and_the_ground_truth(c):
    s = new_session(c, seed=3, level="color")
    r = c.post(f"/api/sessions/{s['id']}/answer", json={"question": s["suggested_question"]})
    assert r.status_code == 200, r.text
    body = r.json()
    probs = [a["probability"] for a in body["answers"]]
    assert len(probs) == 5 and probs == sorted(probs, reverse=True) and 0 < sum(probs) <= 1 + 1e-6
    assert body["ground_truth"] is not None and body["untrained"] is True
    other = c.post(f"/api/sessions/{s['id']}/answer", json={"question": "what is the color of the"}).json()
    assert other["ground_truth"] is None and len(other["answers"]) == 5


@pytest.mark.parametrize(
    ("question", "expect"),
    [
        ("", "empty"),
        ("   ", "empty"),
        ("what " * 41, "at most 200"),
        ("what is the colr of the chiar?", "colr"),
        ("what is <script>", "less-than sign"),
        ("what is\x00 the color", "control character"),
        ("what colour is the café", "latin small letter e with acute"),
        ("what is the color of the chair near the bed near the car near the chair near", "at most 15"),
    ],
)
def test_bad_questions_get_a_422_a_person_can_act_on(c, question, expect):
    s = new_session(c)
    r = c.post(f"/api/sessions/{s['id']}/answer", json={"question": question})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert expect in detail["message"].lower()
    if expect == "colr":
        assert detail["unknown_words"] == ["colr", "chiar"] and "chair" in detail["suggestions"]["chiar"]


@pytest.mark.parametrize("body", [{}, {"question": 3}, {"question": None}])
def test_malformed_answer_bodies_get_a_422(c, body):
    s = new_session(c)
    assert c.post(f"/api/sessions/{s['id']}/answer", json=body).status_code == 422


def read_until(ws, wanted, limit: int = 20) -> list:
    """Messages until ``wanted(message)`` holds, at most ``limit`` of them."""
    seen = []
    for _ in range(limit):
        m = ws.receive()
        seen.append(m.get("bytes") if m.get("bytes") is not None else json.loads(m["text"]))
        if wanted(seen[-1]):
            return seen
    raise AssertionError(f"not found in {len(seen)} messages")


def wait_closed(c, session_id: str) -> bool:
    deadline = time.monotonic() + 5
    while session_id in session_ids(c) and time.monotonic() < deadline:
        time.sleep(0.02)
    return session_id not in session_ids(c)


def test_stream_sends_frames_and_live_answers_and_the_session_outlives_it(c):
    s = new_session(c, seed=3, level="color")
    with c.websocket_connect(f"/api/sessions/{s['id']}/stream") as ws:
        first = read_until(ws, lambda m: isinstance(m, dict))
        frames = [m for m in first if isinstance(m, bytes)]
        assert frames[0][:1] == b"\x01" and frames[0][1:3] == JPEG and frames[1][:1] == b"\x02"
        assert first[-1]["type"] == "update" and first[-1]["answers"] is None
        ws.send_text(json.dumps({"question": s["suggested_question"]}))
        update = read_until(ws, lambda m: isinstance(m, dict) and m["answers"])[-1]
        assert len(update["answers"]) == 5 and update["ground_truth"] is not None and update["untrained"]
        ws.send_text(json.dumps({"question": "what is the colr"}))
        refused = read_until(ws, lambda m: isinstance(m, dict) and m["question_error"])[-1]
        assert refused["question_error"]["unknown_words"] == ["colr"] and refused["answers"] is None
        c.post(f"/api/sessions/{s['id']}/control", json={"action": "step"})
        stepped = read_until(ws, lambda m: isinstance(m, dict) and m["step"] == 1)
        assert any(isinstance(m, bytes) and m[:1] == b"\x01" for m in stepped)
    assert c.get(f"/api/sessions/{s['id']}").status_code == 200  # the stream left; the session lives until deleted
    assert c.delete(f"/api/sessions/{s['id']}").status_code == 204
    assert wait_closed(c, s["id"])


def test_stream_of_an_unknown_session_is_refused(c):
    with c.websocket_connect("/api/sessions/nope/stream") as ws:  # accepted, then closed with the reason
        message = ws.receive()
    assert message["type"] == "websocket.close" and message["code"] == 4404


def test_idle_sessions_are_reaped(c, settings):
    s = new_session(c)
    manager = c.app.state.manager
    assert manager.reap_idle() == []
    assert manager.reap_idle(now=time.monotonic() + settings.idle_timeout_seconds + 1) == [s["id"]]
    assert session_ids(c) == set()


def test_shutdown_joins_every_session_thread(settings):
    with TestClient(create_app(settings)) as c:
        new_session(c)
        c.post(f"/api/sessions/{new_session(c)['id']}/control", json={"action": "play"})
    assert not [t for t in threading.enumerate() if t.name.startswith("session-")]


def test_command_line_serves_the_shipped_checkpoint_unless_told_otherwise(monkeypatch, tmp_path) -> None:
    import app.__main__ as cli
    import app.settings

    shipped = tmp_path / "simcore_cpu"
    monkeypatch.setattr(app.settings, "DEFAULT_CHECKPOINT", shipped)
    assert cli.parse_args([]).checkpoint is None  # nothing shipped: an untrained agent
    shipped.mkdir()
    (shipped / "model.safetensors").write_bytes(b"")
    assert cli.parse_args([]).checkpoint == str(shipped)
    assert cli.parse_args(["--untrained"]).checkpoint is None
    assert cli.parse_args(["--checkpoint", "elsewhere"]).checkpoint == "elsewhere"
    with pytest.raises(SystemExit):
        cli.parse_args(["--untrained", "--checkpoint", "elsewhere"])


def test_agents_carry_each_probes_temperature_and_calibration(c):
    body = c.get("/api/agents").json()
    for agent in body["agents"]:
        assert {"temperature", "temperatures", "calibration", "calibration_source"} <= set(agent)
        if agent["untrained"]:  # no temperature fitted, no calibration measured
            assert agent["temperature"] == 1.0 and agent["temperatures"] == {} and agent["calibration"] is None


def test_the_apps_probabilities_are_the_probes_divided_by_its_temperature():
    """The bars are softmax(answer logits / T): a fitted temperature changes them by exactly T and nothing else."""
    import torch

    from agents.probing.temperature import Temperatures
    from app.agent import untrained_agent

    agent = untrained_agent("lstm", "cpu", seed=0)
    torch.manual_seed(0)
    state = agent.model.initial_state(1)
    state = type(state)(torch.randn_like(state.h), torch.randn_like(state.c))
    ids = agent.vocab.encode("What is the color of the chair?").reshape(1, -1)
    plain = agent.answer_probabilities(state, ids)
    answer_ids = [agent.vocab.entries.index(a) for a in agent.vocab.answers]
    with torch.inference_mode():
        logits = agent.probe((state.h, state.c), torch.as_tensor(ids))[:, answer_ids]
    assert torch.allclose(plain, logits.softmax(-1), atol=1e-6)
    agent.temperatures = Temperatures(2.5)
    assert torch.allclose(agent.answer_probabilities(state, ids), (logits / 2.5).softmax(-1), atol=1e-6)
    assert agent.answer_probabilities(state, ids).argmax() == plain.argmax()  # the same top answer, less sure
    # one temperature per level: a colour question at the colour level's, any other at the pooled one
    agent.temperatures = Temperatures(1.5, {"color": 4.0})
    both = np.stack([ids[0], agent.vocab.encode("What is the shape of the red object?")])
    with torch.inference_mode():
        logits = agent.probe((state.h.expand(-1, 2, -1), state.c.expand(-1, 2, -1)), torch.as_tensor(both))
    expected = logits[:, answer_ids] / torch.tensor([[4.0], [1.5]])
    assert torch.allclose(agent.answer_probabilities(state, both), expected.softmax(-1), atol=1e-6)
    assert agent.describe()["temperatures"] == {"color": 4.0} and agent.describe()["temperature"] == 1.5
    with pytest.raises(ValueError, match="no posthoc probe"):
        agent.answer_probabilities(state, ids, "posthoc")


def test_agents_serve_a_calibrated_checkpoints_temperatures_and_reliability_bins(tmp_path):
    """A checkpoint calibrated by agents.probe calibrate: /api/agents carries each probe's T and, per level, the ECE
    and reliability bins before and after, as the calibration's check measured them."""
    import shutil

    from agents.probe import QAProbe
    from agents.probing.saved_probe import save_probe
    from agents.probing.temperature import write_online_temperature, write_posthoc_temperature
    from app.settings import ServerSettings, default_checkpoint

    folder = tmp_path / "lstm_calibrated"
    ignore = shutil.ignore_patterns("posthoc", "calibration.json", "eval.json")
    shutil.copytree(Path(default_checkpoint()).parent / "lstm_cpu_distinct", folder, ignore=ignore)
    bins = [{"confidence": 0.9, "accuracy": 0.3, "n": 5}, {"confidence": 0.35, "accuracy": 0.3, "n": 5}]
    level = {"temperature": 2.0, "before": {"ece": 0.3, "reliability": bins, "n": 10}}
    level["after"] = {"ece": 0.03, "reliability": bins, "n": 10}
    write_online_temperature(folder, 2.0, {"check": {"episodes_per_level": 10, "color": level, "overall": level}})
    probe = save_probe(folder / "posthoc", QAProbe(train_preset("cpu").probe), {"color": {"accuracy": 0.5, "n": 4}})
    write_posthoc_temperature(probe, 3.0, {})
    settings = ServerSettings(checkpoint=folder, compare=("lstm",), max_sessions=1, start_playing=False, seed=0)
    with TestClient(create_app(settings)) as c:
        body = c.get("/api/agents").json()
    served = next(a for a in body["agents"] if a["name"] == "lstm_calibrated")
    assert served["temperature"] == 2.0 and served["calibration"]["color"]["after"] == level["after"]
    assert served["calibration"]["overall"]["before"]["reliability"] == bins
    assert served["calibration_source"].startswith("calibration.json (agents.probe calibrate: 10 check rooms")
    assert served["posthoc"]["temperature"] == 3.0 and served["posthoc"]["calibration"] is None

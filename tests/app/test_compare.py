"""Compare mode, the agents registry, trained probes and the top-answer timeline (issue 5), through TestClient."""

from __future__ import annotations

import json
import os

import pytest
import torch

from agents.auxiliary import ProbeAuxLoss
from agents.checkpoint import CheckpointError, TrainingCounters, save_checkpoint
from agents.config import preset
from agents.nets import make_agent
from app.__main__ import serve
from app.agent import checkpoint_agent, load_agents
from app.settings import ServerSettings
from env.config import preset as env_preset

SETTINGS = ServerSettings(
    max_sessions=3, start_playing=False, seed=0, display_scale=1, compare=("cpca", "simcore"), idle_timeout_seconds=60
)


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    return SETTINGS


def compare(c, *agents: str, **body) -> dict:
    r = c.post("/api/compare", json={"agents": list(agents), **body})
    assert r.status_code == 201, r.text
    return r.json()


def test_agents_lists_the_main_agent_first_then_the_compare_agents(c):
    body = c.get("/api/agents").json()
    assert [a["name"] for a in body["agents"]] == ["lstm", "cpca", "simcore"] and body["default"] == "lstm"
    assert all(a["untrained"] and not a["probe_trained"] for a in body["agents"])
    assert body["compare_sizes"] == [2, 3]
    # One room for all three (the page's bare ?compare groups agents by it), of the cpu training preset's shapes.
    assert len({a["room"] for a in body["agents"]}) == 1 and {a["shapes"] for a in body["agents"]} == {10}


def test_room_ids_tell_rooms_apart():
    from app.agent import room_id

    assert room_id(env_preset("cpu10")) == room_id(env_preset("cpu10")) != room_id(env_preset("cpu"))
    assert room_id(env_preset("cpu")) != room_id(env_preset("cpu", episode_steps=50))


def test_a_session_runs_the_agent_it_names(c):
    r = c.post("/api/sessions", json={"agent": "simcore", "seed": 4})
    assert r.status_code == 201 and r.json()["agent"] == "simcore" and r.json()["group"] is None
    assert c.post("/api/sessions", json={}).json()["agent"] == "lstm"
    bad = c.post("/api/sessions", json={"agent": "../checkpoints"})
    assert bad.status_code == 422 and "choose one of lstm, cpca, simcore" in bad.json()["detail"]


def test_compare_group_shares_the_room_and_answers_for_each_agent(c):
    group = compare(c, "lstm", "cpca", "simcore", seed=5, level="color")
    sessions = group["sessions"]
    assert [s["agent"] for s in sessions] == ["lstm", "cpca", "simcore"]
    assert {s["group"] for s in sessions} == {group["group"]} and group["seed"] == 5 and group["level"] == "color"
    assert len({s["suggested_question"] for s in sessions}) == 1
    manager = c.app.state.manager
    rooms = [manager.get(s["id"]).snapshot().objects for s in sessions]
    assert rooms[0] == rooms[1] == rooms[2] and len(rooms[0]) >= 2
    question = sessions[0]["suggested_question"]
    bodies = [c.post(f"/api/sessions/{s['id']}/answer", json={"question": question}).json() for s in sessions]
    assert all(len(b["answers"]) == 5 for b in bodies)
    assert len({b["ground_truth"] for b in bodies}) == 1 and bodies[0]["ground_truth"] is not None
    assert bodies[0]["answers"] != bodies[1]["answers"]  # each session asks its own agent's probe
    for s in sessions:  # every session steps its own policy in its own copy of the room
        assert c.post(f"/api/sessions/{s['id']}/control", json={"action": "step"}).json()["step"] == 1


@pytest.mark.parametrize(
    ("agents", "expect"),
    [
        (["lstm"], "at least 2"),
        (["lstm", "cpca", "simcore", "lstm"], "at most 3"),
        (["lstm", "lstm"], "2 or 3 different agents"),
        (["lstm", "nope"], "unknown agent 'nope'"),
    ],
)
def test_compare_rejects_bad_groups(c, agents, expect):
    r = c.post("/api/compare", json={"agents": agents})
    assert r.status_code == 422 and expect in r.text


def test_a_compare_group_counts_against_max_sessions(c):
    c.post("/api/sessions", json={})
    r = c.post("/api/compare", json={"agents": ["lstm", "cpca", "simcore"]})
    assert r.status_code == 503 and "3 sessions are needed and only 2 of 3 are free" in r.json()["detail"]
    assert len(c.get("/api/sessions").json()["sessions"]) == 1  # nothing was started for the refused group
    compare(c, "cpca", "simcore")
    assert c.post("/api/sessions", json={}).status_code == 503
    assert c.post("/api/compare", json={"agents": ["lstm", "cpca"]}).status_code == 503


def next_update(ws, wanted, limit: int = 30) -> dict:
    for _ in range(limit):
        m = ws.receive()
        if m.get("text") is not None and wanted(update := json.loads(m["text"])):
            return update
    raise AssertionError("no such update")


def test_the_timeline_follows_the_top_answer_and_restarts_with_the_question_or_episode(c):
    s = c.post("/api/sessions", json={"seed": 3, "level": "color"}).json()
    control = f"/api/sessions/{s['id']}/control"
    with c.websocket_connect(f"/api/sessions/{s['id']}/stream") as ws:
        first = next_update(ws, lambda u: True)
        assert first["timeline"] is None
        ws.send_text(json.dumps({"question": s["suggested_question"]}))
        u = next_update(ws, lambda u: u["timeline"] is not None)
        assert u["timeline"]["start"] == 0 and u["timeline"]["points"] == [[0, *u["answers"][0].values()]]
        generation = u["timeline"]["generation"]
        for step in (1, 2):
            c.post(control, json={"action": "step"})
            u = next_update(ws, lambda u, step=step: u["step"] == step and u["timeline"] is not None)
            assert u["timeline"] == {
                "generation": generation,
                "start": step,
                "points": [[step, u["answers"][0]["answer"], u["answers"][0]["probability"]]],
            }
        ws.send_text(json.dumps({"question": "How many red objects are there?"}))
        u = next_update(ws, lambda u: u["timeline"] is not None and u["timeline"]["generation"] != generation)
        assert u["timeline"]["start"] == 0 and [p[0] for p in u["timeline"]["points"]] == [2]
        c.post(control, json={"action": "restart"})
        u = next_update(ws, lambda u: u["episode"] == 1 and u["timeline"] is not None)
        assert u["timeline"]["start"] == 0 and [p[0] for p in u["timeline"]["points"]] == [0]
        ws.send_text(json.dumps({"question": None}))
        u = next_update(ws, lambda u: u["question"] is None)
        assert u["timeline"] is None and u["answers"] is None


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """A training checkpoint of an lstm agent whose QA probe (its ProbeAuxLoss) has known weights."""
    torch.manual_seed(1)
    cfg = preset("cpu")
    env_cfg = env_preset(cfg.env_preset)
    model = make_agent("lstm", cfg.net, env_cfg.height, env_cfg.width)
    aux = ProbeAuxLoss(cfg.probe)
    with torch.no_grad():
        for p in aux.parameters():
            p.normal_()
    optimizer = torch.optim.Adam([*model.parameters(), *aux.parameters()])
    run = tmp_path_factory.mktemp("run")
    folder = save_checkpoint(run, cfg, env_cfg.to_dict(), model, optimizer, [aux], TrainingCounters(updates=7))
    return folder, model, aux


def test_a_checkpoint_brings_its_trained_probe(trained_run):
    folder, model, aux = trained_run
    agent = checkpoint_agent(folder)
    assert agent.trained and agent.probe_trained and agent.name == f"{folder.parents[1].name}@7"
    for key, value in aux.probe.state_dict().items():
        assert torch.equal(agent.probe.state_dict()[key], value), key
    for key, value in model.state_dict().items():
        assert torch.equal(agent.model.state_dict()[key], value), key


def test_exported_agents_under_checkpoints_dir_join_the_registry(trained_run, tmp_path):
    from agents.training.export import export

    folder, _, aux = trained_run
    export(folder, tmp_path / "lstm_trained")
    registry = load_agents(ServerSettings(checkpoints_dir=str(tmp_path), seed=0))
    assert list(registry) == ["lstm", "lstm_trained"]
    exported = registry["lstm_trained"]
    assert exported.trained and exported.probe_trained and exported.folder == tmp_path / "lstm_trained"
    assert exported.source == "checkpoint lstm_trained"  # a name for people: no reply shows the server's paths
    for key, value in aux.probe.state_dict().items():
        assert torch.equal(exported.probe.state_dict()[key], value), key
    # The main agent's own export, named by another path (absolute vs relative), is not loaded twice.
    main = tmp_path / "lstm_trained"
    relative = os.path.relpath(main)
    same = load_agents(ServerSettings(checkpoint=str(main.resolve()), checkpoints_dir=str(tmp_path), seed=0))
    assert [a.folder for a in same.values()] == [main.resolve()]
    assert len(load_agents(ServerSettings(checkpoint=relative, checkpoints_dir=str(tmp_path)))) == 1
    assert list(load_agents(ServerSettings(checkpoints_dir=str(tmp_path / "none"), seed=0))) == [
        "lstm",
        "cpca",
        "simcore",
    ]


def test_a_bad_checkpoint_stops_the_server_with_a_plain_message(tmp_path):
    (tmp_path / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(CheckpointError, match="not a readable safetensors file"):
        load_agents(ServerSettings(compare=(str(tmp_path),)))
    with pytest.raises(CheckpointError, match="'lsmt' is neither an agent kind"):
        load_agents(ServerSettings(compare=("lsmt",)))
    with pytest.raises(SystemExit) as e:
        serve(ServerSettings(port=0, checkpoint=str(tmp_path / "missing")))  # port 0: whatever is on 8000
    assert "cannot use a checkpoint" in str(e.value) and "missing" in str(e.value)

"""Driving the agent by hand and rewinding its episode (issue 32, items 1 and 2) through the REST API.

A person's actions (``POST .../act``) step the room in place of the policy's, and the agent consumes them as its
own; every step of the episode is kept and ``GET .../steps/{t}`` shows what was streamed at t.  The untrained
cpu agent, with 5-step episodes so that a whole episode is rewound.
"""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

from app.agent import untrained_agent
from app.main import create_app
from app.questions import check_question
from app.sessions.history import StepHistory
from app.settings import ServerSettings
from env.actions import ACTIONS
from tests.app.client import TOKEN_HEADER, AppClient

pytestmark = pytest.mark.usefixtures("one_thread")
EPISODE_STEPS = 5
JPEG = b"\xff\xd8"


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    return ServerSettings(
        max_sessions=2, start_playing=False, auto_next=False, seed=0, display_scale=2, idle_timeout_seconds=60
    )


@pytest.fixture(scope="module")
def client(settings: ServerSettings):
    agent = untrained_agent("lstm", "cpu", seed=0)
    agent = replace(agent, env_config=replace(agent.env_config, episode_steps=EPISODE_STEPS))
    with AppClient(create_app(settings, agents={agent.name: agent})) as c:
        yield c


def new_session(c, **body) -> dict:
    r = c.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def state_of(c, sid: str):
    return c.app.state.manager.get(sid).snapshot().state


def test_vocabulary_lists_the_room_actions(c):
    assert c.get("/api/vocabulary").json()["actions"] == list(ACTIONS)


def test_a_person_drives_and_the_agent_consumes_every_step(c):
    s = new_session(c, seed=4, level="color")
    base = f"/api/sessions/{s['id']}"
    question = {"question": s["suggested_question"]}
    r = c.post(f"{base}/control", json={"driver": "human"})
    assert r.status_code == 200 and r.json()["driver"] == "human" and r.json()["playing"] is False
    before, answers_before = state_of(c, s["id"]), c.post(f"{base}/answer", json=question).json()["answers"]
    r = c.post(f"{base}/act", json={"action": "LOOK_LEFT"})
    assert r.status_code == 200, r.text
    assert r.json()["step"] == 1 and r.json()["driver"] == "human"
    after = state_of(c, s["id"])
    assert not torch.equal(before.h, after.h)  # the agent consumed the new frame
    assert c.post(f"{base}/answer", json=question).json()["answers"] != answers_before
    assert c.post(f"{base}/act", json={"action": "MOVE_FORWARD"}).json()["step"] == 2
    steps = c.get(f"{base}/steps").json()["steps"]
    assert [(k["step"], k["action"], k["driver"]) for k in steps] == [
        (0, None, None),
        (1, "LOOK_LEFT", "human"),
        (2, "MOVE_FORWARD", "human"),
    ]


def test_a_person_replaying_the_policy_s_actions_gives_the_agent_s_own_episode(c):
    """The agent's network sees a person's action exactly as its own: same actions, bit-identical states."""
    own = new_session(c, seed=9)
    for _ in range(3):
        c.post(f"/api/sessions/{own['id']}/control", json={"action": "step"})
    taken = [k["action"] for k in c.get(f"/api/sessions/{own['id']}/steps").json()["steps"][1:]]
    driven = new_session(c, seed=9)
    c.post(f"/api/sessions/{driven['id']}/control", json={"driver": "human"})
    for action in taken:
        assert c.post(f"/api/sessions/{driven['id']}/act", json={"action": action}).status_code == 200
    a, b = state_of(c, own["id"]), state_of(c, driven["id"])
    assert torch.equal(a.h, b.h) and torch.equal(a.c, b.c)
    for view in ("ego", "map"):
        frames = [c.get(f"/api/sessions/{x['id']}/frames/{view}.jpg").content for x in (own, driven)]
        assert frames[0] == frames[1]


def test_switching_the_driver_mid_episode_keeps_the_episode_and_the_state(c):
    s = new_session(c, seed=2)
    base = f"/api/sessions/{s['id']}"
    c.post(f"{base}/control", json={"action": "step"})
    before = state_of(c, s["id"])
    r = c.post(f"{base}/control", json={"driver": "human"}).json()
    assert (r["episode"], r["step"], r["driver"]) == (0, 1, "human")
    assert torch.equal(state_of(c, s["id"]).h, before.h)
    assert c.post(f"{base}/act", json={"action": "LOOK_RIGHT"}).json()["step"] == 2
    r = c.post(f"{base}/control", json={"driver": "agent", "action": "step"}).json()
    assert (r["episode"], r["step"], r["driver"]) == (0, 3, "agent")
    drivers = [k["driver"] for k in c.get(f"{base}/steps").json()["steps"]]
    assert drivers == [None, "agent", "human", "agent"]


def test_the_stream_says_who_drives(c):
    s = new_session(c, seed=2)
    with c.websocket_connect(f"/api/sessions/{s['id']}/stream") as ws:
        assert read_update(ws)["driver"] == "agent"
        c.post(f"/api/sessions/{s['id']}/control", json={"driver": "human"})
        c.post(f"/api/sessions/{s['id']}/act", json={"action": "NOOP"})
        while (update := read_update(ws))["step"] != 1:
            pass
        assert update["driver"] == "human"


def read_update(ws) -> dict:
    """The next JSON update of a stream (its frames skipped)."""
    while True:
        message = ws.receive()
        if message.get("text") is not None:
            return json.loads(message["text"])


def test_commands_for_the_other_driver_and_bad_input_say_what_to_do(c):
    s = new_session(c, seed=1)
    base = f"/api/sessions/{s['id']}"
    r = c.post(f"{base}/act", json={"action": "MOVE_FORWARD"})
    assert r.status_code == 409 and '"driver": "human"' in r.json()["detail"]
    c.post(f"{base}/control", json={"driver": "human"})
    for action in ("play", "step"):
        r = c.post(f"{base}/control", json={"action": action})
        assert r.status_code == 409 and "POST .../act" in r.json()["detail"], r.text
    r = c.post(f"{base}/act", json={"action": "JUMP"})
    assert r.status_code == 422 and "MOVE_FORWARD" in r.json()["detail"] and "JUMP" in r.json()["detail"]
    assert c.post(f"{base}/act", json={}).status_code == 422
    r = c.post(f"{base}/control", json={"driver": "robot"})
    assert r.status_code == 422 and "human" in r.text
    assert c.get(base).json()["step"] == 0  # nothing stepped
    for _ in range(EPISODE_STEPS):
        c.post(f"{base}/act", json={"action": "NOOP"})
    r = c.post(f"{base}/act", json={"action": "NOOP"})
    assert r.status_code == 409 and "restart" in r.json()["detail"]
    assert c.post(f"{base}/control", json={"action": "restart"}).json()["step"] == 0


def test_every_new_route_needs_the_session_s_token(c):
    s = new_session(c, seed=1)
    base = f"/api/sessions/{s['id']}"
    c.post(f"{base}/control", json={"driver": "human"})
    anonymous = AppClient(c.app, tokens=False)
    requests = [
        ("POST", f"{base}/act", {"action": "NOOP"}),
        ("POST", f"{base}/control", {"driver": "agent"}),
        ("GET", f"{base}/steps", None),
        ("GET", f"{base}/steps/0", None),
        ("GET", f"{base}/steps/0/frames/ego.jpg", None),
        ("POST", f"{base}/answer", {"question": "what is the color of the chair", "step": 0}),
    ]
    for method, url, body in requests:
        assert anonymous.request(method, url, json=body).status_code == 401, url
        wrong = {TOKEN_HEADER: "not-the-token"}
        assert anonymous.request(method, url, json=body, headers=wrong).status_code == 403, url
    assert c.get(base).json()["step"] == 0 and c.get(base).json()["driver"] == "human"
    for method, url, body in requests:
        nowhere = url.replace(s["id"], "no-such-session")
        assert c.request(method, nowhere, json=body).status_code == 404, url


def test_a_step_not_kept_is_a_404_that_says_which_are(c):
    s = new_session(c, seed=3, level="color")
    base = f"/api/sessions/{s['id']}"
    c.post(f"{base}/control", json={"action": "step"})
    for url in (f"{base}/steps/7", f"{base}/steps/7/frames/ego.jpg", f"{base}/steps/-1"):
        r = c.get(url)
        assert r.status_code == 404 and "keeps steps 0..1" in r.json()["detail"], url
    r = c.post(f"{base}/answer", json={"question": s["suggested_question"], "step": 7})
    assert r.status_code == 404 and "keeps steps 0..1" in r.json()["detail"]
    r = c.get(f"{base}/steps/1/frames/ego_hd.jpg")  # no client wanted the HD camera
    assert r.status_code == 404 and "rendered only while" in r.json()["detail"]
    assert c.get(f"{base}/steps/1/frames/side.jpg").status_code == 404
    assert c.get(f"{base}/steps/one").status_code == 422
    assert c.post(f"{base}/answer", json={"question": s["suggested_question"], "step": -1}).status_code == 422
    c.post(f"{base}/control", json={"action": "restart"})  # a new episode drops the old one's steps
    r = c.get(f"{base}/steps").json()
    assert r["episode"] == 1 and [k["step"] for k in r["steps"]] == [0]
    assert c.get(f"{base}/steps/1").status_code == 404


def test_a_new_question_is_answered_on_a_rewound_step_s_state(c):
    s = new_session(c, seed=5, level="color")
    base = f"/api/sessions/{s['id']}"
    question = s["suggested_question"]
    at_zero = c.post(f"{base}/answer", json={"question": question}).json()
    for _ in range(2):
        c.post(f"{base}/control", json={"action": "step"})
    now = c.post(f"{base}/answer", json={"question": question}).json()
    rewound = c.post(f"{base}/answer", json={"question": question, "step": 0}).json()
    assert rewound["step"] == 0 and now["step"] == 2
    assert rewound["answers"] == at_zero["answers"] != now["answers"]
    assert rewound["ground_truth"] == at_zero["ground_truth"] is not None


def test_the_oldest_steps_go_past_max_kept_steps_and_a_new_episode_drops_the_old_one(c):
    snap = c.app.state.manager.get(new_session(c, seed=1)["id"]).snapshot()
    history = StepHistory(2)
    for t in range(4):
        history.keep(replace(snap, step=t), "online", "agent", 0)
    assert [k.snapshot.step for k in history.steps()] == [2, 3] and history.get(1) is None
    history.keep(replace(snap, step=3, reward=1.5), "online", "agent", 0)  # republished: replaces, stays last
    assert [(k.snapshot.step, k.snapshot.reward) for k in history.steps()] == [(2, 0.0), (3, 1.5)]
    history.keep(replace(snap, episode=snap.episode + 1, step=0), "online", None, None)
    assert [k.snapshot.step for k in history.steps()] == [0] and history.episode == snap.episode + 1
    assert history.nbytes() > len(snap.ego_jpeg) + len(snap.map_jpeg)
    with pytest.raises(ValueError, match="max_steps must be >= 1"):
        StepHistory(0)
    with pytest.raises(ValueError, match="max_kept_steps"):
        ServerSettings(max_kept_steps=0)


def test_every_step_rewound_shows_what_was_live_at_it(c):
    """For every t of a 5-step episode: ``steps/{t}`` equals what the session published and served at t."""
    s = new_session(c, seed=6, level="color")
    sid, base = s["id"], f"/api/sessions/{s['id']}"
    session = c.app.state.manager.get(sid)
    session.follow_question(check_question(s["suggested_question"], session.agent.vocab, 200))
    published = {}  # step -> the last snapshot published at it (what a stream client got last)
    session.subscribe(lambda: published.__setitem__(session.snapshot().step, session.snapshot()))
    live = []
    for t in range(EPISODE_STEPS + 1):
        if t:
            c.post(f"{base}/control", json={"action": "step"})
        knowledge = c.get(f"{base}/knowledge").json()  # asked for: computed at every step from now on
        hd = c.get(f"{base}/frames/ego_hd.jpg").content
        status = c.get(base).json()
        frames = {"ego": c.get(f"{base}/frames/ego.jpg").content, "map": c.get(f"{base}/frames/map.jpg").content}
        answer = c.post(f"{base}/answer", json={"question": s["suggested_question"]}).json()
        live.append((status, knowledge, {**frames, "ego_hd": hd}, answer))
    assert live[-1][0]["done"] is True
    listed = c.get(f"{base}/steps").json()
    assert [k["step"] for k in listed["steps"]] == list(range(EPISODE_STEPS + 1)) and listed["bytes"] > 0
    for t, (status, knowledge, frames, answer) in enumerate(live):
        step = c.get(f"{base}/steps/{t}").json()
        for key in ("episode", "step", "seed", "level", "suggested_question", "reward", "episode_return", "visits"):
            assert step[key] == status[key], (t, key)
        assert step["done"] == status["done"] and step["knowledge"] == knowledge
        snap = published[t]
        assert [(a["answer"], a["probability"]) for a in step["answer"]["answers"]] == list(snap.live.answers)
        assert [a["answer"] for a in step["answer"]["answers"]] == [a["answer"] for a in answer["answers"]]
        for a, b in zip(step["answer"]["answers"], answer["answers"], strict=True):
            assert a["probability"] == pytest.approx(b["probability"], abs=1e-6)
        for key in ("question", "ground_truth", "level", "no_answer", "probe", "step"):
            assert step["answer"][key] == answer[key], (t, key)
        for view, jpeg in frames.items():
            served = c.get(step["frames"][view]).content
            assert served[:2] == JPEG and served == jpeg, (t, view)

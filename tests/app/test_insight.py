"""The insight views on the served SimCore agent (issue 33, items 2, 4 and 5) through the REST API.

* imagination: SimCore's generative model (loaded from the export's ``head.safetensors``) predicts the next k frames
  from the agent's state; the true frames are the ones the session's own room shows under the same actions;
* attribution: one blanked frame at a time, checked against a blank applied by hand, step by step;
* edits: the ground truth and the knowledge follow an edit of the room, the agent's state does not.

Every route's 401/403/404/409/422 is checked here too.  The blanking test over many rooms is
``test_attribution_effect.py``.
"""

from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest
import torch
from PIL import Image
from safetensors.torch import load_file

from agents.nets import ActionSampler, frames_to_float
from agents.predictive.simcore import downsample_frames
from app.agent import checkpoint_agent
from app.insight import attribution as attribution_view
from app.insight import imagination as imagination_view
from app.insight.room_copy import ego_frame, rebuild
from app.main import create_app
from app.settings import ServerSettings, default_checkpoint
from env.actions import ACTIONS
from tests.app.client import TOKEN_HEADER, AppClient

pytestmark = pytest.mark.usefixtures("one_thread")
CHECKPOINT = default_checkpoint()
if CHECKPOINT is None:
    pytest.skip("the shipped checkpoint is not in this checkout", allow_module_level=True)
SEED = 3  # a room whose colour question is about the blue plate, seen in the first 20 steps
QUESTION = "What is the color of the plate?"


@pytest.fixture(scope="module")
def client():
    served = checkpoint_agent(CHECKPOINT)
    # The same agent as an export without its head (written before heads were exported): nothing to imagine with.
    headless = replace(served, name="headless", generative=None)
    settings = ServerSettings(
        checkpoint=CHECKPOINT,
        max_sessions=2,
        start_playing=False,
        auto_next=False,
        seed=0,
        viser=False,
        idle_timeout_seconds=600,
    )
    with AppClient(create_app(settings, agents={served.name: served, headless.name: headless})) as c:
        yield c


def started(c, steps: int, **body) -> str:
    r = c.post("/api/sessions", json={"seed": SEED, "level": "color", **body})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    for _ in range(steps):
        assert c.post(f"/api/sessions/{sid}/control", json={"action": "step"}).status_code == 200
    return sid


def session_of(c, sid: str):
    return c.app.state.manager.get(sid)


def test_the_served_agent_loads_its_generative_model(c):
    agent = c.app.state.agent
    assert agent.kind == "simcore" and agent.generative is not None
    saved = load_file(f"{CHECKPOINT}/head.safetensors")
    loaded = agent.generative.state_dict()
    assert set(saved) == set(loaded)
    assert all(torch.equal(saved[k], loaded[k]) for k in saved)
    listed = {a["name"]: a for a in c.get("/api/agents").json()["agents"]}
    assert listed[agent.name]["imagination"] is True and listed["headless"]["imagination"] is False


def test_the_room_copy_renders_the_frame_the_agent_saw(c):
    sid = started(c, 7)
    snap = session_of(c, sid).snapshot()
    agent = c.app.state.agent
    frame = c.app.state.insight.run(agent.env_config, lambda room: (rebuild(room, snap), ego_frame(room))[1])
    assert snap.rgb is not None and np.array_equal(frame, snap.rgb)


def test_imagination_png_has_rows_of_truth_model_and_error(c):
    sid = started(c, 5)
    r = c.get(f"/api/sessions/{sid}/imagination.png", params={"k": 4})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    image = Image.open(io.BytesIO(r.content))
    head = c.app.state.agent.generative.simcore.cfg
    s = imagination_view.TILE_SCALE
    assert image.size == (52 + 4 * (head.target_width * s + 2), 14 + 3 * (head.target_height * s + 2))
    default = Image.open(io.BytesIO(c.get(f"/api/sessions/{sid}/imagination.png").content))
    assert default.size[0] == 52 + 24 * (head.target_width * s + 2)  # a full turn: 24 turns of 15 degrees


def test_imagination_json_gives_own_and_other_room_errors(c):
    sid = started(c, 10)
    r = c.get(f"/api/sessions/{sid}/imagination.json", params={"samples": 2})
    assert r.status_code == 200, r.text
    im = r.json()
    assert im["k"] == 24 and im["actions"] == ["LOOK_LEFT"] * 24 and im["step"] == 10 and im["samples"] == 2
    assert im["other_room"] == {"seed": SEED + 1, "steps": 10} and im["trained_overshoot"] == 4
    assert [e["ahead"] for e in im["errors"]] == list(range(1, 25))
    for e in im["errors"]:
        assert all(0 <= e[name] < 1 for name in ("own_state", "other_room_state", "copy_current_frame"))
    assert im["errors"][-1]["copy_current_frame"] == 0  # a full turn on the spot sees the start frame again
    assert min(e["own_state"] for e in im["errors"]) > 0
    own = np.mean([e["own_state"] for e in im["errors"]])
    assert im["mean"]["own_state"] == pytest.approx(own, abs=1e-5)
    assert im["state_gain"] == pytest.approx(im["mean"]["other_room_state"] - im["mean"]["own_state"], abs=1e-5)
    again = c.get(f"/api/sessions/{sid}/imagination.json", params={"samples": 2}).json()
    assert again == im  # the draws are seeded
    other = c.get(f"/api/sessions/{sid}/imagination.json", params={"samples": 2, "seed": 1}).json()
    assert other["errors"] != im["errors"]
    chosen = c.get(f"/api/sessions/{sid}/imagination.json", params={"actions": "MOVE_FORWARD,LOOK_RIGHT"}).json()
    assert chosen["k"] == 2 and chosen["actions"] == ["MOVE_FORWARD", "LOOK_RIGHT"]
    kept = c.get(f"/api/sessions/{sid}/imagination.json", params={"step": 4, "k": 3}).json()
    assert kept["step"] == 4 and kept["other_room"]["steps"] == 4


def test_the_true_frames_are_what_the_room_shows_under_those_actions(c):
    sid = started(c, 6)
    session = session_of(c, sid)
    agent = c.app.state.agent
    names = ["MOVE_FORWARD", "LOOK_LEFT", "GRAB+MOVE_RIGHT", "LOOK_DOWN"]
    snap = session.snapshot()
    im = c.app.state.insight.run(
        agent.env_config, lambda room: imagination_view.imagine(agent, room, snap, [ACTIONS.index(n) for n in names])
    )
    assert c.post(f"/api/sessions/{sid}/control", json={"driver": "human"}).status_code == 200
    seen = []
    for name in names:
        assert c.post(f"/api/sessions/{sid}/act", json={"action": name}).status_code == 200
        seen.append(session.snapshot().rgb)
    factor = agent.generative.simcore.cfg.target_downsample
    truth = downsample_frames(frames_to_float(torch.from_numpy(np.stack(seen))), factor).numpy()
    np.testing.assert_array_equal(im.truth, truth)
    assert im.model.shape == (1, *truth.shape) and not np.array_equal(im.model[0], im.other[0])


def test_imagination_refusals(c):
    sid = started(c, 2)
    base = f"/api/sessions/{sid}/imagination"
    for params, status, words in [
        ({"actions": "FLY"}, 422, "unknown actions 'FLY'"),
        ({"actions": "LOOK_LEFT,LOOK_LEFT", "k": 3}, 422, "k=3 but 2 actions"),
        ({"actions": ",".join(["NOOP"] * 33)}, 422, "1 to 32 steps"),
        ({"k": 33}, 422, "32"),
        ({"samples": 9}, 422, "8"),
        ({"step": 999}, 404, "step 999 is not kept"),
    ]:
        for ext in ("png", "json"):
            if ext == "png" and "samples" in params:
                continue
            r = c.get(f"{base}.{ext}", params=params)
            assert r.status_code == status and words in r.text, (params, r.text)
    assert c.get(f"{base}.png", headers={TOKEN_HEADER: ""}).status_code == 401
    assert c.get(f"{base}.png", headers={TOKEN_HEADER: "nope"}).status_code == 403
    plain = c.post("/api/sessions", json={"agent": "headless"}).json()["id"]
    for ext in ("png", "json"):
        r = c.get(f"/api/sessions/{plain}/imagination.{ext}")
        assert r.status_code == 409 and "no generative model" in r.json()["detail"]


def test_attribution_is_the_change_when_a_frame_is_blanked(c):
    sid = started(c, 14)
    session, agent = session_of(c, sid), c.app.state.agent
    r = c.get(f"/api/sessions/{sid}/attribution", params={"question": QUESTION})
    assert r.status_code == 200, r.text
    att = r.json()
    assert att["question"] == QUESTION and att["method"] == "occlusion" and att["ground_truth"] == "blue"
    assert [s["step"] for s in att["steps"]] == list(range(15)) and att["window"] == [0, 14]
    assert att["rerun_error"] < 1e-4  # the frames rendered again are those the agent saw
    top_now, p_now = session.answer(agent.vocab.encode(QUESTION))[0]
    assert att["top_answer"] == top_now and att["p_top"] == pytest.approx(p_now, abs=1e-4)
    # By hand, for the most attributed step: the agent steps through the episode again with that frame blanked.
    s = min(att["steps"], key=lambda x: x["delta"])["step"]
    kept = session.history.steps()
    frames = c.app.state.insight.run(agent.env_config, lambda room: attribution_view.kept_frames(room, kept))
    frames[s] = attribution_view.blank_frame(agent)
    state = agent.model.initial_state(1)
    for t, k in enumerate(kept):
        prev = torch.tensor([0 if k.action is None else k.action])
        step = agent.model.act(
            torch.from_numpy(frames[t])[None], prev, torch.tensor([k.snapshot.reward]), torch.tensor([t == 0]),
            state, ActionSampler(greedy=True),
        )  # fmt: skip
        state = step.state
    probs = agent.answer_probabilities_of_states(state, agent.vocab.encode(QUESTION), session.probe)[0]
    top = agent.vocab.answers.index(att["top_answer"])
    assert float(probs[top]) - att["p_top"] == pytest.approx(att["steps"][s]["delta"], abs=1e-4)
    earlier = c.get(f"/api/sessions/{sid}/attribution", params={"question": QUESTION, "step": 8, "window": 5}).json()
    assert earlier["window"] == [4, 8] and earlier["rerun_error"] < 1e-4


def test_attribution_refusals(c):
    sid = started(c, 2)
    base = f"/api/sessions/{sid}/attribution"
    assert c.get(base).status_code == 422  # no question
    r = c.get(base, params={"question": "What is the colour of the plate?"})
    assert r.status_code == 422 and "colour" in r.json()["detail"]["unknown_words"]
    r = c.get(base, params={"question": QUESTION, "step": 50})
    assert r.status_code == 404 and "not kept" in r.json()["detail"]
    assert c.get(base, params={"question": QUESTION, "window": 0}).status_code == 422
    assert c.get(base, params={"question": QUESTION, "window": 101}).status_code == 422
    assert c.get(base, params={"question": QUESTION}, headers={TOKEN_HEADER: ""}).status_code == 401


def test_an_edit_changes_the_ground_truth_and_not_the_agents_state(c):
    sid = started(c, 12)
    session = session_of(c, sid)
    knowledge = c.get(f"/api/sessions/{sid}/knowledge").json()
    plate = next(o["index"] for o in knowledge["objects"] if o["shape"] == "plate")
    before = c.post(f"/api/sessions/{sid}/answer", json={"question": QUESTION}).json()
    shown = session.snapshot()
    state = shown.state
    assert before["ground_truth"] == "blue"
    r = c.post(f"/api/sessions/{sid}/edit", json={"object": plate, "color": "yellow"})
    assert r.status_code == 200, r.text
    assert r.json() == {
        "object": plate, "shape": "plate", "color": "yellow", "previous": {"shape": "plate", "color": "blue"},
        "episode": 0, "step": 12,
    }  # fmt: skip
    after = c.post(f"/api/sessions/{sid}/answer", json={"question": QUESTION}).json()
    assert after["ground_truth"] == "yellow" and after["answers"] == before["answers"]
    snap = session.snapshot()
    assert torch.equal(snap.state.h, state.h) and torch.equal(snap.state.c, state.c) and snap.step == 12
    assert snap.ego_jpeg == shown.ego_jpeg  # what the agent saw at this step stays
    assert snap.version > shown.version and snap.map_jpeg != shown.map_jpeg  # the map shows the yellow plate
    edited = c.get(f"/api/sessions/{sid}/knowledge").json()["objects"][plate]
    assert edited["color"] == "yellow" and edited["shape"] == "plate"
    earlier = c.post(f"/api/sessions/{sid}/answer", json={"question": QUESTION, "step": 11}).json()
    assert earlier["ground_truth"] == "blue"  # the kept steps before the edit keep the room as it was
    # A new shape: the old one's question has no answer any more, the new one's has.
    r = c.post(f"/api/sessions/{sid}/edit", json={"object": plate, "shape": "football"})
    assert r.status_code == 200 and r.json()["previous"] == {"shape": "plate", "color": "yellow"}, r.text
    gone = c.post(f"/api/sessions/{sid}/answer", json={"question": QUESTION}).json()
    assert gone["ground_truth"] is None and "plate" in gone["no_answer"]
    shapes = [o.shape for o in session.snapshot().objects]
    if shapes.count("football") == 1:
        ball = c.post(f"/api/sessions/{sid}/answer", json={"question": "What is the color of the football?"}).json()
        assert ball["ground_truth"] == "yellow"
    assert torch.equal(session.snapshot().state.h, state.h)
    # The agent sees the change from its next frame on: the room renders the football where the plate stood.
    assert c.post(f"/api/sessions/{sid}/control", json={"action": "step"}).status_code == 200
    assert session.room.physics.objects[plate].shape == "football"


def test_edit_refusals(c):
    sid = started(c, 1)
    base = f"/api/sessions/{sid}/edit"
    for body, words in [
        ({"object": 0}, "nothing to change"),
        ({"object": 7, "color": "red"}, "no object 7"),
        ({"object": 0, "color": "chartreuse"}, "unknown color 'chartreuse'"),
        ({"object": 0, "shape": "rubber duck"}, "not one of this agent's rooms' shapes"),
    ]:
        r = c.post(base, json=body)
        assert r.status_code == 422 and words in r.json()["detail"], (body, r.text)
    assert c.post(base, json={"object": 0, "color": "red", "size": "large"}).status_code == 422
    assert c.post(base, json={"object": -1, "color": "red"}).status_code == 422
    assert c.post(base, json={"object": 0, "color": "red"}, headers={TOKEN_HEADER: ""}).status_code == 401
    assert c.post(base, json={"object": 0, "color": "red"}, headers={TOKEN_HEADER: "x"}).status_code == 403

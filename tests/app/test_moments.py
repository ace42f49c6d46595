"""Moments you can link to, and exports for a talk (issue 32, items 3 and 4), through the REST API.

A moment (``GET .../moment``) names a step by the agent, the probe, the room and policy seeds and a person's actions;
``POST /api/sessions`` with its fields replays the episode to that step, so two sessions opened from one link (and
the session it was taken from) show the same top 5 there.  Exports render the kept steps (``export.mp4``/``.gif``)
and the answer-over-time plot (``timeline.png``/``.svg``).  The untrained cpu agent, with 8-step episodes.
"""

from __future__ import annotations

import io
from dataclasses import replace
from urllib.parse import parse_qs, urlsplit

import av
import pytest
from PIL import Image

from app.agent import untrained_agent
from app.main import create_app
from app.moments import decode_actions, encode_actions
from app.settings import ServerSettings
from env.actions import ACTIONS
from tests.app.client import TOKEN_HEADER, AppClient

pytestmark = pytest.mark.usefixtures("one_thread")
EPISODE_STEPS = 8


@pytest.fixture(scope="module")
def settings() -> ServerSettings:
    return ServerSettings(
        max_sessions=3, start_playing=False, auto_next=False, seed=0, display_scale=2, idle_timeout_seconds=60,
        hd_width=96, max_export_steps=6,
    )  # fmt: skip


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


def link_body(url: str) -> dict:
    """The POST /api/sessions body the page builds from a moment's URL (static/moments.js)."""
    q = {k: v[0] for k, v in parse_qs(urlsplit(url).query).items()}
    body: dict = {"agent": q["agent"], "probe": q["probe"], "seed": int(q["seed"]), "step": int(q["step"])}
    body["policy_seed"] = int(q["policy_seed"])
    for key, field in (("actions", "actions"), ("q", "question"), ("level", "level")):
        if key in q:
            body[field] = q[key]
    return body


def test_actions_encode_compactly_and_back():
    steps = [None, None, 1, 1, 1, None, 25, 0] + [None] * 4
    text = encode_actions(steps)
    assert text == "2-3b-za"  # trailing policy steps are left out
    assert decode_actions(text, len(steps)) == steps
    assert decode_actions("") == [] and encode_actions([None, None]) == ""
    for bad, why in (("2-!", "no action code"), ("0b", "1..100000"), ("5-", "more than the moment's step")):
        with pytest.raises(ValueError, match=why):
            decode_actions(bad, 3)


def test_the_session_s_policy_seed_is_its_room_s_unless_given(c):
    s = new_session(c, seed=4)
    assert s["policy_seed"] == 4
    t = new_session(c, seed=4, policy_seed=77)
    assert t["policy_seed"] == 77
    for sid in (s["id"], t["id"]):
        for _ in range(3):
            c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
    actions = [[k["action"] for k in c.get(f"/api/sessions/{x['id']}/steps").json()["steps"][1:]] for x in (s, t)]
    assert actions[0] != actions[1]  # another sampler seed, other draws in the same room (3 of 26 actions)
    r = c.post(f"/api/sessions/{t['id']}/control", json={"action": "restart"}).json()
    assert (r["episode"], r["policy_seed"]) == (1, 77)


def test_two_sessions_from_one_link_show_the_moment_s_top_5(c):
    """A person drives a few steps of the agent's episode, a link is taken at step 5, and two sessions open it: both
    stand at step 5 with the question asked and the same top 5 as the original session had at that step."""
    s = new_session(c, seed=6, level="color")
    base = f"/api/sessions/{s['id']}"
    question = s["suggested_question"]
    c.post(f"{base}/control", json={"action": "step"})
    c.post(f"{base}/control", json={"driver": "human"})
    for action in ("LOOK_LEFT", "LOOK_LEFT", "MOVE_FORWARD"):
        assert c.post(f"{base}/act", json={"action": action}).status_code == 200
    c.post(f"{base}/control", json={"driver": "agent", "action": "step"})
    c.post(f"{base}/control", json={"action": "step"})  # at step 6
    original = c.post(f"{base}/answer", json={"question": question, "step": 5}).json()
    m = c.get(f"{base}/moment", params={"step": 5, "question": question}).json()
    left, forward = "abcdefghijklmnopqrstuvwxyz"[ACTIONS.index("LOOK_LEFT")], "b"
    assert m["actions"] == f"-2{left}{forward}" and m["step"] == 5 and m["seed"] == 6 and m["policy_seed"] == 6
    assert m["level"] == "color" and m["question"] == question
    url = m["url"]
    assert url.startswith("/?agent=lstm&probe=online&seed=6&policy_seed=6&level=color") and "step=5" in url
    assert "token" not in url and s["token"] not in url
    opened = [new_session(c, **link_body(url)) for _ in range(2)]
    for o in opened:
        assert (o["step"], o["playing"], o["seed"], o["policy_seed"]) == (5, False, 6, 6)
    answers = [c.post(f"/api/sessions/{o['id']}/answer", json={"question": question}).json() for o in opened]
    assert answers[0]["answers"] == answers[1]["answers"] == original["answers"]
    # The replay keeps every step before the moment, as a person or the agent took it, and followed the question.
    steps = c.get(f"/api/sessions/{opened[0]['id']}/steps").json()["steps"]
    assert [k["driver"] for k in steps] == [None, "agent", "human", "human", "human", "agent"]
    assert [k["action"] for k in steps[2:5]] == ["LOOK_LEFT", "LOOK_LEFT", "MOVE_FORWARD"]
    at3 = c.get(f"/api/sessions/{opened[0]['id']}/steps/3").json()["answer"]
    assert at3["question"] == question
    assert at3["answers"] == c.post(f"{base}/answer", json={"question": question, "step": 3}).json()["answers"]


def test_a_moment_of_the_current_step_and_its_errors(c):
    s = new_session(c, seed=2)
    base = f"/api/sessions/{s['id']}"
    m = c.get(f"{base}/moment").json()
    assert (m["step"], m["actions"], m["question"], m["level"]) == (0, "", None, None)
    assert "q=" not in m["url"] and "actions=" not in m["url"] and "level=" not in m["url"]
    r = c.get(f"{base}/moment", params={"step": 3})
    assert r.status_code == 422 and "not reached" in r.json()["detail"]
    r = c.get(f"{base}/moment", params={"question": "what is the colour of the blorp"})
    assert r.status_code == 422 and "blorp" in r.json()["detail"]["unknown_words"]
    assert AppClient(c.app, tokens=False).get(f"{base}/moment").status_code == 401


def test_a_link_to_no_agent_step_or_action_is_a_4xx_that_says_why(c):
    cases = [
        ({"agent": "nobody", "seed": 1, "step": 2}, "unknown agent 'nobody'; choose one of lstm"),
        ({"seed": 1, "step": EPISODE_STEPS + 1}, f"past the end of agent 'lstm''s episodes ({EPISODE_STEPS} steps)"),
        ({"seed": 1, "step": 2, "actions": "2-!"}, "no action code"),
        ({"seed": 1, "step": 1, "actions": "3b"}, "more than the moment's step 1"),
        ({"seed": 1, "step": 2, "probe": "posthoc"}, "has no 'posthoc' probe"),
    ]
    for body, why in cases:
        r = c.post("/api/sessions", json=body)
        assert r.status_code == 422 and why in r.json()["detail"], (body, r.text)
    for body in ({"seed": -1, "step": 1}, {"seed": 2**33, "step": 1}, {"seed": "abc"}, {"policy_seed": -3}):
        r = c.post("/api/sessions", json=body)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] in body, r.text
    r = c.post("/api/sessions", json={"seed": 1, "step": 1, "question": "what is the colour of the blorp"})
    assert r.status_code == 422 and "blorp" in r.json()["detail"]["unknown_words"]
    assert not c.app.state.manager.list()  # no refused link holds a slot


def steps_to(c, sid: str, n: int) -> None:
    for _ in range(n):
        c.post(f"/api/sessions/{sid}/control", json={"action": "step"})


def test_export_mp4_has_a_frame_per_kept_step_at_display_resolution(c):
    s = new_session(c, seed=3, level="color")
    steps_to(c, s["id"], 5)
    r = c.get(f"/api/sessions/{s['id']}/export.mp4", params={"question": s["suggested_question"]})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "video/mp4" and "attachment" in r.headers["content-disposition"]
    with av.open(io.BytesIO(r.content)) as video:
        frames = [f.to_ndarray(format="rgb24") for f in video.decode(video=0)]
    assert len(frames) == 6  # steps 0..5
    height, width, _ = frames[0].shape
    assert width > 96 + 72 and height > 72  # the 96-wide camera, the map and the answers side by side
    assert not (frames[0] == frames[-1]).all()
    r = c.get(f"/api/sessions/{s['id']}/export.mp4", params={"start": 2, "stop": 4})
    with av.open(io.BytesIO(r.content)) as video:  # without a question: the episode's suggested one
        assert sum(1 for _ in video.decode(video=0)) == 3


def test_export_gif_and_the_timeline_plots(c):
    s = new_session(c, seed=3, level="color")
    base = f"/api/sessions/{s['id']}"
    c.get(f"{base}/knowledge")  # sightings are tracked while someone watches the knowledge
    steps_to(c, s["id"], 4)
    q = {"question": s["suggested_question"]}
    gif = Image.open(io.BytesIO(c.get(f"{base}/export.gif", params=q).content))
    assert gif.format == "GIF" and gif.n_frames == 5
    png = c.get(f"{base}/timeline.png", params=q)
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(png.content)).size == (900, 360)
    svg = c.get(f"{base}/timeline.svg", params=q)
    assert svg.headers["content-type"].startswith("image/svg+xml") and b"<svg" in svg.content
    assert s["suggested_question"].encode() in svg.content or b"step" in svg.content


def test_exports_past_their_bounds_and_bad_requests_say_what_to_ask(c):
    s = new_session(c, seed=3)
    base = f"/api/sessions/{s['id']}"
    steps_to(c, s["id"], 7)  # 8 kept steps, the limit is 6
    r = c.get(f"{base}/export.mp4")
    assert r.status_code == 413 and "more than the 6 frames" in r.json()["detail"] and "start=" in r.json()["detail"]
    assert c.get(f"{base}/export.gif", params={"start": 2}).status_code == 200  # 6 steps
    r = c.get(f"{base}/export.mp4", params={"start": 20})
    assert r.status_code == 404 and "keeps steps 0..7" in r.json()["detail"]
    assert c.get(f"{base}/export.avi").status_code == 404 and "choose mp4, gif" in c.get(f"{base}/export.avi").text
    assert c.get(f"{base}/timeline.jpg").status_code == 404
    r = c.get(f"{base}/timeline.png", params={"question": "what is the colour of the blorp"})
    assert r.status_code == 422 and "blorp" in r.json()["detail"]["unknown_words"]
    assert c.get(f"{base}/export.mp4", params={"fps": 0}).status_code == 422
    anonymous = AppClient(c.app, tokens=False)
    for url in (f"{base}/export.mp4", f"{base}/export.gif", f"{base}/timeline.png", f"{base}/timeline.svg"):
        assert anonymous.get(url).status_code == 401
        assert anonymous.get(url, headers={TOKEN_HEADER: "wrong"}).status_code == 403


def test_the_pixel_bound(settings):
    from app.exports import ClipLayout, ExportLimits, ExportTooLarge, check_clip

    class FakeSession:  # only what the layout reads
        agent = untrained_agent("lstm", "cpu", seed=0)

    FakeSession.settings = replace(settings, hd_width=384)
    layout = ClipLayout(FakeSession())  # type: ignore[arg-type]
    assert layout.size == (384 + 288 + 340, 26 + 288)
    check_clip(layout, 100, ExportLimits(100, 100 * layout.pixels / 1e6, 1))
    with pytest.raises(ExportTooLarge, match="ask for at most 99 steps"):
        check_clip(layout, 100, ExportLimits(100, 99.5 * layout.pixels / 1e6, 1))


def test_rerun_viewer_links_carry_the_step(c):
    from urllib.parse import quote

    from app.routes.recordings import _viewer_link

    rrd = "http://127.0.0.1/api/recordings/demo.rrd?expires=1&key=k"
    assert _viewer_link(rrd) == f"/rerun/?url={quote(rrd, safe='')}"
    assert _viewer_link(rrd, 12) == f"/rerun/?url={quote(rrd + '#when=episode_step@12', safe='')}"
    assert c.get("/api/recordings", params={"step": 3}).status_code == 200
    assert c.get("/api/recordings", params={"step": -1}).status_code == 422


def test_a_moment_of_a_later_room_reopens_it(c):
    """After "new room" the episode's seed is drawn by the session: the link names it, and the policy seed with it."""
    s = new_session(c, seed=1)
    base = f"/api/sessions/{s['id']}"
    r = c.post(f"{base}/control", json={"action": "new_room"}).json()
    assert r["episode"] == 1 and r["seed"] != 1 and r["policy_seed"] == r["seed"]
    steps_to(c, s["id"], 3)
    question = r["suggested_question"]
    m = c.get(f"{base}/moment", params={"question": question}).json()
    assert (m["seed"], m["policy_seed"], m["step"]) == (r["seed"], r["seed"], 3)
    o = new_session(c, **link_body(m["url"]))
    assert (o["seed"], o["suggested_question"], o["step"]) == (r["seed"], question, 3)
    asked = [
        c.post(f"/api/sessions/{x}/answer", json={"question": question}).json()["answers"] for x in (s["id"], o["id"])
    ]
    assert asked[0] == asked[1]


def test_a_moment_of_a_held_out_room_reopens(c):
    """Held-out rooms have seeds >= 2**32 and the policy's seed defaults to the room's: its link must reopen."""
    made = c.post("/api/sessions", json={"seed": 2**32 + 5, "step": 2})
    assert made.status_code == 201, made.text
    token = made.json()["token"]
    m = c.get(f"/api/sessions/{made.json()['id']}/moment", headers={"X-Session-Token": token}).json()
    assert m["policy_seed"] == 2**32 + 5
    again = c.post("/api/sessions", json={"seed": m["seed"], "policy_seed": m["policy_seed"], "step": m["step"]})
    assert again.status_code == 201 and again.json()["step"] == 2, again.text

"""How far to trust the probe (issue 33): the audit tool, the failures gallery's route, the memory route and the
knowledge's recency, on a copy of the shipped agent audited by the tool itself on a few rooms (tests/app/audited.py).

Each figure is checked against an independent computation: the audit's ECE against the logits it kept, a failure
against a session opened on its seed and stepped to its step, the memory route's probabilities against the probe
asked step by step, and the knowledge's steps since an object was in view against the room's own visibility as
:mod:`agents.probing.recency` reads it.
"""

from __future__ import annotations

import json
from dataclasses import replace
from urllib.parse import parse_qs, urlsplit

import numpy as np
import pytest
import torch

from agents.probing.recency import RECENCY_BINS, steps_since_in_view
from agents.probing.stats import calibration
from agents.probing.temperature import Temperatures, online_temperatures, posthoc_temperatures
from app.agent import checkpoint_agent
from app.audit import AUDIT_BLOCK, play_moment, play_moments
from app.memory import question_recency
from app.questions import check_question
from app.recalibrate import recalibrate, refit
from app.sessions.stepping import EpisodeStepper
from app.settings import ServerSettings
from env.questions import LEVELS as ALL_LEVELS
from env.questions.balance import balanced_answer_distribution
from env.questions.seen import question_objects
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv
from tests.app.audited import CHECKPOINT, CONFIG, LEVELS, audited_checkpoint
from tests.app.client import TOKEN_HEADER, new_session


@pytest.fixture(scope="module")
def audited(tmp_path_factory):
    root = tmp_path_factory.mktemp("trust")
    folder, report = audited_checkpoint(root)
    return folder, report, np.load(root / "logits.npz")


@pytest.fixture(scope="module")
def settings(audited) -> ServerSettings:
    return ServerSettings(
        checkpoint=str(audited[0]),
        compare=("lstm",),
        max_sessions=3,
        start_playing=False,
        seed=0,
        idle_timeout_seconds=60,
        max_steps_per_second=1000,
    )


# ---------------------------------------------------------------------- the audit tool
def test_the_audit_scores_every_probe_on_every_level_from_the_served_probabilities(audited):
    folder, report, logits = audited
    on_disk = json.loads((folder / "audit.json").read_text())
    assert on_disk["probes"].keys() == report["probes"].keys() == {"online", "posthoc"}
    assert report["complete"] and report["episodes_per_level"] == dict.fromkeys(LEVELS, CONFIG.episodes)
    assert report["blocks"] == {lv: AUDIT_BLOCK + ALL_LEVELS.index(lv) for lv in LEVELS}
    agent = checkpoint_agent(folder)
    levels, truth = logits["levels"], torch.from_numpy(logits["truth"])
    for probe, scored in report["probes"].items():
        t = agent.temperatures_for(probe)
        z = torch.from_numpy(logits[f"logits_{probe}"]).double()
        for level in LEVELS:
            rows = levels == level
            zl = z[rows]
            if t.answer_mask:  # the level's own answers only (the episode sampler's answers of the level)
                possible = {a for _, a in balanced_answer_distribution(level, "all", agent.qcfg)}
                zl = zl.masked_fill(~torch.tensor([a in possible for a in agent.vocab.answers]), float("-inf"))
            served = (zl / t.of(level)).softmax(-1)  # the page's bars: answers only, the level's temperature
            hits = (served.argmax(-1) == truth[rows]).tolist()
            after = calibration(served.max(-1).values.tolist(), hits)
            before = calibration(
                z[rows].softmax(-1).max(-1).values.tolist(), (z[rows].argmax(-1) == truth[rows]).tolist()
            )
            figures = scored[level]["calibration"]
            assert figures["after"]["ece"] == pytest.approx(after["ece"], abs=1e-4)
            assert figures["before"]["ece"] == pytest.approx(before["ece"], abs=1e-4)
            assert figures["after"]["n"] == scored[level]["n"] == CONFIG.episodes
            assert scored[level]["accuracy"] == pytest.approx(np.mean(hits))
            assert set(scored[level]["by_recency"]) == set(RECENCY_BINS)
        conf = [f["confidence"] for f in scored["failures"]]
        assert conf == sorted(conf, reverse=True) and len(conf) <= CONFIG.top
        assert all(f["answer"] != f["truth"] and f["p_truth"] < f["confidence"] for f in scored["failures"])


def test_batched_moments_are_the_sessions_own_episodes(audited):
    """The audit steps 3 rooms at once; each must be the episode a session of that seed and level plays alone."""
    agent = checkpoint_agent(audited[0])
    seeds = [2**32 + 5, 2**32 + 77, 2**32 + 901]
    envs = [QuestionWrapper(RoomEnv(replace(agent.env_config, track_visibility=True)), qcfg=agent.qcfg) for _ in seeds]
    stepper = EpisodeStepper(agent, track_visibility=True)
    try:
        batched = play_moments(agent, envs, seeds, "color")
        alone = [play_moment(agent, stepper, s, "color") for s in seeds]
    finally:
        stepper.close()
        for env in envs:
            env.close()
    for a, b in zip(batched, alone, strict=True):
        assert (a.seed, a.level, a.step, a.question, a.truth, a.recency) == (b.seed, b.level, b.step, b.question,
            b.truth, b.recency)  # fmt: skip
        for probe in agent.probe_kinds:
            np.testing.assert_allclose(a.logits[probe], b.logits[probe], atol=1e-3)


# ---------------------------------------------------------------------- GET /api/agents
def test_agents_carry_the_audits_calibration_and_accuracy_by_recency(c, audited):
    report = audited[1]
    agents = {a["name"]: a for a in c.get("/api/agents").json()["agents"]}
    main = agents["audited"]
    for figures, probe in ((main["posthoc"], "posthoc"), (main, "online")):
        assert figures["calibration_source"].startswith("audit.json (app.audit: 4 held-out rooms per level")
        for level in LEVELS:
            assert figures["calibration"][level]["after"] == report["probes"][probe][level]["calibration"]["after"]
            assert figures["by_recency"][level] == report["probes"][probe][level]["by_recency"]
        assert figures["by_recency_source"].startswith("audit.json")
    assert agents["lstm"]["by_recency"] is None  # untrained: nothing measured it


# ---------------------------------------------------------------------- GET /api/agents/{name}/failures
def test_failures_are_listed_most_confident_first_with_the_url_of_each_moment(c, audited):
    report = audited[1]
    r = c.get("/api/agents/audited/failures", params={"probe": "posthoc", "limit": 3})
    assert r.status_code == 200, r.text
    body = r.json()
    kept = report["probes"]["posthoc"]["failures"]
    assert body["probe"] == "posthoc" and body["total"] == len(kept) and body["source"].startswith("audit.json")
    assert [f["question"] for f in body["failures"]] == [f["question"] for f in kept[:3]]
    for f in body["failures"]:
        query = {k: v[0] for k, v in parse_qs(urlsplit(f["url"]).query).items()}
        assert query == {"agent": "audited", "seed": str(f["seed"]), "level": f["level"], "probe": "posthoc",
                         "q": f["question"], "step": str(f["step"])}  # fmt: skip
    default = c.get("/api/agents/audited/failures").json()
    assert default["probe"] == "posthoc"  # the probe a session answers with first


def test_a_failure_opens_as_the_very_same_moment_in_a_session(c, audited):
    """Start a session on a failure's seed and level, step to its step, ask its question: the same wrong answer at
    the same confidence (the gallery shows moments the page really reaches)."""
    listed = [*c.get("/api/agents/audited/failures", params={"probe": "posthoc"}).json()["failures"],
              *c.get("/api/agents/audited/failures", params={"probe": "online"}).json()["failures"]]  # fmt: skip
    assert listed, "8 held-out questions and not one wrong answer: the probe is not the one shipped"
    f = listed[0]
    sid, _ = new_session(c, seed=f["seed"], level=f["level"], agent="audited")
    c.post(f"/api/sessions/{sid}/control", json={"probe": f["probe"]})
    for _ in range(f["step"]):
        c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
    answer = c.post(f"/api/sessions/{sid}/answer", json={"question": f["question"]}).json()
    assert answer["step"] == f["step"] and answer["ground_truth"] == f["truth"]
    assert answer["answers"][0]["answer"] == f["answer"]
    assert answer["answers"][0]["probability"] == pytest.approx(f["confidence"], abs=2e-3)


@pytest.mark.parametrize(
    ("path", "status", "words"),
    [
        ("/api/agents/nobody/failures", 404, "no agent 'nobody'"),
        ("/api/agents/lstm/failures?probe=posthoc", 404, "has no posthoc probe"),
        ("/api/agents/lstm/failures", 404, "has no audit"),
        ("/api/agents/audited/failures?limit=0", 422, "greater than or equal to 1"),
        ("/api/agents/audited/failures?limit=101", 422, "less than or equal to 100"),
        ("/api/agents/audited/failures?probe=best", 422, "'online' or 'posthoc'"),
    ],
)
def test_failures_refuse_what_they_cannot_list(c, path, status, words):
    r = c.get(path)
    assert r.status_code == status, r.text
    assert words in r.text


# ---------------------------------------------------------------------- knowledge: the last step in view
def _tracked_session(c, seed: int, level: str, steps: int) -> str:
    """A session whose knowledge is tracked from step 0 (asked, then restarted), stepped ``steps`` times."""
    sid, _ = new_session(c, seed=seed, level=level, agent="audited")
    c.get(f"/api/sessions/{sid}/knowledge")
    c.post(f"/api/sessions/{sid}/control", json={"action": "restart"})
    for _ in range(steps):
        c.post(f"/api/sessions/{sid}/control", json={"action": "step"})
    return sid


def test_knowledge_says_when_each_object_was_last_in_view_as_the_recency_protocol_does(c, audited):
    seed, steps = 2**32 + 5, 20
    sid = _tracked_session(c, seed, "color", steps)
    k = c.get(f"/api/sessions/{sid}/knowledge").json()
    assert k["seen_from"] == 0 and k["step"] == steps
    # The same episode in a room that reports its visible pixels per frame (another code path: the room's info).
    agent = checkpoint_agent(audited[0])
    stepper = EpisodeStepper(agent, track_visibility=True)
    try:
        stepper.reset(seed, "color")
        pixels = [stepper.visible_pixels]
        for _ in range(steps):
            stepper.step()
            pixels.append(stepper.visible_pixels)
    finally:
        stepper.close()
    since = steps_since_in_view(np.stack(pixels), steps)
    for o in k["objects"]:
        expected = int(since[o["index"]])
        assert o["steps_since"] == (None if expected < 0 else expected)
        assert o["last_seen"] == (None if expected < 0 else steps - expected)
        assert (o["last_seen"] is not None) == o["seen"]  # tracked from step 0: seen once means in view once
    assert any(o["steps_since"] is not None for o in k["objects"]), "20 steps and nothing in view: a blind room"


# ---------------------------------------------------------------------- GET /api/sessions/{id}/memory
def test_memory_gives_p_right_and_recency_at_every_kept_step(c, audited):
    sid = _tracked_session(c, 2**32 + 77, "color", 12)
    session = c.app.state.manager.get(sid)
    question = session.snapshot().suggested_question
    r = c.get(f"/api/sessions/{sid}/memory", params={"question": question})
    assert r.status_code == 200, r.text
    m = r.json()
    assert m["level"] == "color" and m["ground_truth"] is not None and m["no_answer"] is None
    assert [p["step"] for p in m["points"]] == list(range(13)) and m["seen_from"] == 0
    agent = session.agent
    ids = agent.vocab.encode(question)[None]
    truth = agent.vocab.answers.index(m["ground_truth"])
    snap = session.snapshot()
    typed = check_question(question, agent.vocab, 200)
    about = question_objects(typed.level, typed.slots, snap.objects)
    assert m["objects"] == about
    for p in m["points"]:
        kept = session.history.get(p["step"]).snapshot
        probs = agent.answer_probabilities(kept.state, ids, probe=session.probe)[0]
        assert p["p_right"] == pytest.approx(float(probs[truth]), abs=1e-4)
        assert p["steps_since"] == question_recency(kept.last_seen, about, p["step"])
    assert m["by_recency"] == audited[1]["probes"][session.probe]["color"]["by_recency"]


def test_memory_of_a_question_without_an_answer_here_has_no_points(c):
    sid, _ = new_session(c, seed=3, level="color", agent="audited")
    objects = c.app.state.manager.get(sid).snapshot().objects
    agent = c.app.state.manager.get(sid).agent
    absent = next(s for s in agent.env_config.shape_kinds if all(o.shape != s for o in objects))
    m = c.get(f"/api/sessions/{sid}/memory", params={"question": f"What is the color of the {absent}?"}).json()
    assert m["points"] == [] and m["ground_truth"] is None and "no" in m["no_answer"]


def test_memory_refuses_bad_questions_and_other_sessions(c):
    sid, headers = new_session(c, seed=3, agent="audited")
    url = f"/api/sessions/{sid}/memory"
    r = c.get(url, params={"question": "What is the color of the blorp?"})
    assert r.status_code == 422 and "blorp" in r.json()["detail"]["unknown_words"]
    assert c.get(url).status_code == 422  # no question
    gone = c.get("/api/sessions/nope/memory", params={"question": "What is the color of the chair?"}, headers=headers)
    assert gone.status_code == 404
    other = c.get(url, params={"question": "What is the color of the chair?"}, headers={TOKEN_HEADER: "not-its"})
    assert other.status_code == 403
    c.send_tokens = False
    try:
        assert c.get(url, params={"question": "What is the color of the chair?"}).status_code == 401
    finally:
        c.send_tokens = True


# ---------------------------------------------------------------------- the refit over each level's own answers
def test_a_level_whose_confidence_ranks_nothing_is_calibrated_only_over_its_own_answers():
    """Four possible answers, a top answer right a quarter of the time whatever its logit says: no temperature over
    every answer reads 25%, the level's own answers at a large temperature do."""
    agent = checkpoint_agent(CHECKPOINT)
    counts = agent.level_answers("count_shape")
    g = torch.Generator().manual_seed(0)
    n = 4000
    logits = torch.randn(n, len(counts), generator=g, dtype=torch.float64) * 3
    logits[:, counts] += 4  # the probe knows it is a count question, not which count
    truth = torch.from_numpy(np.flatnonzero(counts.numpy()))[torch.randint(0, 4, (n,), generator=g)]
    levels = np.full(n, "count_shape")
    t, held_out, folds = refit(agent, "online", logits, truth, levels)
    assert t.answer_mask and len(folds["count_shape"]) == 2
    hits = (held_out.argmax(-1) == truth).tolist()
    masked = calibration(held_out.max(-1).values.tolist(), hits)["ece"]
    best_unmasked = min(
        calibration((logits / s).softmax(-1).max(-1).values.tolist(), (logits.argmax(-1) == truth).tolist())["ece"]
        for s in (0.5, 1, 2, 5, 20, 100)
    )
    assert masked < 0.03 < best_unmasked
    assert held_out[:, ~counts].abs().max() == 0  # no mass on an answer a count question cannot have


def test_served_probabilities_mask_only_where_the_calibration_says_so():
    agent = checkpoint_agent(CHECKPOINT)
    logits = torch.randn(3, len(agent.vocab.answers), dtype=torch.float64)
    levels = ["existence_shape", "color", None]
    agent.temperatures = Temperatures(2.0, {"color": 1.5}, answer_mask=True)
    p = agent.served_probabilities(logits, levels, "online")
    yes_no = agent.level_answers("existence_shape")
    assert int(yes_no.sum()) == 2 and p[0, ~yes_no].abs().max() == 0 and p[0].sum() == pytest.approx(1.0)
    assert p[1].argmax() == logits[1].masked_fill(~agent.level_answers("color"), float("-inf")).argmax()
    assert torch.allclose(p[2], (logits[2] / 2.0).softmax(-1))  # no template question: every answer, pooled T
    agent.temperatures = Temperatures(2.0, {"color": 1.5})
    assert torch.allclose(agent.served_probabilities(logits, levels, "online")[1], (logits[1] / 1.5).softmax(-1))


def test_recalibrate_refits_writes_and_rescores_the_audit(tmp_path):
    folder, _ = audited_checkpoint(tmp_path)
    rescored = recalibrate(folder, tmp_path / "logits.npz", write=True)
    for probe in ("online", "posthoc"):
        written = online_temperatures(folder) if probe == "online" else posthoc_temperatures(folder / "posthoc")
        assert written.answer_mask and set(written.levels) == set(LEVELS)
        r = rescored["probes"][probe]
        assert r["answer_mask"] == "level" and r["previous"]["color"]["n"] == CONFIG.episodes
        for f in r["failures"]:  # replayed as a session plays them: its question and step read again
            assert f["question"] and f["step"] == 49
    on_disk = json.loads((folder / "audit.json").read_text())
    assert on_disk["recalibration"]["check"].startswith("2-fold cross-fit")
    agent = checkpoint_agent(folder)  # serves the refit: the audit's figures are at its temperatures now
    assert agent.posthoc.calibration_source.startswith("audit.json") and "cross-fit" in agent.posthoc.calibration_source

"""End-to-end supervised QA on scripted-explorer episodes (lab.diagnostics.supervised)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import safetensors.torch
import torch

from agents import probe as probe_module
from agents.probing.posthoc import build_questions
from env.config import PRESETS as ENV_PRESETS
from env.questions import LEVELS, QuestionConfig
from lab.diagnostics import episodes as episodes_mod
from lab.diagnostics import supervised

pytestmark = pytest.mark.usefixtures("one_thread")

STEPS = 8
TINY_ROOM = replace(ENV_PRESETS["cpu10"], episode_steps=STEPS)


@pytest.fixture(scope="module")
def episodes() -> episodes_mod.Episodes:
    return episodes_mod.collect_episodes(TINY_ROOM, list(range(10)), explorer_seed=0)


def _tiny_run(preset: str, updates: int) -> supervised.SupervisedConfig:
    return supervised.SupervisedConfig(
        env_preset=preset,
        train_episodes=12,
        test_episodes=6,
        updates=updates,
        rooms_per_update=4,
        pairs_per_level=4,
        eval_every=2,
        curve_rooms=6,
    )


@pytest.fixture()
def tiny_preset(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setitem(supervised.ENV_PRESETS, "tiny", TINY_ROOM)
    return "tiny"


def test_collected_episodes_line_frames_up_with_the_actions_before_them(episodes: episodes_mod.Episodes) -> None:
    n = len(episodes.objects)
    assert episodes.frames.shape == (n, STEPS, TINY_ROOM.height, TINY_ROOM.width, 3)
    assert episodes.frames.dtype == np.uint8 and episodes.frames.any()
    assert (episodes.prev_action[:, 0] == 0).all() and (episodes.prev_reward[:, 0] == 0).all()
    assert episodes.prev_action[:, 1:].any()  # the explorer acted
    assert all(len(objs) >= TINY_ROOM.min_objects for objs in episodes.objects)
    # Replaying the same seeds gives the same episodes: the explorer is seeded per room.
    again = episodes_mod.collect_episodes(TINY_ROOM, episodes.seeds[:2], explorer_seed=0)
    assert np.array_equal(again.frames, episodes.frames[:2])
    assert np.array_equal(again.prev_action, episodes.prev_action[:2])


def test_fast_final_state_equals_the_agents_own_unroll(episodes: episodes_mod.Episodes) -> None:
    cfg = supervised.SupervisedConfig(train_episodes=10, test_episodes=1, rooms_per_update=4)
    model, _ = supervised.build_model(cfg)
    rows = torch.tensor([0, 3, 5])
    h, c = supervised.final_states(model, episodes, rows, blind=False)
    notdone = torch.ones(STEPS, 3, dtype=torch.bool)
    notdone[0] = False
    ref = model.agent(
        torch.from_numpy(episodes.frames[rows.numpy()]).transpose(0, 1),
        torch.from_numpy(episodes.prev_action[rows.numpy()]).T,
        torch.from_numpy(episodes.prev_reward[rows.numpy()]).T,
        notdone,
    )
    torch.testing.assert_close(h, ref.final_state.h, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(c, ref.final_state.c, rtol=1e-5, atol=1e-6)
    # Blind: the frames do not matter.
    other = episodes_mod.Episodes(**{**vars(episodes), "frames": 255 - episodes.frames})
    hb, _ = supervised.final_states(model, episodes, rows, blind=True)
    hb2, _ = supervised.final_states(model, other, rows, blind=True)
    torch.testing.assert_close(hb, hb2)
    assert not torch.allclose(hb, h)


def test_the_qa_loss_reaches_the_encoder(episodes: episodes_mod.Episodes) -> None:
    cfg = supervised.SupervisedConfig(train_episodes=10, test_episodes=1, rooms_per_update=4)
    model, env_cfg = supervised.build_model(cfg)
    qcfg = QuestionConfig.for_env(env_cfg)
    probe = supervised.build_probe(model, qcfg, cfg)
    assert probe.cfg.stop_gradient is False
    qset = build_questions(episodes.objects, qcfg, LEVELS, np.random.default_rng(0))
    index = supervised.PairIndex(qset, len(episodes.objects))
    rooms = np.array([1, 2, 7])
    position, tokens, answers = index.batch(rooms, 4, np.random.default_rng(0))
    h, c = supervised.final_states(model, episodes, torch.from_numpy(rooms), blind=False)
    torch.nn.functional.cross_entropy(probe((h[:, position], c[:, position]), tokens), answers).backward()
    grads = [p.grad for p in model.agent.encoder.parameters()]
    assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0


def test_mean_memory_reads_the_averaged_frames(episodes: episodes_mod.Episodes) -> None:
    cfg = supervised.SupervisedConfig(train_episodes=10, test_episodes=1, rooms_per_update=4, memory="mean")
    model, _ = supervised.build_model(cfg)
    rows = torch.tensor([0, 1])
    h, c = supervised.final_states(model, episodes, rows, blind=False)
    layers, hidden = model.agent.core.num_layers, model.agent.core.hidden_size
    assert h.shape == c.shape == (layers, 2, hidden)
    # The order of the frames does not matter (a mean), the frames do.
    flipped = episodes_mod.Episodes(**{**vars(episodes), "frames": episodes.frames[:, ::-1].copy()})
    h2, c2 = supervised.final_states(model, flipped, rows, blind=False)
    torch.testing.assert_close(h, h2, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(c, c2, rtol=1e-4, atol=1e-5)
    hb, _ = supervised.final_states(model, episodes, rows, blind=True)
    assert not torch.allclose(hb, h)
    with pytest.raises(ValueError, match="memory"):
        supervised.SupervisedConfig(train_episodes=60, memory="gru")


def test_pair_index_asks_only_about_the_updates_rooms(episodes: episodes_mod.Episodes) -> None:
    qcfg = QuestionConfig.for_env(TINY_ROOM)
    qset = build_questions(episodes.objects, qcfg, LEVELS, np.random.default_rng(0))
    index = supervised.PairIndex(qset, len(episodes.objects))
    rooms = np.array([2, 4, 9])
    position, tokens, answers = index.batch(rooms, per_level=3, rng=np.random.default_rng(1))
    assert len(position) == len(tokens) == len(answers) > 0
    assert set(position.tolist()) <= {0, 1, 2}
    # Each returned pair is one of its room's own pairs: find it among that room's (tokens, answer).
    own = {
        (int(r), tuple(t.tolist()), int(a))
        for lv in qset.answers
        for r, t, a in zip(qset.room[lv], qset.tokens[lv], qset.answers[lv], strict=True)
    }
    for p, t, a in zip(position, tokens, answers, strict=True):
        assert (int(rooms[p]), tuple(t.tolist()), int(a)) in own
    # At most per_level pairs of each level.
    assert len(position) <= 3 * len(qset.answers)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("updates", 0, "updates"),
        ("rooms_per_update", 61, "exceeds train_episodes"),
        ("learning_rate", 0.0, "learning_rate"),
        ("env_preset", "nope", "unknown env preset"),
        ("head_preset", "nope", "unknown head_preset 'nope'; choose one of"),
    ],
)
def test_bad_configs_say_what_to_fix(field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        supervised.SupervisedConfig(train_episodes=60, **{field: value})


def test_a_short_run_writes_its_report_curve_and_weights(tiny_preset: str, tmp_path) -> None:
    result = supervised.run(_tiny_run(tiny_preset, 4), tmp_path)
    assert {"overall", "curve", "explorer_return", "config", "env_config"} <= set(result)
    assert [p["update"] for p in result["curve"]] == [2, 4]
    assert 0.0 <= result["overall"]["accuracy"] <= 1.0 and result["overall"]["n"] > 0
    assert result["env_config"]["episode_steps"] == STEPS
    for name in ("metrics.jsonl", "curve.png", "result.json", "model.safetensors", "probe.safetensors"):
        assert (tmp_path / name).stat().st_size > 0
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["update"] for r in rows] == [1, 2, 3, 4] and "heldout" in rows[1]
    assert "overall" in supervised.format_report(result)


def test_a_finished_run_loads_back_its_trained_network(tiny_preset: str, tmp_path) -> None:
    """``load_network`` gives the weights the run saved (not a fresh build), and the readout's ``--reader RUN``
    reads with that network; a folder without the weights is a clear error."""
    from lab.diagnostics.readout import _reader

    supervised.run(_tiny_run(tiny_preset, 2), tmp_path)
    cfg, model, env_cfg = supervised.load_network(tmp_path)
    saved = safetensors.torch.load_file(tmp_path / "model.safetensors")
    assert set(saved) == set(model.state_dict()) and not model.training
    assert all(torch.equal(v, saved[k]) for k, v in model.state_dict().items())
    assert cfg.updates == 2 and env_cfg.episode_steps == STEPS
    fresh = supervised.build_model(replace(cfg, seed=cfg.seed + 1))[0]
    assert not all(torch.equal(v, fresh.state_dict()[k]) for k, v in model.state_dict().items())
    reader = _reader(str(tmp_path), "the acting checkpoint", env_cfg)
    assert all(torch.equal(v, model.agent.state_dict()[k]) for k, v in reader.state_dict().items())
    (tmp_path / "model.safetensors").unlink()
    with pytest.raises(ValueError, match="no model.safetensors"):
        supervised.load_network(tmp_path)


@pytest.mark.parametrize(("flag", "valid"), [("--room", "distinct_small"), ("--preset", "cpu_distinct")])
def test_the_cli_rejects_a_bad_room_or_preset_with_the_valid_names(flag: str, valid: str, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        supervised.main([flag, "nope"])
    assert e.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"argument {flag}: invalid choice: 'nope'" in error and valid in error


@pytest.mark.parametrize("objective", ["qa", "simcore"])
def test_a_killed_run_resumes_exactly(
    tiny_preset: str, tmp_path, monkeypatch: pytest.MonkeyPatch, objective: str
) -> None:
    cfg = replace(_tiny_run(tiny_preset, 5), objective=objective)
    straight = supervised.run(cfg, tmp_path / "straight")
    real_loss, calls = probe_module.qa_loss, {"n": 0}  # the update loop is agents.probe.train_qa

    def dies_at_the_fourth_update(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt  # the session ends mid-update
        return real_loss(*args, **kwargs)

    killed = tmp_path / "killed"
    monkeypatch.setattr(probe_module, "qa_loss", dies_at_the_fourth_update)
    with pytest.raises(KeyboardInterrupt):
        supervised.run(cfg, killed, checkpoint_seconds=0.0)
    monkeypatch.setattr(probe_module, "qa_loss", real_loss)
    with (killed / "metrics.jsonl").open("a") as f:
        f.write('{"update": 4, "lo')  # a row cut short by the kill
    resumed = supervised.run(cfg, killed, resume=True)
    assert resumed["resumed_at_update"] == 3
    weights = ("model.safetensors", "probe.safetensors") + (("head.safetensors",) if objective == "simcore" else ())
    for name in weights:  # the head's GECO statistics included
        a = safetensors.torch.load_file(tmp_path / "straight" / name)
        b = safetensors.torch.load_file(killed / name)
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name
    assert resumed["curve"] == straight["curve"] and resumed["overall"] == straight["overall"]
    rows = [json.loads(line) for line in (killed / "metrics.jsonl").read_text().splitlines()]
    want = [json.loads(line) for line in (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()]
    assert rows == want


def test_resume_refuses_another_runs_state(tiny_preset: str, tmp_path) -> None:
    with pytest.raises(supervised.ResumeError, match="no resume file"):
        supervised.run(_tiny_run(tiny_preset, 2), tmp_path, resume=True)
    supervised.run(_tiny_run(tiny_preset, 2), tmp_path)
    other = replace(_tiny_run(tiny_preset, 2), learning_rate=3e-3)
    with pytest.raises(supervised.ResumeError, match="learning_rate: saved 0.001, now 0.003"):
        supervised.run(other, tmp_path, resume=True)
    # A finished run extends with more updates; one past them says to ask for more.
    assert supervised.run(_tiny_run(tiny_preset, 3), tmp_path, resume=True)["resumed_at_update"] == 2
    with pytest.raises(supervised.ResumeError, match="past --updates 2"):
        supervised.run(_tiny_run(tiny_preset, 2), tmp_path, resume=True)
    (tmp_path / supervised.RESUME_FILE).write_bytes(b"\x00" * 10)
    with pytest.raises(supervised.ResumeError, match="truncated or corrupted"):
        supervised.run(_tiny_run(tiny_preset, 4), tmp_path, resume=True)


def test_the_simcore_objective_trains_the_network_and_probes_it_detached(tiny_preset: str, tmp_path) -> None:
    cfg = replace(_tiny_run(tiny_preset, 3), objective="simcore", kappa=0.01, overshoot=3)
    model, env_cfg = supervised.build_model(cfg)
    head = supervised.build_head(cfg, env_cfg)
    assert head is not None and head.simcore.cfg.kappa == 0.01 and head.simulation.cfg.overshoot == 3
    assert supervised.build_head(_tiny_run(tiny_preset, 3), env_cfg) is None
    episodes = episodes_mod.collect_episodes(TINY_ROOM, [0, 1, 2], explorer_seed=0)
    loss, h, c, metrics = supervised.predictive_loss(model, head, episodes, np.array([0, 2]))
    loss.backward()
    encoder = [p.grad for p in model.agent.encoder.parameters()]
    assert all(g is not None and g.abs().sum() > 0 for g in encoder)  # the predictive loss reaches the encoder
    assert h.shape == (2, 2, model.agent.core.hidden_size) and set(metrics) == {
        "simcore_err",
        "simcore_kl",
        "simcore_lambda",
    }
    result = supervised.run(cfg, tmp_path)
    assert result["geco"]["kappa"] == 0.01 and result["prediction"]["overall"]["n"] > 0
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert all("simcore_err" in r for r in rows) and (tmp_path / "head.safetensors").stat().st_size > 0
    assert "state gain" in supervised.format_report(result) and (tmp_path / "curve.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"objective": "dreams"}, "objective must be one of"),
        ({"objective": "simcore", "memory": "mean"}, "use memory lstm"),
        ({"kappa": 0.01}, r"\['kappa'\] only apply to objective simcore"),
    ],
)
def test_simcore_objective_configs_say_what_to_fix(overrides: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        supervised.SupervisedConfig(train_episodes=60, **overrides)


def test_the_head_is_built_from_its_own_preset_not_the_networks() -> None:
    env_cfg = ENV_PRESETS["distinct_small"]
    default = supervised.build_head(
        supervised.SupervisedConfig(objective="simcore", train_preset="cpu_distinct"), env_cfg
    )
    assert default.simcore.cfg.lambda_max == 1e6 and default.normalise  # the cpu head, whatever train_preset says
    distinct = supervised.build_head(
        supervised.SupervisedConfig(objective="simcore", head_preset="cpu_distinct", lambda_max=50.0), env_cfg
    )
    assert distinct.simcore.cfg.lambda_max == 50.0 and not distinct.normalise  # its own preset, then the overrides
    assert supervised.build_head(supervised.SupervisedConfig(objective="frozen"), env_cfg) is None


def test_the_frozen_control_trains_only_the_probe(tiny_preset: str, tmp_path) -> None:
    cfg = replace(_tiny_run(tiny_preset, 3), objective="frozen")
    initial, _ = supervised.build_model(cfg)  # the same seed builds the same initial weights
    supervised.run(cfg, tmp_path)
    trained = safetensors.torch.load_file(tmp_path / "model.safetensors")
    assert all(torch.equal(trained[k], v) for k, v in initial.state_dict().items())
    probe = safetensors.torch.load_file(tmp_path / "probe.safetensors")
    fresh = supervised.build_probe(initial, QuestionConfig.for_env(TINY_ROOM), cfg).state_dict()
    assert any(not torch.equal(probe[k], v) for k, v in fresh.items())


# ----------------------------------------------------------------------------- dense questions, seen objects
@pytest.fixture(scope="module")
def seen_episodes() -> episodes_mod.Episodes:
    room = replace(ENV_PRESETS["distinct_small"], episode_steps=12)
    return episodes_mod.collect_episodes(room, list(range(8)), explorer_seed=0, visibility=True)


def _seen_pairs(episodes: episodes_mod.Episodes) -> supervised.PairIndex:
    """The question pairs of the 8 seen-tracked rooms, per level, with the step by which each was seen."""
    qset = build_questions(
        episodes.objects,
        QuestionConfig.for_env(ENV_PRESETS["distinct_small"]),
        LEVELS,
        np.random.default_rng(0),
        seen_step=episodes.seen_step,
    )
    return supervised.PairIndex(qset, 8)


def test_visibility_records_when_each_object_was_first_seen(seen_episodes: episodes_mod.Episodes) -> None:
    steps = seen_episodes.frames.shape[1]
    seen = seen_episodes.seen_step
    assert seen is not None and seen.shape == (8, ENV_PRESETS["distinct_small"].max_objects)
    assert ((seen >= 0) & (seen <= steps)).all()
    for i, objects in enumerate(seen_episodes.objects):
        assert (seen[i, len(objects) :] == steps).all()  # empty slots are never seen
    assert (seen < steps).any()  # the opening scan sees something in 12 steps
    assert seen_episodes.first(3).seen_step.shape[0] == 3


def test_each_pair_is_seen_by_the_last_of_its_objects(seen_episodes: episodes_mod.Episodes) -> None:
    room = ENV_PRESETS["distinct_small"]
    qset = build_questions(
        seen_episodes.objects,
        QuestionConfig.for_env(room),
        LEVELS,
        np.random.default_rng(0),
        seen_step=seen_episodes.seen_step,
    )
    assert qset.seen_by is not None
    checked = 0
    for lv in qset.seen_by:
        for k in range(len(qset.seen_by[lv])):
            r = int(qset.room[lv][k])
            steps = seen_episodes.seen_step[r, : len(seen_episodes.objects[r])]
            by = int(qset.seen_by[lv][k])
            if lv in ("count_shape", "count_color", "existence_shape", "compare_n_color", "compare_n_shape"):
                assert by == int(steps.max())  # room-wide: the last object seen
            else:
                assert int(steps.min()) <= by <= int(steps.max())  # one object, or the anchor and its kind
            checked += 1
    assert checked > 0


def test_dense_questions_are_asked_after_their_objects_were_seen(seen_episodes: episodes_mod.Episodes) -> None:
    cfg = supervised.SupervisedConfig(
        env_preset="distinct_small", train_preset="cpu_distinct", dense=True, train_episodes=8, rooms_per_update=4
    )
    model, _ = supervised.build_model(cfg)
    pairs = _seen_pairs(seen_episodes)
    rooms = np.array([0, 2, 5, 7])
    rng = np.random.default_rng(3)
    position, _, _, seen_by = pairs.batch(rooms, cfg.pairs_per_level, np.random.default_rng(3), with_seen=True)
    batch = supervised.dense_batch(model, seen_episodes, pairs, rooms, cfg, rng)
    steps = seen_episodes.frames.shape[1]
    assert len(batch.answers) == int((seen_by < steps).sum())  # never-seen questions are not asked
    h, c = batch.state
    assert h.shape == (2, len(batch.answers), 256) and h.requires_grad  # the QA loss trains the network
    assert batch.info["asked_step"] >= float(seen_by[seen_by < steps].float().mean()) - 1e-6


def test_dense_needs_the_lstm_and_the_qa_objective() -> None:
    with pytest.raises(ValueError, match="dense"):
        supervised.SupervisedConfig(dense=True, memory="mean")


def test_the_agent_can_learn_at_its_own_rate(tiny_preset: str, tmp_path) -> None:
    """agent_learning_rate sets the network's Adam group apart from the probe's (the core saturates at 1e-3)."""
    import lab.diagnostics.supervised as sup

    seen: list[list[float]] = []
    real = torch.optim.Adam

    def spy(groups, lr):
        opt = real(groups, lr=lr)
        seen.append([g["lr"] for g in opt.param_groups])
        return opt

    cfg = replace(_tiny_run(tiny_preset, 1), agent_learning_rate=1e-4)
    try:
        sup.torch.optim.Adam = spy
        sup.run(cfg)
    finally:
        sup.torch.optim.Adam = real
    assert seen == [[1e-4, 1e-3]]
    with pytest.raises(ValueError, match="agent_learning_rate"):
        replace(cfg, agent_learning_rate=0.0)


def test_each_question_is_asked_at_several_steps_after_its_objects_were_seen(
    seen_episodes: episodes_mod.Episodes,
) -> None:
    """asks_per_question copies every kept question, each copy at its own step at or after its seen step."""
    pairs = _seen_pairs(seen_episodes)
    rooms = np.array([0, 2, 5, 7])
    one = supervised.SupervisedConfig(
        env_preset="distinct_small", train_preset="cpu_distinct", dense=True, train_episodes=8, rooms_per_update=4
    )
    three = replace(one, asks_per_question=3)
    model, _ = supervised.build_model(one)
    single = supervised.dense_batch(model, seen_episodes, pairs, rooms, one, np.random.default_rng(3))
    triple = supervised.dense_batch(model, seen_episodes, pairs, rooms, three, np.random.default_rng(3))
    n = len(single.answers)
    assert n > 0 and len(triple.answers) == 3 * n
    assert torch.equal(triple.answers, single.answers.repeat(3))  # the same questions, three times
    assert torch.equal(triple.questions, single.questions.repeat(3, 1))
    # The copies read different steps: their states differ somewhere.
    h = triple.state[0]
    assert not torch.allclose(h[:, :n], h[:, n : 2 * n])
    steps = seen_episodes.frames.shape[1]
    seen_by = torch.tensor([0, 3, steps - 1] * 200)
    ask = supervised.ask_steps(seen_by, steps, np.random.default_rng(0))
    assert ((ask >= seen_by) & (ask < steps)).all()
    assert (ask[seen_by == 0] == 0).any() and (ask[seen_by == 0] == steps - 1).any()  # the whole range is drawn
    with pytest.raises(ValueError, match="asks_per_question"):
        replace(one, dense=False, asks_per_question=2)


def test_a_frozen_encoder_keeps_its_weights_and_a_pretrained_one_moves(tiny_preset: str, tmp_path) -> None:
    """freeze_encoder leaves the encoder as built while the core learns; encoder_pretrain_updates changes it first."""
    cfg = replace(_tiny_run(tiny_preset, 2), freeze_encoder=True)
    initial, _ = supervised.build_model(cfg)
    supervised.run(cfg, tmp_path / "frozen")
    trained = safetensors.torch.load_file(tmp_path / "frozen" / "model.safetensors")
    start = initial.state_dict()
    for k, v in trained.items():
        same = torch.equal(v, start[k])
        assert same if k.startswith(("agent.encoder.", "agent.embedding_norm.")) else True
    assert not torch.equal(trained["agent.core.lstm.weight_ih_l0"], start["agent.core.lstm.weight_ih_l0"])
    result = supervised.run(replace(cfg, encoder_pretrain_updates=3), tmp_path / "pretrained")
    pre = result["encoder_pretrain"]
    assert pre["updates"] == 3 and pre["train_frames"] > 0 and 0 <= pre["held_out"]["shape"] <= 1
    moved = safetensors.torch.load_file(tmp_path / "pretrained" / "model.safetensors")
    assert not torch.equal(moved["agent.encoder.fc.weight"], start["agent.encoder.fc.weight"])
    assert "encoder pretrained" in supervised.format_report(result)
    with pytest.raises(ValueError, match="freeze_encoder"):
        replace(cfg, objective="frozen")
    with pytest.raises(ValueError, match="probe_after"):
        replace(cfg, objective="simcore")


def test_a_frozen_encoders_embeddings_computed_once_give_the_same_batch(seen_episodes: episodes_mod.Episodes) -> None:
    """embed_episodes: the dense batch and the final states read from the embeddings equal those read from the frames
    (the frozen encoder's embedding is the same at every update), and the reader says it reads embeddings."""
    pairs = _seen_pairs(seen_episodes)
    rooms = np.array([1, 4, 6])
    cfg = supervised.SupervisedConfig(
        env_preset="distinct_small",
        train_preset="cpu_distinct",
        dense=True,
        train_episodes=8,
        rooms_per_update=3,
        asks_per_question=2,
    )
    model, _ = supervised.build_model(cfg)
    model.eval()
    with torch.no_grad():
        frames = supervised.dense_batch(model, seen_episodes, pairs, rooms, cfg, np.random.default_rng(5))
        final = supervised.final_states(model, seen_episodes, torch.from_numpy(rooms), blind=False)
    embedded = supervised.embed_episodes(model, seen_episodes)
    assert model.embedded and embedded.frames.shape == (*seen_episodes.frames.shape[:2], model.agent.cfg.embedding_size)
    assert embedded.frames.dtype == np.float32 and seen_episodes.frames.dtype == np.uint8  # the original is kept
    with torch.no_grad():
        fast = supervised.dense_batch(model, embedded, pairs, rooms, cfg, np.random.default_rng(5))
        fast_final = supervised.final_states(model, embedded, torch.from_numpy(rooms), blind=False)
    assert torch.equal(fast.answers, frames.answers) and len(fast.answers) > 0
    for a, b in zip((*fast.state, *fast_final), (*frames.state, *final), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def test_binding_errors_tell_another_objects_colour_from_a_colour_not_in_the_room() -> None:
    """A probe that answers "blue" for every colour question: right about the blue plate; wrong about the football
    with the colour of the room's other object (a binding error); wrong about the lamp with a colour the room lacks."""
    from types import SimpleNamespace

    from agents.probing.posthoc import QuestionSet
    from env.questions.vocab import vocabulary

    entries = vocabulary(QuestionConfig().count_values).entries
    ids = {e: i for i, e in enumerate(entries)}
    rooms = [
        [SimpleNamespace(color="red", shape="football"), SimpleNamespace(color="blue", shape="plate")],
        [SimpleNamespace(color="green", shape="table lamp"), SimpleNamespace(color="red", shape="keyboard")],
    ]
    qset = QuestionSet(
        room={"color": torch.tensor([0, 0, 1])},
        tokens={"color": torch.zeros(3, 15, dtype=torch.long)},
        answers={"color": torch.tensor([ids["red"], ids["blue"], ids["green"]])},
        texts={"color": ["a", "b", "c"]},
    )

    class AlwaysBlue(torch.nn.Module):
        def forward(self, state, questions):
            logits = torch.zeros(len(questions), len(entries))
            logits[:, ids["blue"]] = 1.0
            return logits

    states = SimpleNamespace(h=torch.zeros(2, 2, 4), c=torch.zeros(2, 2, 4))
    out = supervised.binding_errors(AlwaysBlue(), states, qset, rooms, entries)
    assert set(out) == {"color"}
    b = out["color"]
    assert (b["n"], b["wrong"], b["another_object"]) == (3, 2, 1)
    assert b["share"] == 0.5 and abs(b["accuracy"] - 1 / 3) < 1e-9 and b["guess_among_room"] == 0.5

"""The batched rollout (agents.rollout) and the post-hoc probe on recorded states (agents.probing.posthoc)."""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import safetensors.torch
import torch

from agents.checkpoint import CheckpointError
from agents.loading import load_agent
from agents.nets import LSTMAgent
from agents.probing import evaluate, posthoc, saved_probe
from agents.rollout import rollout
from agents.training.train import build_run, save
from env import COLORS, SHAPES
from env.config import preset as env_preset
from env.questions import QuestionConfig
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv
from env.scene import ObjectSpec, footprint_radius
from tests.agents.helpers import TINY_NET, EndsEarly, small_config

EPISODE_STEPS = 6


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def model() -> LSTMAgent:
    torch.manual_seed(0)
    return LSTMAgent(TINY_NET, 36, 48).eval()


@pytest.fixture
def rooms():
    made: list[RoomEnv] = []

    def factory(n: int, **overrides) -> list[RoomEnv]:
        made.extend(RoomEnv(env_preset("cpu", episode_steps=EPISODE_STEPS, **overrides)) for _ in range(n))
        return made[-n:]

    yield factory
    for room in made:
        room.close()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run folder with one checkpoint of an untrained tiny lstm run with questions (made in-process)."""
    out = tmp_path_factory.mktemp("posthoc-run")
    save(build_run(small_config("lstm", out), resume=False))
    return out


# ----------------------------------------------------------------------------- rollout
def test_batched_rollout_matches_one_room_at_a_time(model: LSTMAgent, rooms) -> None:
    seeds = [11, 12, 13, 14, 15]  # chunks of 3 and 2
    batched = rollout(model, rooms(3), seeds, greedy=True)
    single = rollout(model, rooms(1), seeds, greedy=True)
    assert batched.h.shape == (5, TINY_NET.lstm_layers, TINY_NET.lstm_size) == batched.c.shape
    torch.testing.assert_close(batched.h, single.h, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(batched.c, single.c, atol=1e-5, rtol=1e-5)
    assert batched.lengths.tolist() == [EPISODE_STEPS] * 5
    np.testing.assert_allclose(batched.returns, single.returns)
    assert batched.objects == single.objects and batched.seeds == seeds
    assert len({tuple(o.shape for o in objs) for objs in batched.objects}) > 1  # the seeds give different rooms
    assert batched.questions is None and batched.step_h is None


def test_rollout_keeps_the_state_that_consumed_each_episodes_last_frame(model: LSTMAgent, rooms) -> None:
    envs = [EndsEarly(room) for room in rooms(3)]
    steps = (0, 2, 3, 4, 5)
    done = rollout(model, envs, [0, 1, 2, 4], record_steps=steps, generator=torch.Generator().manual_seed(0))
    assert done.lengths.tolist() == [3, 4, 5, 4]  # terminated rooms drop out of the batch, the others go on
    assert done.step_h is not None and done.step_c is not None
    for i, length in enumerate(done.lengths.tolist()):
        last = steps.index(length - 1)
        torch.testing.assert_close(done.step_h[i, last], done.h[i], atol=0, rtol=0)
        torch.testing.assert_close(done.step_c[i, last], done.c[i], atol=0, rtol=0)
        for s, t in enumerate(steps):
            assert bool(torch.isnan(done.step_h[i, s]).all()) == (t >= length)
    with pytest.raises(ValueError, match="distinct"):
        rollout(model, envs, [0], record_steps=(1, 1))


def test_a_reader_consumes_what_the_acting_agent_sees_and_leaves_its_actions_alone(model: LSTMAgent, rooms) -> None:
    envs = [EndsEarly(room) for room in rooms(3)]  # uneven lengths: rows leave the batch mid-chunk
    seeds, steps = [0, 1, 2, 4], (0, 2)
    own = rollout(model, envs, seeds, record_steps=steps, generator=torch.Generator().manual_seed(0))
    # the agent reading its own episodes: the same inputs reach the reader, so the same states
    same = rollout(model, envs, seeds, record_steps=steps, generator=torch.Generator().manual_seed(0), reader=model)
    torch.testing.assert_close(same.h, own.h, atol=0, rtol=0)
    torch.testing.assert_close(same.step_c, own.step_c, atol=0, rtol=0, equal_nan=True)
    torch.manual_seed(1)
    other = LSTMAgent(replace(TINY_NET, lstm_size=TINY_NET.lstm_size + 3), 36, 48).eval()
    read = rollout(model, envs, seeds, record_steps=steps, generator=torch.Generator().manual_seed(0), reader=other)
    assert read.lengths.tolist() == own.lengths.tolist() and read.objects == own.objects  # the actor's policy
    np.testing.assert_allclose(read.returns, own.returns)
    assert read.h.shape == (4, TINY_NET.lstm_layers, TINY_NET.lstm_size + 3)  # the reader's states are kept
    assert read.step_h is not None and read.step_h.shape[-1] == TINY_NET.lstm_size + 3
    # ... and they do not depend on which rows share the batch: greedy actions, three rooms at a time or one
    batched = rollout(model, envs, seeds, greedy=True, reader=other)
    single = rollout(model, envs[:1], seeds, greedy=True, reader=other)
    torch.testing.assert_close(batched.h, single.h, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(batched.h[..., : TINY_NET.lstm_size], rollout(model, envs, seeds, greedy=True).h)


def test_evaluation_answers_from_the_rollout_as_play_episode_does(run_dir: Path, rooms) -> None:
    agent = load_agent(run_dir, probe="trained")
    seeds = evaluate.eval_seeds(0, 0, 4)
    reference = QuestionWrapper(rooms(1)[0], levels=("color",))
    expected = [evaluate.play_episode(agent, reference, s, "color", None) for s in seeds]
    envs = [QuestionWrapper(room, levels=("color",)) for room in rooms(3)]
    done = rollout(agent.model, envs, seeds, options={"level": "color"}, greedy=True)
    assert done.levels == ["color"] * 4 and done.questions is not None and done.answer_ids is not None
    with torch.no_grad():
        answers = agent.probe(done.state, done.questions).argmax(-1)
    assert (answers == done.answer_ids).tolist() == expected


# ----------------------------------------------------------------------------- state files
def one_object_rooms(n: int, seed: int) -> posthoc.StateSet:
    """Rooms of one basketball whose colour is written one-hot into the state: a probe can read it."""
    colours = np.random.default_rng(seed).integers(len(COLORS), size=n)
    objects = [[ObjectSpec(SHAPES[0], COLORS[k], "medium", (2.0, 1.0), 0.0, 0.3)] for k in colours]
    h = torch.zeros(n, 1, 16)
    h[torch.arange(n), 0, torch.from_numpy(colours)] = 3.0
    return posthoc.StateSet(
        h, h.clone(), objects, list(range(seed * n, (seed + 1) * n)), [0.5] * n, env_preset("cpu"), {}
    )


def test_state_files_round_trip(tmp_path: Path) -> None:
    s = one_object_rooms(5, 0)
    path = posthoc.write_states(tmp_path / "s.safetensors", s.h, s.c, s.objects, s.env_cfg, {"kind": "mine"}, s.seeds)
    back = posthoc.read_states(path)
    assert torch.equal(back.h, s.h) and torch.equal(back.c, s.c)
    assert back.objects == s.objects and back.seeds == s.seeds and back.returns == [None] * 5
    assert back.env_cfg == s.env_cfg and back.agent == {"kind": "mine"}


def _write_raw(path: Path, h: torch.Tensor, episodes: list, **meta: str) -> Path:
    metadata = {"format": posthoc.STATES_FORMAT, "episodes": json.dumps(episodes), **meta}
    safetensors.torch.save_file({"h": h, "c": h.clone()}, str(path), metadata=metadata)
    return path


def test_a_hand_written_state_file_needs_only_shape_colour_size_position(tmp_path: Path) -> None:
    room = {"room": {"object_scale": 0.8}}
    episodes = [{"objects": [{"shape": "cushion", "color": "blue", "size": "large", "position": [1, 2]}]}]
    back = posthoc.read_states(_write_raw(tmp_path / "mine.safetensors", torch.zeros(1, 3, 4), episodes,
                                          env_config=json.dumps(room)))  # fmt: skip
    (obj,) = back.objects[0]
    assert obj.position == (1.0, 2.0) and obj.yaw == 0.0
    assert obj.radius == pytest.approx(footprint_radius("cushion", "large", back.env_cfg.room))
    assert back.seeds == [None] and back.env_cfg.room.object_scale == 0.8


@pytest.mark.parametrize(
    ("h", "episodes", "message"),
    [
        (torch.zeros(2, 1, 4), [{"objects": []}], "2 states but metadata lists 1 episodes"),
        (torch.zeros(1, 4), [{"objects": []}], r"h and c of one shape \[N, layers, hidden\]"),
        (torch.full((1, 1, 4), float("nan")), [{"objects": []}], "NaN"),
        (torch.zeros(1, 1, 4), [{"objects": [{"shape": "unicorn", "color": "red", "size": "small",
                                              "position": [0, 0]}]}], "episode 0: unknown shape 'unicorn'"),
        (torch.zeros(1, 1, 4), [{"objects": [{"shape": "cushion"}]}], "episode 0: an object needs shape, color"),
    ],
)  # fmt: skip
def test_bad_state_files_say_what_is_wrong(tmp_path: Path, h: torch.Tensor, episodes: list, message: str) -> None:
    with pytest.raises(posthoc.StatesFileError, match=message):
        posthoc.read_states(_write_raw(tmp_path / "bad.safetensors", h, episodes))


def test_truncated_or_foreign_files_are_state_file_errors(tmp_path: Path) -> None:
    s = one_object_rooms(3, 0)
    path = posthoc.write_states(tmp_path / "s.safetensors", s.h, s.c, s.objects, s.env_cfg, {})
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(posthoc.StatesFileError, match="truncated"):
        posthoc.read_states(path)
    safetensors.torch.save_file({"h": s.h, "c": s.c}, str(path), metadata={"format": "something/else"})
    with pytest.raises(posthoc.StatesFileError, match="format tag"):
        posthoc.read_states(path)
    with pytest.raises(posthoc.StatesFileError, match="no such state file"):
        posthoc.read_states(tmp_path / "absent.safetensors")


# ----------------------------------------------------------------------------- the probe
def test_the_probe_reads_what_the_state_holds_and_the_zero_control_does_not() -> None:
    cfg = posthoc.PosthocConfig(
        updates=80, batch_size=32, learning_rate=3e-3, decoding_steps=2, levels=("color",), compositional=False
    )
    result, probe = posthoc.probe_states(one_object_rooms(200, 0), one_object_rooms(100, 1), cfg)
    color = result["color"]
    assert color["n"] == 100 and color["train_pairs"] == 200 and color["ceiling"] == pytest.approx(0.1)
    assert color["accuracy"] >= 0.8 > 0.3 >= color["control"]["accuracy"]
    assert result["overall"]["accuracy"] == color["accuracy"] and result["mode"] == "many_questions"
    assert probe.cfg.decoder_layers == 1 and probe.cfg.decoder_hidden == 16


def test_questions_per_room_thins_the_training_pairs() -> None:
    s = one_object_rooms(3, 0)
    objects = [[*objs, replace(objs[0], shape=SHAPES[1], position=(3.0, 3.0))] for objs in s.objects]
    qcfg = QuestionConfig.for_env(s.env_cfg)
    every = posthoc.build_questions(objects, qcfg, ("color", "existence_shape"), np.random.default_rng(0))
    one = posthoc.build_questions(objects, qcfg, ("color", "existence_shape"), np.random.default_rng(0), per_room=1)
    assert len(every.answers["color"]) == 6  # two uniquely-shaped objects per room
    assert sum(len(a) for a in one.answers.values()) == 3


# ----------------------------------------------------------------------------- the command line
@pytest.fixture(scope="module")
def cli_run(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """``python -m agents.probe run`` on the tiny checkpoint, keeping its state files and saving the probe."""
    out = tmp_path_factory.mktemp("posthoc-cli")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        posthoc.main(["run", "--checkpoint", str(run_dir), "--train-episodes", "4", "--test-episodes", "3",
                     "--rollout-batch", "2", "--updates", "2", "--batch-size", "8", "--decoding-steps", "2",
                     "--keep", str(out), "--out", str(out / "probe"), "--json"])  # fmt: skip
    return json.loads(stdout.getvalue()), out


def test_run_collects_trains_and_reports_every_level_with_controls(cli_run: tuple[dict, Path]) -> None:
    result, _ = cli_run
    assert result["train_episodes"] == 4 and result["test_episodes"] == 3
    assert result["agent"]["kind"] == "lstm" and result["agent"]["policy"] == "sampled"
    scored = [lv for lv in posthoc.LEVELS if lv in result]
    assert scored and set(scored) | set(result["skipped_levels"]) == set(posthoc.LEVELS)
    for lv in scored + ["overall"]:
        r = result[lv]
        assert 0 <= r["accuracy"] <= 1 and r["n"] >= 1 and 0 < r["ceiling"] <= 1
        assert {"control", "online"} <= set(r)  # zero-state control, and the checkpoint's online probe
        assert r["seen"]["n"] <= r["n"]  # the questions about objects seen in the episode
    assert set(result["compositional"]) >= {"train", "test", "train_pairs"}
    assert set(result["final_loss"]) == {"probe", "control"}


def test_run_keeps_readable_state_files(cli_run: tuple[dict, Path], run_dir: Path) -> None:
    _, out = cli_run
    train = posthoc.read_states(out / "states_train.safetensors")
    test = posthoc.read_states(out / "states_test.safetensors")
    assert test.best_pixels is not None and test.best_pixels.shape == (3, test.env_cfg.max_objects)
    for objects, best in zip(test.objects, test.best_pixels, strict=True):
        assert (best[len(objects) :] == 0).all() and (best >= 0).all()
    assert train.h.shape == (4, TINY_NET.lstm_layers, TINY_NET.lstm_size) and test.h.shape[0] == 3
    assert not set(train.seeds) & set(test.seeds) and min(train.seeds) >= evaluate.EVAL_SEED_OFFSET
    assert all(2 <= len(objs) <= 6 for objs in train.objects)
    assert train.env_cfg.episode_steps == 100 and train.agent["checkpoint"].startswith(str(run_dir))


def test_the_saved_probe_loads_and_answers_as_trained(cli_run: tuple[dict, Path]) -> None:
    _, out = cli_run
    probe = saved_probe.load_probe(out / "probe")
    assert json.loads((out / "probe" / "config.json").read_text())["probe"]["decoding_steps"] == 2
    test = posthoc.read_states(out / "states_test.safetensors")
    q = torch.ones(3, 15, dtype=torch.long)
    logits = probe((test.h.transpose(0, 1), test.c.transpose(0, 1)), q)
    assert logits.shape == (3, probe.cfg.vocab_size) and torch.isfinite(logits).all()
    (out / "probe" / "probe.safetensors").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="not a saved post-hoc probe"):
        saved_probe.load_probe(out / "probe")


def test_train_on_state_files_and_clear_errors(
    cli_run: tuple[dict, Path], run_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, out = cli_run
    train, test = str(out / "states_train.safetensors"), str(out / "states_test.safetensors")
    posthoc.main(["train", "--train", train, "--test", test, "--updates", "1", "--decoding-steps", "1",
                 "--levels", "color,existence_shape", "--control", "none", "--no-compositional",
                 "--online-probe", str(run_dir)])  # fmt: skip
    table = capsys.readouterr().out
    assert "existence_shape" in table and "overall" in table and "count_shape" not in table
    assert "online" in table.splitlines()[0] and "control" not in table
    with pytest.raises(SystemExit, match="error: .*no such state file"):
        posthoc.main(["train", "--train", train, "--test", str(out / "nope.safetensors")])
    with pytest.raises(SystemExit, match="error: .*no such checkpoint"):
        posthoc.main(["collect", "--checkpoint", str(out / "nothing"), "--episodes", "1", "--out", str(out / "x")])


def test_state_statistics_flag_a_collapsed_state() -> None:
    import torch

    from agents.probing.posthoc import state_statistics

    gen = torch.Generator().manual_seed(0)
    varied = state_statistics(torch.randn(64, 2, 8, generator=gen).tanh(), torch.randn(64, 2, 8, generator=gen))
    same = torch.full((64, 2, 8), 0.99)
    collapsed = state_statistics(same, same * 20)
    assert varied["h_spread"] > 0.3 and collapsed["h_spread"] == 0.0
    assert collapsed["h_saturated"] == 1.0 and varied["h_saturated"] < 0.5
    assert collapsed["c_mean_abs"] == pytest.approx(19.8, abs=1e-3)


def test_collect_draws_rooms_from_other_shapes_and_records_them(run_dir: Path, tmp_path: Path) -> None:
    """``--shapes cpu10``: the checkpoint's agent plays rooms of ten shapes; the state file's rooms and
    config say so, so the probe's questions range over them."""
    subset = env_preset("cpu10").shapes
    path = posthoc.collect(run_dir, 6, 0, tmp_path / "s.safetensors", batch_size=3, shapes=subset)
    states = posthoc.read_states(path)
    assert states.env_cfg.shapes == subset and QuestionConfig.for_env(states.env_cfg).shape_kinds == subset
    assert {o.shape for room in states.objects for o in room} <= set(subset)
    assert posthoc.parse_shapes("cpu10") == subset and posthoc.parse_shapes("own") is None
    assert posthoc.parse_shapes("bed, chair") == ("chair", "bed")
    with pytest.raises(Exception, match="unknown shapes.*sofa"):
        posthoc.parse_shapes("chair,sofa")


def test_collect_with_a_reader_writes_the_readers_states_of_the_agents_episodes(run_dir: Path, tmp_path: Path) -> None:
    """``--reader R``: the run's agent plays, R's network is recorded, and the state file names both."""
    reader = tmp_path / "reader"
    cfg = small_config("lstm", reader)
    save(build_run(replace(cfg, seed=cfg.seed + 1), resume=False))  # other weights, same room and frame size
    own = posthoc.read_states(posthoc.collect(run_dir, 4, 0, tmp_path / "own.safetensors", batch_size=2))
    read = posthoc.read_states(
        posthoc.collect(run_dir, 4, 0, tmp_path / "read.safetensors", batch_size=2, reader=reader)
    )
    assert read.agent["checkpoint"] != own.agent["checkpoint"] and "actions_of" not in own.agent
    assert read.agent["actions_of"]["checkpoint"] == own.agent["checkpoint"]
    assert read.objects == own.objects and read.returns == own.returns  # the same episodes ...
    assert not torch.allclose(read.h, own.h)  # ... through another network
    big = tmp_path / "big"
    save(build_run(replace(small_config("lstm", big), env_preset="paper"), resume=False))  # 96x72 frames
    with pytest.raises(ValueError, match="reader .* sees 96x72 frames, the agent 48x36"):
        posthoc.collect(run_dir, 1, 0, tmp_path / "x.safetensors", reader=big)


def test_the_seen_subset_counts_only_questions_about_seen_objects(tmp_path: Path) -> None:
    train, test = one_object_rooms(40, 0), one_object_rooms(20, 1)
    best = np.zeros((20, test.env_cfg.max_objects), np.int64)
    best[:10, 0] = 80  # the first ten rooms' basketball was in view
    path = posthoc.write_states(
        tmp_path / "t.safetensors", test.h, test.c, test.objects, test.env_cfg, {}, None, None, best
    )
    test = posthoc.read_states(path)
    assert np.array_equal(test.best_pixels, best)
    cfg = posthoc.PosthocConfig(levels=("color",), updates=30, control=False, compositional=False)
    result, _ = posthoc.probe_states(train, test, cfg)
    assert result["color"]["n"] == 20 and result["color"]["seen"]["n"] == 10
    assert result["overall"]["seen"]["n"] == 10


# ----------------------------------------------------------------------------- readers, recency, calibration
def test_readers_states_equal_a_reader_rollouts_and_recency_follows_the_visible_pixels(model: LSTMAgent, rooms) -> None:
    """``readers=`` keeps, beside the agent's states, exactly the states ``reader=`` keeps for the same episodes, and
    ``since_in_view`` is the frames since each object last had SEEN_PIXELS visible pixels (recomputed here)."""
    from agents.rollout import NEVER_IN_VIEW
    from env.questions.seen import SEEN_PIXELS

    torch.manual_seed(5)
    other = LSTMAgent(replace(TINY_NET, lstm_size=TINY_NET.lstm_size + 3), 36, 48).eval()
    seeds = [21, 22, 23]
    envs = rooms(2, track_visibility=True)
    both = rollout(model, envs, seeds, generator=torch.Generator().manual_seed(3), readers=[other, model])
    one = rollout(model, envs, seeds, generator=torch.Generator().manual_seed(3), reader=other)
    assert torch.equal(both.reader_h[0], one.h) and torch.equal(both.reader_c[0], one.c)
    assert torch.equal(both.reader_h[1], both.h)  # the agent reading its own episodes is the agent
    # each object has a recency exactly when it was ever in view, within the episode's frames
    assert both.since_in_view is not None and both.since_in_view.shape == both.best_pixels.shape
    for i, objects in enumerate(both.objects):
        n, ago = len(objects), both.since_in_view[i]
        assert ((ago[:n] >= 0) == (both.best_pixels[i][:n] >= SEEN_PIXELS)).all()
        assert (ago[n:] == NEVER_IN_VIEW).all() and (ago < both.lengths[i]).all()


def test_paired_readers_compare_identical_questions_and_refuse_others() -> None:
    scored = {"color": {"hits": [True, True, False, True], "rooms": [0, 0, 1, 2], "seen": [True, True, True, False],
                        "recency": [0, 7, 9, -1]}}  # fmt: skip
    worse = {"color": {**scored["color"], "hits": [False, False, False, True]}}
    out = posthoc.paired_readers(scored, worse, replicates=200)
    assert out["color"]["seen"]["diff"] == pytest.approx(2 / 3, abs=1e-4) and out["color"]["seen"]["n"] == 3
    assert out["color"]["5+"]["n"] == 2 and out["overall"]["seen"]["n"] == 3
    moved = {"color": {**scored["color"], "rooms": [0, 1, 1, 2]}}
    with pytest.raises(ValueError, match="same questions"):
        posthoc.paired_readers(scored, moved)


@pytest.fixture(scope="module")
def readers_run(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``run --readers untrained`` on the tiny checkpoint (an untrained run: the untrained reader is its own net)."""
    out = tmp_path_factory.mktemp("posthoc-readers")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        posthoc.main(["run", "--checkpoint", str(run_dir), "--train-episodes", "6", "--test-episodes", "4",
                      "--rollout-batch", "3", "--updates", "3", "--batch-size", "8", "--decoding-steps", "2",
                      "--readers", "untrained", "--keep", str(out), "--json", "--no-compositional"])  # fmt: skip
    return json.loads(stdout.getvalue())


def test_run_with_readers_reports_each_reader_the_pairs_and_calibration(readers_run: dict) -> None:
    result = readers_run
    assert set(result["readers"]) == {"agent", "untrained"} and set(result["paired"]) == {"agent-untrained"}
    agent, untrained = result["readers"]["agent"], result["readers"]["untrained"]
    assert "_scored" not in agent and untrained["agent"]["weights"].startswith("the run's initial weights")
    for lv in [lv for lv in posthoc.LEVELS if lv in agent] + ["overall"]:
        assert agent[lv]["n"] == untrained[lv]["n"]  # the same questions
        assert 0 <= agent[lv]["ece"] <= 1 and sum(b["n"] for b in agent[lv]["reliability"]) == agent[lv]["n"]
        assert set(agent[lv]["seen"]["by_recency"]) == {"0", "1-4", "5-9", "10+", "5+"}
    # the tiny run is untrained: its own network and its initial weights are one network, so they read alike
    for lv, subsets in result["paired"]["agent-untrained"].items():
        for d in subsets.values():
            assert d["diff"] in (0.0, None) or abs(d["diff"]) < 1e-9, (lv, d)
    assert result["probe_data"]["variant"] == "rooms" and result["probe_data"]["train_rooms"] == 6
    assert result["probe_data"]["passes"] > 0


def test_readers_and_reader_do_not_mix_and_stream_sizes_the_pool() -> None:
    with pytest.raises(SystemExit):
        posthoc.parse_args(["run", "--checkpoint", "x", "--reader", "y", "--readers", "untrained"])
    args = posthoc.parse_args(["run", "--checkpoint", "x", "--stream"])
    assert args.train_episodes == posthoc.STREAM_ROOMS >= 20_000
    assert posthoc.parse_args(["run", "--checkpoint", "x"]).train_episodes == 2000
    with pytest.raises(SystemExit):
        posthoc.parse_args(["run", "--checkpoint", "x", "--readers", "untrained,untrained"])


class ScriptedPixels(gym.Wrapper):
    """Object 0 in view at frames 1 and 2, object 1 at frame 4, object 2 never (``info["visible_pixels"]``)."""

    def reset(self, *, seed=None, options=None):
        self.t = 0
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, self._pixels(info)

    def step(self, action):
        self.t += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._pixels(info)

    def _pixels(self, info):
        pixels = np.zeros(len(info["visible_pixels"]), np.int64)
        pixels[0] = 60 if self.t in (1, 2) else 10
        pixels[1] = 60 if self.t == 4 else 0
        return {**info, "visible_pixels": pixels}


def test_since_in_view_counts_frames_back_from_the_last_consumed_one(model: LSTMAgent, rooms) -> None:
    """Six actions consume frames 0..5 (the frame after the last action is not consumed): object 0, last in view at
    frame 2, is 3 frames ago; object 1, at frame 4, 1 ago; object 2 was never in view."""
    env = ScriptedPixels(rooms(1, track_visibility=True)[0])
    done = rollout(model, [env], [4], greedy=True)
    assert done.lengths[0] == EPISODE_STEPS == 6
    assert done.since_in_view[0][:3].tolist() == [3, 1, -1]
    assert done.best_pixels[0][:2].tolist() == [60, 60]

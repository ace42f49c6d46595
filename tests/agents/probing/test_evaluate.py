"""agents.probing.evaluate (held-out QA accuracy of a probe) and lab.benchmarks.training (training frames/s)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from agents.checkpoint import MODEL_FILE, CheckpointError
from agents.probing import evaluate
from agents.training.train import build_run, run, save
from lab.benchmarks import training as bench
from tests.agents.helpers import small_config

LEVELS = ("color", "shape")
EPISODES = 2
TINY_TRAIN_FLAGS = (
    "--impala.batch_size",
    "2",
    "--impala.unroll_length",
    "10",
    "--actor.num_actors",
    "1",
    "--actor.envs_per_actor",
    "2",
    "--actor.num_buffers",
    "8",
)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run folder of a 3-update lstm run with questions (so its checkpoint holds the probe)."""
    out = tmp_path_factory.mktemp("lstm-eval")
    run(small_config("lstm", out, updates=3))
    return out


@pytest.fixture(scope="module")
def result(trained_run: Path) -> dict:
    return evaluate.evaluate(trained_run, EPISODES, seed=0, levels=LEVELS)


def check_summary(summary: dict, n: int) -> None:
    assert set(summary) - {"calibration"} == {"accuracy", "ci95", "n", "seen"}
    assert summary["n"] == n
    lo, hi = summary["ci95"]
    assert 0.0 <= summary["accuracy"] <= 1.0
    assert 0.0 <= lo <= summary["accuracy"] <= hi <= 1.0
    seen = summary["seen"]  # the questions about objects the agent saw: a subset
    assert set(seen) == {"accuracy", "ci95", "n"} and 0 <= seen["n"] <= n
    assert seen["accuracy"] is None if seen["n"] == 0 else 0.0 <= seen["accuracy"] <= 1.0


def test_the_seen_subset_is_the_episodes_whose_objects_were_in_view(trained_run: Path) -> None:
    """Replaying a level's rooms by hand: an episode is seen iff every object its question ranges over had
    SEEN_PIXELS visible pixels in some consumed frame, and the seen accuracy is over exactly those episodes."""
    from dataclasses import replace

    from agents.loading import load_agent
    from agents.rollout import rollout
    from env.questions.seen import question_objects
    from env.questions.wrapper import QuestionWrapper
    from env.room_env import RoomEnv

    agent = load_agent(trained_run, probe="trained")
    room = RoomEnv(replace(agent.env_cfg, track_visibility=True))
    try:
        envs = [QuestionWrapper(room, levels=("count_shape",))]
        done = rollout(agent.model, envs, evaluate.eval_seeds(0, 2, 3), options={"level": "count_shape"})
    finally:
        room.close()
    assert done.best_pixels is not None and done.slots is not None
    for objects, best, slots in zip(done.objects, done.best_pixels, done.slots, strict=True):
        assert question_objects("count_shape", slots, objects) == list(range(len(objects)))
        assert best.shape == (agent.env_cfg.max_objects,) and (best[len(objects) :] == 0).all()
    outcomes, seen = [True, False, True], [True, True, False]
    assert evaluate.summarise_seen(outcomes, seen)["seen"] == evaluate.summarise([True, False])


def test_evaluate_reports_every_level_overall_and_the_compositional_split(result: dict) -> None:
    assert {"overall", *LEVELS, "compositional"} <= set(result)
    assert result["policy"] == "sampled"
    check_summary(result["overall"], EPISODES * len(LEVELS))
    for level in LEVELS:
        check_summary(result[level], EPISODES)
    assert set(result["compositional"]) == {"train", "test"}
    for split in ("train", "test"):
        check_summary(result["compositional"][split], EPISODES)
    json.dumps(result)  # one JSON object


def test_evaluate_reports_the_calibration_before_and_after_per_level_and_overall(result: dict) -> None:
    assert result["temperature"] == 1.0 and result["temperatures"] == {}  # never calibrated: before and after agree
    for key, n in [(level, EPISODES) for level in LEVELS] + [("overall", EPISODES * len(LEVELS))]:
        calibration = result[key]["calibration"]
        assert set(calibration) == {"temperature", "before", "after"}
        assert calibration["temperature"] == (None if key == "overall" else 1.0)  # overall: each level at its own
        for figures in (calibration["before"], calibration["after"]):
            assert set(figures) == {"ece", "reliability", "n"} and figures["n"] == n
            assert 0 <= figures["ece"] <= 1 and sum(b["n"] for b in figures["reliability"]) == n
            assert all(set(b) == {"confidence", "accuracy", "n"} for b in figures["reliability"])
        assert calibration["before"] == calibration["after"]
    assert "calibration" not in result["compositional"]["train"]


def test_evaluate_accepts_the_checkpoint_folder_and_its_safetensors(trained_run: Path, result: dict) -> None:
    folder = Path(result["checkpoint"])
    again = evaluate.evaluate(folder / MODEL_FILE, EPISODES, seed=0, levels=("color",))
    assert again["checkpoint"] == str(folder)
    assert again["color"] == result["color"]  # same seed, same rooms, same sampled actions


def test_held_out_seeds_are_outside_the_training_seed_range() -> None:
    seeds = evaluate.eval_seeds(0, 0, 50)
    assert len(set(seeds)) == 50 and min(seeds) >= evaluate.EVAL_SEED_OFFSET == 2**32
    assert evaluate.eval_seeds(0, 1, 5) != evaluate.eval_seeds(0, 0, 5)


def test_wilson_interval() -> None:
    lo, hi = evaluate.wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert evaluate.wilson_interval(0, 10)[0] == 0.0 and evaluate.wilson_interval(10, 10)[1] == 1.0
    assert evaluate.wilson_interval(0, 0) == (0.0, 1.0)


def test_a_checkpoint_without_probe_state_is_a_clear_error(tmp_path: Path) -> None:
    no_questions = build_run(replace(small_config("lstm", tmp_path / "noq"), questions=False), resume=False)
    save(no_questions)
    with pytest.raises(CheckpointError, match="no QA probe"):
        evaluate.evaluate(tmp_path / "noq", 1, seed=0, levels=("color",))
    stripped = build_run(small_config("lstm", tmp_path / "stripped"), resume=False)
    save(replace(stripped, aux_losses=[]))  # a probe-less state file under a config that asks questions
    with pytest.raises(CheckpointError, match="no QA probe state"):
        evaluate.evaluate(tmp_path / "stripped", 1, seed=0, levels=("color",))


def test_evaluate_cli_prints_one_json_object(trained_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    threads = torch.get_num_threads()
    try:
        evaluate.main(["--checkpoint", str(trained_run), "--episodes", "1", "--levels", "color", "--json"])
    finally:
        torch.set_num_threads(threads)
    out = json.loads(capsys.readouterr().out)
    check_summary(out["color"], 1)
    with pytest.raises(SystemExit, match="error: .*no such checkpoint"):
        evaluate.main(["--checkpoint", str(trained_run / "missing"), "--episodes", "1"])


def test_bench_measures_positive_frames_per_second_for_lstm() -> None:
    results = bench.bench(["lstm"], seconds=1.0, train_args=TINY_TRAIN_FLAGS)
    assert set(results) == {"lstm"}
    r = results["lstm"]
    assert r["frames_per_second"] > 0 and r["seconds"] > 0 and r["updates"] >= 1
    assert "lstm" in bench.format_table(results)
    with pytest.raises(ValueError, match="unknown"):
        bench.bench(["resnet50"], seconds=1.0)


def test_bench_throughput_ignores_start_up() -> None:
    lines = [
        {"updates": 1, "frames": 20, "elapsed_seconds": 30.0},  # 30 s of start-up before the first update
        {"updates": 3, "frames": 60, "elapsed_seconds": 32.0},
    ]
    assert bench.throughput(lines) == {"frames_per_second": 20.0, "seconds": 2.0, "updates": 2, "frames": 40}

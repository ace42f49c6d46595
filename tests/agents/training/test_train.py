"""IMPALA training: the learner step, actors and their rollout layout, checkpoints, resume, the entry point."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import safetensors.torch
import torch
from torch import nn

from agents.checkpoint import (
    MODEL_FILE,
    STATE_FILE,
    CheckpointError,
    TrainingCounters,
    list_checkpoints,
    load_checkpoint,
    restore,
    save_checkpoint,
)
from agents.config import ActorConfig, ImpalaConfig, TrainConfig, preset
from agents.nets import AgentOutput, LSTMAgent, ZeroFramesAgent, make_agent
from agents.rollout import Batch
from agents.training.actors import ActorError, ActorSetup, ProcessActorPool, RolloutSpec, rollout_setup
from agents.training.learner import learn_step, make_optimizer
from agents.training.train import build_run, run
from env.config import preset as env_preset
from tests.agents.helpers import TINY_NET, TINY_UPDATES, B, T, metrics_lines, random_batch, tiny_config

ROOT = Path(__file__).resolve().parents[3]
UPDATES = TINY_UPDATES


# ----------------------------------------------------------------------------- config
def test_presets_round_trip_through_json() -> None:
    for name in ("cpu", "paper", "cpu_small"):
        cfg = preset(name)
        assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="num_buffers"):
        replace(preset("cpu"), actor=ActorConfig(num_actors=1, envs_per_actor=16, num_buffers=20))


def test_the_paper_preset_learns_on_cuda_where_there_is_one(monkeypatch) -> None:
    from agents.training.train import learner_device

    assert preset("paper").device == "auto" and preset("cpu").device == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert learner_device("auto") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert learner_device("auto") == torch.device("cuda") and learner_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="device"):
        replace(preset("cpu"), device="gpu")


def test_the_cpu_distinct_preset_is_what_trained_the_served_agent() -> None:
    """The web app's default agent was trained by ``--preset cpu_distinct`` with only the frames cut short."""
    from agents.checkpoint import load_checkpoint

    shipped = load_checkpoint(Path(__file__).resolve().parents[3] / "checkpoints" / "simcore_cpu_distinct").config
    assert shipped.agent == "simcore"
    then = preset("cpu_distinct", agent=shipped.agent, seed=shipped.seed, out_dir=shipped.out_dir)
    assert replace(then, total_frames=shipped.total_frames) == shipped


def test_the_cpu_small_preset_counts_simcore_in_nats_per_frame() -> None:
    small = preset("cpu_small")
    # SimCore's loss in nats per frame: the cost is the number of modelled values of the room's frame.
    assert small.auxiliary.simcore_cost == small.simcore.target_values == 3 * 18 * 24
    assert not small.auxiliary.simcore_normalise and small.simcore.lambda_max == 10.0


# ----------------------------------------------------------------------------- learner
class ScaleLoss(nn.Module):
    """A stand-in auxiliary loss with its own parameter: (w * sum of core outputs)^2."""

    def __init__(self) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.tensor(1.0))

    def forward(self, batch: Batch, output: AgentOutput) -> dict[str, torch.Tensor]:
        return {"scale": (self.w * output.core_outputs.mean()) ** 2 + self.w**2}


def test_learn_step_reduces_the_loss_on_a_fixed_batch() -> None:
    torch.manual_seed(0)
    model = LSTMAgent(TINY_NET, 36, 48)
    aux = ScaleLoss()
    # discount 0: the value targets are the rewards themselves, a fixed regression target
    cfg = ImpalaConfig(unroll_length=T, batch_size=B, learning_rate=3e-3, discount=0.0)
    optimizer = make_optimizer(model, [aux], cfg)
    batch = random_batch()
    history = [learn_step(model, [aux], optimizer, batch, cfg) for _ in range(40)]
    first, last = history[0], history[-1]
    assert last["baseline_loss"] < 0.5 * first["baseline_loss"]
    assert last["aux/scale"] < first["aux/scale"]
    assert aux.w.item() < 1.0  # the auxiliary loss's own parameter is optimised
    expected = first["pg_loss"] + cfg.baseline_cost * first["baseline_loss"] + cfg.entropy_cost * first["entropy_loss"]
    assert first["total_loss"] == pytest.approx(expected + first["aux/scale"], rel=1e-5)
    assert first["episode_starts"] == 1.0


def test_question_only_agent_ignores_the_frames() -> None:
    torch.manual_seed(0)
    model = make_agent("question_only", TINY_NET, 36, 48)
    assert isinstance(model, ZeroFramesAgent)
    a, b = random_batch(seed=1), random_batch(seed=2)
    out_a = model(a.rgb, a.prev_action, a.prev_reward, a.notdone, a.initial_state)
    out_b = model(b.rgb, a.prev_action, a.prev_reward, a.notdone, a.initial_state)
    assert torch.equal(out_a.logits, out_b.logits)


# ----------------------------------------------------------------------------- checkpoints
def _trained(seed: int, steps: int) -> tuple[LSTMAgent, torch.optim.Optimizer, ImpalaConfig]:
    torch.manual_seed(seed)
    model = LSTMAgent(TINY_NET, 36, 48)
    cfg = ImpalaConfig(unroll_length=T, batch_size=B, learning_rate=1e-3)
    optimizer = make_optimizer(model, [], cfg)
    for _ in range(steps):
        learn_step(model, [], optimizer, random_batch(), cfg)
    return model, optimizer, cfg


def test_checkpoint_restores_training_state_bit_exactly(tmp_path: Path) -> None:
    model, optimizer, cfg = _trained(seed=0, steps=2)
    counters = TrainingCounters(frames=40, updates=2, episodes=3, elapsed_seconds=1.5)
    folder = save_checkpoint(tmp_path, preset("cpu"), {"env": "cpu"}, model, optimizer, [], counters)
    learn_step(model, [], optimizer, random_batch(seed=5), cfg)  # the run that was never interrupted

    fresh, fresh_optimizer, _ = _trained(seed=1, steps=0)  # another process: other weights, no Adam state
    checkpoint = load_checkpoint(folder / MODEL_FILE)
    restore(checkpoint, fresh, fresh_optimizer, [])
    assert checkpoint.counters == counters
    assert checkpoint.config == preset("cpu")
    learn_step(fresh, [], fresh_optimizer, random_batch(seed=5), cfg)
    for (name, a), (_, b) in zip(model.state_dict().items(), fresh.state_dict().items(), strict=True):
        assert torch.equal(a, b), name


def test_checkpoint_keeps_the_latest_two(tmp_path: Path) -> None:
    model, optimizer, _ = _trained(seed=0, steps=0)
    for updates in (1, 2, 3, 3):
        save_checkpoint(tmp_path, preset("cpu"), {}, model, optimizer, [], TrainingCounters(updates=updates))
    assert [p.name for p in list_checkpoints(tmp_path)] == ["00000002", "00000003"]
    assert not [p for p in (tmp_path / "checkpoints").iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize(
    ("damage", "file", "message"),
    [
        (lambda p: p.write_bytes(p.read_bytes()[:-100]), MODEL_FILE, "truncated"),
        (lambda p: p.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all"), STATE_FILE, "safetensors"),
        (lambda p: p.write_text('{"train": {"agent": "lstm", "wings": 2}, "env": {}}'), "config.json", "wings"),
        (lambda p: p.write_text('{"frames": 1, "upd'), "trainer.json", "not valid JSON"),
        (lambda p: p.unlink(), STATE_FILE, "missing"),
    ],
)
def test_damaged_checkpoint_gives_a_clear_error(tmp_path: Path, damage, file: str, message: str) -> None:
    model, optimizer, _ = _trained(seed=0, steps=1)
    folder = save_checkpoint(tmp_path, preset("cpu"), {}, model, optimizer, [], TrainingCounters(updates=1))
    damage(folder / file)
    with pytest.raises(CheckpointError, match=message) as info:
        load_checkpoint(folder)
    assert file in str(info.value)
    assert isinstance(info.value, ValueError)


def test_checkpoint_of_another_model_gives_a_clear_error(tmp_path: Path) -> None:
    model, optimizer, _ = _trained(seed=0, steps=1)
    folder = save_checkpoint(tmp_path, preset("cpu"), {}, model, optimizer, [], TrainingCounters(updates=1))
    other = LSTMAgent(replace(TINY_NET, lstm_size=16), 36, 48)
    with pytest.raises(CheckpointError, match="does not fit the model"):
        restore(load_checkpoint(folder), other, make_optimizer(other, [], ImpalaConfig()), [])
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "nowhere")


# ----------------------------------------------------------------------------- actors
def make_pool(
    model: LSTMAgent, episode_steps: int = 7, envs: int = 2, extra: int = 0, seen: bool = False
) -> ProcessActorPool:
    env_cfg = env_preset("cpu", episode_steps=episode_steps, track_visibility=seen)
    spec = RolloutSpec(
        T,
        env_cfg.height,
        env_cfg.width,
        model.cfg.lstm_layers,
        model.cfg.lstm_size,
        extra_questions=extra,
        question_seen=seen,
    )
    setup = ActorSetup(env_cfg, questions=True, num_envs=envs, unroll_length=T, seed=(0,), extra_questions=extra)
    return ProcessActorPool(model, spec, setup, num_actors=1, num_buffers=4 * envs, batch_timeout_seconds=60)


def replay(model: LSTMAgent, batch: Batch) -> AgentOutput:
    with torch.no_grad():
        return model(batch.rgb, batch.prev_action, batch.prev_reward, batch.notdone, batch.initial_state)


def test_rollout_setup_tracks_visibility_for_the_seen_probe() -> None:
    cfg = preset("cpu")
    spec, setup = rollout_setup(cfg, env_preset("cpu"), num_envs=2, seed=(0,))
    assert cfg.auxiliary.qa_seen_steps and spec.question_seen and setup.env_cfg.track_visibility
    assert "question_seen" in spec.shapes()
    assert setup.env_cfg.visibility_every == cfg.auxiliary.qa_seen_every > 1  # the actors render a quarter as often
    off = replace(cfg, auxiliary=replace(cfg.auxiliary, qa_seen_steps=False))
    spec, setup = rollout_setup(off, env_preset("cpu"), num_envs=2, seed=(0,))
    assert not spec.question_seen and not setup.env_cfg.track_visibility and "question_seen" not in spec.shapes()


@pytest.mark.parametrize(("extra", "seen"), [(0, False), (3, True)])
def test_actor_unrolls_follow_the_rollout_layout(extra: int, seen: bool) -> None:
    torch.manual_seed(0)
    model = LSTMAgent(TINY_NET, 36, 48)
    with make_pool(model, extra=extra, seen=seen) as pool:
        first, second = pool.next_batch(2), pool.next_batch(2)  # envs 0 and 1, two unrolls each
        episodes, deadline = [], time.monotonic() + 30  # the actors report finished episodes on a queue of their own:
        while len(episodes) < 4 and time.monotonic() < deadline:  # on a loaded machine that takes more than 0.5 s
            time.sleep(0.1)
            episodes += pool.episode_stats()
    assert multiprocessing.active_children() == []
    slots = [n for n in Batch._fields if n != "initial_state" and getattr(first, n) is not None]
    assert ("extra_question" in slots) == (extra > 0)
    for name in slots:  # slot T is repeated as the next unroll's slot 0
        assert torch.equal(getattr(first, name)[-1], getattr(second, name)[0]), name
    if extra:  # the many-questions mode: K questions per episode, fixed within it, new at each episode
        assert first.extra_question.shape == (T + 1, 2, extra, 15) and first.extra_answer_id.shape == (T + 1, 2, extra)
        assert (first.extra_answer_id >= 0).all() and (first.extra_question[..., 0] > 0).all()
        same = (first.extra_question[1:] == first.extra_question[:-1]).flatten(2).all(-1)  # [T, B]
        assert torch.equal(same[first.notdone[1:]], torch.ones_like(same[first.notdone[1:]]))
    assert (first.question_seen is not None) == seen and (first.extra_question_seen is not None) == (seen and extra > 0)
    if seen:  # once seen, seen for the rest of the episode
        for batch in (first, second):
            drop = batch.question_seen[:-1] & ~batch.question_seen[1:] & batch.notdone[1:]
            assert not drop.any() and batch.extra_question_seen.shape == (T + 1, 2, extra)
    steps = torch.cat([torch.arange(T + 1), torch.arange(T, 2 * T + 1)])  # env step of each slot
    notdone = torch.cat([first.notdone, second.notdone])
    assert torch.equal(notdone, (steps % 7 != 0).unsqueeze(1).expand(-1, 2))  # 7-step episodes, first frame included
    for batch in (first, second):
        cont = batch.notdone[1:]
        assert torch.equal(batch.prev_action[1:][cont], batch.action[:-1][cont])
        out = replay(model, batch)  # the learner's replay from the stored state reproduces the behaviour policy
        torch.testing.assert_close(out.logits, batch.behaviour_logits, rtol=1e-4, atol=1e-5)
        assert (batch.answer_id >= 0).all() and (batch.question[..., 0] > 0).all()
    out = replay(model, first)
    torch.testing.assert_close(out.states.h[T - 1], second.initial_state.h, rtol=1e-4, atol=1e-5)
    assert len(episodes) >= 4 and {e.length for e in episodes} == {7}


def test_actor_failure_is_raised_by_the_learner() -> None:
    torch.manual_seed(0)
    model = LSTMAgent(TINY_NET, 72, 96)  # the paper's frame size in the cpu room: the actor's forward fails
    with make_pool(model) as pool, pytest.raises(ActorError, match="actor 0 failed"):
        pool.next_batch(2)
    assert multiprocessing.active_children() == []


# ----------------------------------------------------------------------------- the entry point
@pytest.fixture(scope="module")
def full_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("full")
    return out, run(tiny_config(out))


def test_main_smoke_run(full_run: tuple[Path, dict]) -> None:
    out, summary = full_run
    assert summary["updates"] == UPDATES and summary["frames"] == UPDATES * T * B
    lines = metrics_lines(out)
    assert [line["updates"] for line in lines] == [1, 2, 3, 4]
    assert all(torch.isfinite(torch.tensor(line["total_loss"])) for line in lines)
    checkpoint = load_checkpoint(summary["checkpoint"])
    assert checkpoint.counters.updates == UPDATES and checkpoint.env_config["width"] == 48
    assert multiprocessing.active_children() == []


def test_main_question_only_smoke_run(tmp_path: Path) -> None:
    summary = run(tiny_config(tmp_path, agent="question_only", updates=2))
    assert summary["updates"] == 2 and summary["agent"] == "question_only"


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_killed_run_resumes_exactly(tmp_path: Path, full_run: tuple[Path, dict]) -> None:
    flags = ["--impala.unroll_length", str(T), "--impala.batch_size", str(B), "--actor.num_actors", "1"]
    flags += ["--actor.envs_per_actor", "2", "--actor.num_buffers", "8", "--checkpoint_every_seconds", "0.3"]
    command = [
        sys.executable,
        "-m",
        "agents.training.train",
        "--preset",
        "cpu",
        "--out",
        str(tmp_path),
        "--frames",
        "10000000",
    ]
    proc = subprocess.Popen(command + flags, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not list_checkpoints(tmp_path) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        actors = _children(proc.pid)
        assert list_checkpoints(tmp_path) and actors, "the run wrote no checkpoint"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    deadline = time.monotonic() + 15
    while any(_alive(pid) for pid in actors) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in actors), "actors outlived the learner"

    saved = load_checkpoint(tmp_path)
    done = saved.counters.updates
    cfg = tiny_config(tmp_path, updates=done + 2)
    state = build_run(replace(cfg, total_frames=10000000), resume=True)  # a fresh process state, restored
    assert state.counters == saved.counters and state.counters.frames == done * T * B
    weights = safetensors.torch.load_file(saved.folder / MODEL_FILE)
    assert all(torch.equal(weights[k], v) for k, v in state.model.state_dict().items())
    restored, stored = state.optimizer.state_dict()["state"], saved.optimizer_state["state"]
    assert sorted(restored) == sorted(stored)
    assert all(torch.equal(restored[i][k], stored[i][k]) for i in restored for k in restored[i])

    summary = run(cfg, resume=True)
    assert summary["updates"] == done + 2 and summary["frames"] == (done + 2) * T * B
    assert summary["resumed_from"] == str(saved.folder)
    assert [line["updates"] for line in metrics_lines(tmp_path)] == list(range(1, done + 3))
    with pytest.raises(ValueError, match="--resume"):  # a fresh run never overwrites a run folder
        build_run(cfg, resume=False)
    full = load_checkpoint(full_run[1]["checkpoint"])  # same shapes and names as an uninterrupted run
    assert {k: v.shape for k, v in full.model_state.items()} == {k: v.shape for k, v in weights.items()}


def test_plot_writes_curves_from_metrics(tmp_path):
    import json

    from agents.probing.plot import plot_runs

    run = tmp_path / "run"
    run.mkdir()
    rows = [{"frames": 1600 * i, "episode_return_mean": 0.1 * i, "frames_per_second": 800.0} for i in range(1, 30)]
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    out = tmp_path / "curves.png"
    plot_runs([run], out)
    assert out.stat().st_size > 1000
    with pytest.raises(FileNotFoundError, match="no metrics file"):
        plot_runs([tmp_path / "missing"], out)


def test_plot_draws_the_geco_panels_and_names_missing_metrics(tmp_path):
    import json

    from agents.probing.plot import parse_metrics, plot_runs

    rows = [
        {"frames": 1600 * i, "simcore_err": 0.01 / i, "simcore_kl": 1.0 * i, "simcore_lambda": 2.0**i}
        for i in range(1, 30)
    ]
    metrics = tmp_path / "simcore.metrics.jsonl"
    metrics.write_text("\n".join(json.dumps(r) for r in rows))
    out = tmp_path / "geco.png"
    plot_runs([metrics], out, metrics=parse_metrics("geco"))
    assert out.stat().st_size > 1000
    assert parse_metrics("a, b") == ("a", "b")
    with pytest.raises(ValueError, match="no run logged 'qa_loss'; logged keys: frames, simcore_err"):
        plot_runs([metrics], out, metrics=("qa_loss",))
    with pytest.raises(ValueError, match="comma-separated"):
        parse_metrics(" , ")


def test_plot_labels_a_metrics_file_by_its_run_name(tmp_path):
    from agents.probing.plot import run_label

    assert run_label(Path("docs/results/training_curves/simcore_cpu10.metrics.jsonl")) == "simcore_cpu10"
    assert run_label(Path("runs/x/metrics.jsonl")) == "x"
    (tmp_path / "run_a").mkdir()
    assert run_label(tmp_path / "run_a") == "run_a"


def test_plot_takes_a_label_for_a_run(tmp_path, monkeypatch):
    import matplotlib.figure

    from agents.probing.plot import main, parse_run

    assert parse_run("objects SimCore=docs/x.metrics.jsonl") == ("objects SimCore", Path("docs/x.metrics.jsonl"))
    assert parse_run("runs/a=b/metrics.jsonl") == (None, Path("runs/a=b/metrics.jsonl"))  # a path, not a label
    assert parse_run("runs/x") == (None, Path("runs/x"))
    metrics = tmp_path / "simcore_3m_s0.metrics.jsonl"
    metrics.write_text("".join(json.dumps({"frames": f, "episode_return_mean": f / 10}) + "\n" for f in range(5)))
    other = tmp_path / "old" / "simcore_3m_s0.metrics.jsonl"  # another preset's run of the same name
    other.parent.mkdir()
    other.write_text(metrics.read_text())
    drawn: list[list[str]] = []
    monkeypatch.setattr(matplotlib.figure.Figure, "legend", lambda self, h, labels, **kw: drawn.append(labels))
    out = tmp_path / "c.png"
    main([f"new preset={metrics}", str(other), "--out", str(out), "--metrics", "episode_return_mean"])
    assert out.is_file() and drawn == [["new preset", "simcore_3m_s0"]]


def test_sigterm_checkpoints_and_exits(tmp_path: Path) -> None:
    """A scheduler's SIGTERM (or SIGINT to a background job, which inherits it as ignored) saves the run."""
    flags = ["--impala.unroll_length", str(T), "--impala.batch_size", str(B), "--actor.num_actors", "1"]
    flags += ["--actor.envs_per_actor", "2", "--actor.num_buffers", "8", "--checkpoint_every_seconds", "1e9"]
    command = [
        sys.executable,
        "-m",
        "agents.training.train",
        "--preset",
        "cpu",
        "--out",
        str(tmp_path),
        "--frames",
        "10000000",
    ]
    run = subprocess.Popen(
        command + flags,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # as a `cmd &` job of a script
    )
    try:
        deadline = time.monotonic() + 60
        metrics = tmp_path / "metrics.jsonl"
        while time.monotonic() < deadline and run.poll() is None:
            if metrics.exists() and metrics.read_text().count("\n") >= 1:
                break
            time.sleep(0.1)
        assert not list_checkpoints(tmp_path), "no checkpoint is due before the signal"
        run.send_signal(signal.SIGTERM)
        _, stderr = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 130, stderr
    assert "stopped (signal SIGTERM)" in stderr
    assert load_checkpoint(tmp_path).counters.updates >= 1

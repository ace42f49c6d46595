"""Train an agent with IMPALA (paper, Section 4 and Appendix A): ``run(cfg)`` and its command line, ``main(argv)``.

    python -m agents.train --agent lstm --preset cpu --seed 0 --out runs/lstm-cpu-0 [--frames N] [--resume]

Every field of :class:`~agents.config.TrainConfig` is also a flag (``--impala.batch_size 8``,
``--actor.num_actors 2``, ...; ``--help`` lists them with their docstrings).  A run folder holds
``metrics.jsonl`` (one JSON object per update), TensorBoard events when ``tensorboard`` is
installed, and ``checkpoints/`` (:mod:`agents.checkpoint`), written every
``checkpoint_every_seconds`` and at the end.  ``--resume`` restores the latest checkpoint
exactly -- weights, Adam state, auxiliary-loss state, RNG, frame/update/episode counters --
and drops metrics lines logged after it, so a killed run continues as if it had paused.
"""

from __future__ import annotations

import argparse
import collections
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from agents.auxiliary import AuxiliaryLoss, make_auxiliary_losses
from agents.checkpoint import TrainingCounters, latest_checkpoint, load_checkpoint, restore, save_checkpoint
from agents.config import DERIVED_FIELDS, PRESETS, TRAIN_FLAGS, TrainConfig, preset
from agents.loading import initial_agent
from agents.nets import LSTMAgent
from agents.training.actors import ActorPool, EpisodeStats, ProcessActorPool, rollout_setup
from agents.training.learner import batch_to, keep_freed_memory, learn_step, make_optimizer
from env.cli import config_arguments, given_arguments, replace_arguments
from env.config import PRESETS as ENV_PRESETS
from env.config import EnvConfig
from env.config import preset as env_preset

METRICS_FILE = "metrics.jsonl"
RETURN_WINDOW = 100  # episodes averaged for the progress bar, the metrics and the summary
QA_WINDOW = 100  # last-step answers averaged for the progress bar and the summary
_RESUMABLE = ("total_frames", "checkpoint_every_seconds", "actor", "learner_threads", "device")  # may change on resume


@dataclass
class RunState:
    """What the learner trains and what a checkpoint restores."""

    cfg: TrainConfig
    env_cfg: EnvConfig
    model: LSTMAgent
    aux_losses: list[AuxiliaryLoss]
    optimizer: torch.optim.Optimizer
    counters: TrainingCounters
    resumed_from: Path | None = None


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in d.items():
        out.update(_flatten(value, f"{prefix}{key}.") if isinstance(value, dict) else {prefix + key: value})
    return out


def _check_resumable(saved: TrainConfig, given: TrainConfig) -> None:
    """Refuse to resume a run under a config that differs in more than the budget or the actors."""
    a, b = _flatten(saved.to_dict()), _flatten(given.to_dict())
    changed = sorted(k for k in a if k.split(".")[0] not in _RESUMABLE and a[k] != b[k])
    if changed:
        diffs = ", ".join(f"{k}={b[k]!r} (saved {a[k]!r})" for k in changed)
        raise ValueError(f"--resume with a different config: {diffs}; only {', '.join(_RESUMABLE)} may change")


def learner_device(name: str) -> torch.device:
    """The torch device of ``TrainConfig.device`` (``auto``: CUDA when available, else CPU)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def build_run(cfg: TrainConfig, resume: bool) -> RunState:
    """A fresh run of ``cfg``, or with ``resume`` the state of its latest checkpoint (fresh if it has none)."""
    env_cfg = env_preset(cfg.env_preset)
    device = learner_device(cfg.device)
    model = initial_agent(cfg, env_cfg).to(device)  # seeded and initialised on CPU (encoder_init loaded)
    aux_losses = [aux.to(device) for aux in make_auxiliary_losses(cfg, model)]
    optimizer = make_optimizer(model, aux_losses, cfg.impala)
    state = RunState(cfg, env_cfg, model, aux_losses, optimizer, TrainingCounters())
    folder = latest_checkpoint(cfg.out_dir)
    if folder is not None and not resume:
        raise ValueError(
            f"{cfg.out_dir} already holds checkpoints; pass --resume to continue it, or choose another --out"
        )
    if folder is not None:
        checkpoint = load_checkpoint(folder)
        _check_resumable(checkpoint.config, cfg)
        restore(checkpoint, model, optimizer, aux_losses)
        state.counters, state.resumed_from = checkpoint.counters, folder
    elif resume:
        print(f"--resume: no checkpoint under {cfg.out_dir}/checkpoints, starting afresh", file=sys.stderr)
    return state


def make_actor_pool(state: RunState) -> ActorPool:
    """The run's actors (``cfg.actor.backend``); their rooms are seeded by the run's seed and its update count,
    the same on either backend."""
    cfg, actor = state.cfg, state.cfg.actor
    spec, setup = rollout_setup(cfg, state.env_cfg, actor.envs_per_actor, (cfg.seed, state.counters.updates))
    if actor.backend == "ray":
        from agents.training.ray_actors import RayActorPool

        return RayActorPool(state.model, spec, setup, actor.num_actors, actor.ray_address, actor.batch_timeout_seconds)
    return ProcessActorPool(state.model, spec, setup, actor.num_actors, actor.num_buffers, actor.batch_timeout_seconds)


class MetricsLog:
    """The run's metrics: a JSONL line per update, TensorBoard scalars if available, a live progress bar."""

    def __init__(self, state: RunState) -> None:
        self.out = Path(state.cfg.out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        path = self.out / METRICS_FILE
        _truncate_metrics(path, state.counters.updates)  # lines past the checkpoint (or of a run that never saved)
        self.file = path.open("a")
        self.returns: collections.deque[float] = collections.deque(maxlen=RETURN_WINDOW)
        self.answers: collections.deque[float] = collections.deque(maxlen=QA_WINDOW)  # 1.0 correct, 0.0 wrong
        self.start_time, self.start_frames = time.monotonic(), state.counters.frames
        self.tensorboard = _tensorboard_writer(self.out)
        self.bar = tqdm(
            total=state.cfg.total_frames,
            initial=state.counters.frames,
            unit="frame",
            unit_scale=True,
            desc=f"{state.cfg.agent}",
            dynamic_ncols=True,
        )

    def frames_per_second(self, counters: TrainingCounters) -> float:
        """Learner frames per second since this session started."""
        return (counters.frames - self.start_frames) / max(time.monotonic() - self.start_time, 1e-9)

    def mean_return(self) -> float | None:
        """Mean return of the last RETURN_WINDOW episodes, None before the first."""
        return sum(self.returns) / len(self.returns) if self.returns else None

    def mean_qa_accuracy(self) -> float | None:
        """Top-1 QA accuracy at the last step of the last QA_WINDOW episodes the learner saw, None before one."""
        return sum(self.answers) / len(self.answers) if self.answers else None

    def record(self, counters: TrainingCounters, metrics: dict[str, float], episodes: list[EpisodeStats]) -> None:
        """Log one update."""
        self.returns.extend(e.episode_return for e in episodes)
        if "qa_answers" in metrics:
            count = round(metrics["qa_answers"])
            correct = round(metrics["qa_accuracy"] * count)
            self.answers.extend([1.0] * correct + [0.0] * (count - correct))
        line = {
            "updates": counters.updates,
            "frames": counters.frames,
            "episodes": counters.episodes,
            "elapsed_seconds": round(counters.elapsed_seconds, 3),
            "frames_per_second": round(self.frames_per_second(counters), 1),
            "episode_return_mean": self.mean_return(),
            "qa_accuracy_mean": self.mean_qa_accuracy(),
            **metrics,
        }
        self.file.write(json.dumps(line) + "\n")
        self.file.flush()
        if self.tensorboard is not None:
            for key, value in line.items():
                if key not in ("updates", "frames") and value is not None:
                    self.tensorboard.add_scalar(key, value, counters.frames)
        mean, qa = self.mean_return(), self.mean_qa_accuracy()
        self.bar.set_postfix(
            fps=f"{line['frames_per_second']:.0f}",
            ret="-" if mean is None else f"{mean:.2f}",
            qa="-" if qa is None else f"{qa:.2f}",
            upd=counters.updates,
            refresh=False,
        )
        self.bar.update(counters.frames - self.bar.n)

    def close(self) -> None:
        self.bar.close()
        self.file.close()
        if self.tensorboard is not None:
            self.tensorboard.close()


def _tensorboard_writer(out: Path) -> Any:
    """A SummaryWriter in the run folder if tensorboard is installed, else None (it is optional)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(log_dir=str(out))


def _truncate_metrics(path: Path, updates: int) -> None:
    """Keep only the metrics lines up to ``updates``: the resumed run logs the later updates again."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line)["updates"] <= updates:
                kept.append(line)
        except (json.JSONDecodeError, KeyError, TypeError):
            continue  # a line cut short by the kill
    path.write_text("".join(f"{line}\n" for line in kept))


def save(state: RunState) -> Path:
    """Checkpoint the run now."""
    env_dict = state.env_cfg.to_dict()
    return save_checkpoint(
        state.cfg.out_dir, state.cfg, env_dict, state.model, state.optimizer, state.aux_losses, state.counters
    )


def train_loop(state: RunState, pool: ActorPool, log: MetricsLog) -> None:
    """Learner updates until ``total_frames``, checkpointing every ``checkpoint_every_seconds``."""
    cfg, counters = state.cfg, state.counters
    device = next(state.model.parameters()).device
    session_start, elapsed_before = time.monotonic(), counters.elapsed_seconds
    last_save = session_start
    while counters.frames < cfg.total_frames:
        started = time.monotonic()
        batch = batch_to(pool.next_batch(cfg.impala.batch_size), device)
        waited = time.monotonic()
        metrics = learn_step(state.model, state.aux_losses, state.optimizer, batch, cfg.impala)
        pool.update_weights(state.model.state_dict())
        metrics.update(batch_wait_seconds=waited - started, learn_seconds=time.monotonic() - waited)
        episodes = pool.episode_stats()
        counters.updates += 1
        counters.frames += batch.frames
        counters.episodes += len(episodes)
        counters.elapsed_seconds = elapsed_before + time.monotonic() - session_start
        log.record(counters, metrics, episodes)
        if time.monotonic() - last_save >= cfg.checkpoint_every_seconds:
            save(state)
            last_save = time.monotonic()


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def install_stop_signals() -> None:
    """Make SIGTERM and SIGINT end a run as Ctrl-C does (checkpoint, close the actors, exit).

    A job started in the background of a non-interactive shell inherits SIGINT as ignored, and
    schedulers stop jobs with SIGTERM: without this, both would lose the work since the last checkpoint.
    Only possible in the main thread (elsewhere the handlers stay as they are).
    """
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _interrupt)


def run(cfg: TrainConfig, resume: bool = False) -> dict[str, Any]:
    """Train ``cfg`` (continuing its latest checkpoint with ``resume``); returns a summary of the run."""
    torch.set_num_threads(cfg.learner_threads)
    keep_freed_memory()
    state = build_run(cfg, resume)
    log = MetricsLog(state)
    pool = make_actor_pool(state)
    try:
        pool.start()
        train_loop(state, pool, log)
    except KeyboardInterrupt:
        save(state)
        raise
    finally:
        pool.close()
        log.close()
    folder = save(state)
    return {
        "agent": cfg.agent,
        "frames": state.counters.frames,
        "updates": state.counters.updates,
        "episodes": state.counters.episodes,
        "frames_per_second": log.frames_per_second(state.counters),
        "episode_return_mean": log.mean_return(),
        "qa_accuracy_mean": log.mean_qa_accuracy(),
        "elapsed_seconds": state.counters.elapsed_seconds,
        "checkpoint": str(folder),
        "resumed_from": None if state.resumed_from is None else str(state.resumed_from),
    }


def parse_args(argv: Sequence[str] | None = None) -> tuple[TrainConfig, bool]:
    """The config and the resume flag of a command line."""
    parser = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="cpu", help="training preset (agents.config)")
    parser.add_argument("--resume", action="store_true", help="continue from the run folder's latest checkpoint")
    run_fields = ("agent", "seed", "out_dir", "total_frames", "env_preset")
    help_texts = {
        "agent": "agent kind (default: lstm)",
        "seed": "run seed (default: 0)",
        "out_dir": "run folder (default runs/<agent>-<preset>-<seed>)",
        "total_frames": "total frames (default: the preset's)",
        "env_preset": "room preset (env.config; default: the preset's)",
    }
    options = {name: {"help": text} for name, text in help_texts.items()}
    options["env_preset"]["choices"] = sorted(ENV_PRESETS)
    common = {"dotted": True, "flags": TRAIN_FLAGS, "options": options}
    config_arguments(parser, TrainConfig, only=run_fields, title="the run", **common)
    title = "config fields (default: the preset's value)"
    config_arguments(parser, TrainConfig, skip=(*run_fields, *DERIVED_FIELDS), title=title, **common)
    args = parser.parse_args(argv)
    try:
        base, given = preset(args.preset), given_arguments(args)
        out = f"runs/{given.get('agent', base.agent)}-{args.preset}-{given.get('seed', base.seed)}"
        return replace_arguments(base, args, out_dir=out), args.resume
    except ValueError as e:
        parser.error(str(e))


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line, train, print the summary as JSON."""
    cfg, resume = parse_args(argv)
    install_stop_signals()
    try:
        summary = run(cfg, resume)
    except KeyboardInterrupt as e:
        print(f"stopped ({e or 'interrupted'}); the last checkpoint is in {cfg.out_dir}/checkpoints", file=sys.stderr)
        raise SystemExit(130) from None
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()

"""Where does an agent lose the room's facts?  Linear readouts along its pipeline.

The QA probe reports what the agent's final state answers; when that is the question-only ceiling,
it cannot say whether the agent never *saw* the colours, saw them but did not *keep* them, or keeps
them in a form the probe did not learn to read.  This tool fits one linear classifier (L2-regularised
logistic regression, standardised features) per colour (``--target shape``: per shape) at three points and
reports their held-out ROC AUC (0.5: no information; 1: perfect), averaged over the colours (shapes) the
test rooms show:

* ``perception``: the frame embedding z_t (the encoder's output) -> which colours are in view in
  frame t (an object of that colour covers at least ``min_pixels`` pixels of the segmentation);
* ``current``: the core's state after frame t -> the same target (does the state carry what is in view);
* ``memory``: the final state -> which colours the agent has had in view during the episode
  (the facts a QA probe asks about at the end; ``room`` adds which colours the room holds, seen or not).
* ``seen_so_far``: the state after frame t -> which colours the agent has had in view in frames 0..t,
  scored only on the (frame, colour) entries *not in view at t*: pure memory, with as many rows as the
  per-frame readouts (``memory`` has one row per episode, so it is limited by the episode count); the
  frame embedding z_t is its control.
* ``lags``: the memory's horizon.  For each lag k, the state after frame t and, as the control, the
  frame embedding z_t -> the colours in view at frame t - k.  What z_t reads is explained by the current
  view (the agent often still faces what it saw); what the state reads beyond it is memory.

Frames are subsampled every ``frame_stride`` steps.  Train and test episodes are disjoint (separate
seeds), so a readout cannot pass by memorising rooms.  A random-weights agent of the same architecture
(``--untrained``) is the usual control in probing work: random conv features of a frame already carry
colour, so perception should read well above 0.5 even there.  ``--reader untrained`` is the sharper control:
the checkpoint's own architecture at its run's initial weights (:func:`agents.probing.posthoc.untrained_like`)
reads the very frames, actions and rewards the checkpoint's agent plays, and its embeddings and states are the
ones recorded (``--reader CKPT``: another trained network of the same frame size; ``--reader RUN``: the network
a ``lab.diagnostics.supervised`` run trained offline, its ``--out`` folder), so the two readouts differ by the
network alone.  Where a shape is lost, in the encoder (``perception``) or in the core (``current``), is
what ``--target shape --min-pixels 50`` on an agent and on its untrained reader tells.

    python -m lab.diagnostics.readout --checkpoint checkpoints/simcore_cpu_distinct --episodes 600 --json
    python -m lab.diagnostics.readout --checkpoint C --reader untrained --target shape --min-pixels 50 --json

Logistic regression is written here in torch (LBFGS, ~20 lines) rather than taken from scikit-learn,
which the project does not otherwise need.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tqdm import tqdm

from agents.act import AgentStepper, Recorder, Transition
from agents.loading import load_agent
from agents.nets import ActionSampler, CoreState, make_agent
from agents.rollout import Follower
from env.catalog import COLORS
from env.cli import config_arguments, replace_arguments
from env.config import preset as env_preset
from env.room_env import RoomEnv
from env.shapes import SHAPES

TRAIN_SEED_BASE, TEST_SEED_BASE = 7_000_000, 8_000_000
TARGETS = {"colour": COLORS, "shape": SHAPES}
"""Each target's names, in the order of a readout's columns."""


@dataclass(frozen=True)
class ReadoutConfig:
    """Data and regularisation of one readout run."""

    episodes: int = 600
    """Episodes played, two thirds for training the readouts, one third held out."""
    batch: int = 12
    """Rooms played in lock-step (batched policy)."""
    frame_stride: int = 5
    """Keep every so-many frames for the per-frame readouts."""
    min_pixels: int = 8
    """Pixels an object must cover in a frame to count as in view."""
    l2: float = 1e-2
    """L2 weight on the readout's weights (features are standardised)."""
    seed: int = 0
    """Seed of the rooms and the action sampling."""
    lags: tuple[int, ...] = (0, 2, 5, 10, 20, 40)
    """Steps k back for the memory-horizon readouts (state_t and z_t -> colours in view at t - k)."""
    target: Literal["colour", "shape"] = "colour"
    """What every readout names: the objects' colours (10 targets) or their shapes (one per shape of the room's
    catalogue; shapes no test room shows have no AUC and are left out of the mean)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "lags", tuple(int(k) for k in self.lags))
        if any(k < 0 for k in self.lags):
            raise ValueError(f"ReadoutConfig.lags must be >= 0, got {self.lags}")
        for name in ("episodes", "batch", "frame_stride", "min_pixels"):
            if getattr(self, name) < 1:
                raise ValueError(f"ReadoutConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.episodes < 6:
            raise ValueError(f"ReadoutConfig.episodes must be >= 6 (train and test need rooms), got {self.episodes}")
        if self.l2 < 0:
            raise ValueError(f"ReadoutConfig.l2 must be >= 0, got {self.l2}")
        if self.target not in TARGETS:
            raise ValueError(f"ReadoutConfig.target must be one of {', '.join(TARGETS)}, got {self.target!r}")


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve (Mann-Whitney U with tied ranks averaged); None when one class is absent."""
    labels = labels.astype(bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    sorted_scores = scores[order]
    i = 0
    while i < len(scores):  # average the ranks of ties
        j = i
        while j + 1 < len(scores) and sorted_scores[j + 1] == sorted_scores[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One logistic regression per target column; returns ``(weights [D, K], bias [K], mean [D], std [D])``."""
    xt = torch.from_numpy(x).double()
    mean, std = xt.mean(0), xt.std(0) + 1e-6
    xt = (xt - mean) / std
    yt = torch.from_numpy(y).double()
    w = torch.zeros(x.shape[1], y.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros(y.shape[1], dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([w, b], max_iter=200, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(xt @ w + b, yt) + l2 * (w**2).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return w.detach().numpy(), b.detach().numpy(), mean.numpy(), std.numpy()


def readout_auc(
    train: tuple[np.ndarray, np.ndarray],
    test: tuple[np.ndarray, np.ndarray],
    l2: float,
    score_where: np.ndarray | None = None,
    identify: bool = False,
) -> dict[str, Any]:
    """Fit on ``train`` (features, 0/1 targets ``[N, K]``), score held-out AUC per target and their mean.

    ``score_where`` (bool ``[N_test, K]``) restricts each target's AUC to the test rows where it is True.
    ``identify`` adds ``top1``: on the test rows with exactly one positive target, how often the highest score
    among the targets the training rows show is that one (``chance``: one over their number), an accuracy on
    the scale of a QA probe's answer rather than a ranking.
    """
    w, b, mean, std = fit_logistic(train[0], train[1], l2)
    scores = ((test[0] - mean) / std) @ w + b
    keep = np.ones(test[1].shape, dtype=bool) if score_where is None else score_where
    per = [roc_auc(scores[keep[:, k], k], test[1][keep[:, k], k]) for k in range(test[1].shape[1])]
    valid = [a for a in per if a is not None]
    result = {
        "auc": round(float(np.mean(valid)), 4) if valid else None,
        "per_target": [None if a is None else round(a, 4) for a in per],
        "positive_rate": round(float(test[1].mean()), 4),
        "train_n": len(train[0]),
        "test_n": int(keep.sum()) if score_where is not None else len(test[0]),
    }
    if identify:
        known = train[1].sum(0) > 0
        single = (test[1].sum(1) == 1) & (test[1][:, ~known].sum(1) == 0)
        picked = np.where(known, scores, -np.inf)[single].argmax(1)
        hits = test[1][single][np.arange(len(picked)), picked]
        result["top1"] = {
            "accuracy": round(float(hits.mean()), 4) if len(hits) else None,
            "n": int(single.sum()),
            "chance": round(1.0 / max(int(known.sum()), 1), 4),
        }
    return result


def _label_set(objects: Sequence[Any], target: str = "colour") -> np.ndarray:
    """``[names]`` float32: 1 for each colour (``target="shape"``: shape) among ``objects``."""
    names = TARGETS[target]
    row = np.zeros(len(names), dtype=np.float32)
    for obj in objects:
        row[names.index(obj.color if target == "colour" else obj.shape)] = 1.0
    return row


def _in_view(info: dict[str, Any], min_pixels: int, target: str = "colour") -> np.ndarray:
    """The colours (shapes) of the objects covering at least ``min_pixels`` pixels of the frame."""
    pixels = info["visible_pixels"]
    return _label_set([obj for obj, px in zip(info["objects"], pixels, strict=False) if px >= min_pixels], target)


def _flat(state: Any) -> np.ndarray:
    """A core state ``(h, c)``, each ``[layers, k, hidden]``, as a feature row per room ``[k, 2 * layers * hidden]``."""
    return torch.cat([state.h.transpose(0, 1).flatten(1), state.c.transpose(0, 1).flatten(1)], 1).numpy()


class _Frames(Recorder):
    """One chunk's rows for the readouts (a :class:`~agents.act.Recorder`): every ``frame_stride``-th frame's
    embedding, state and targets as the rooms play, and each episode's final state, seen and room targets.

    With a ``reader`` network, the reader consumes the frames, previous actions and rewards the acting agent got
    (an :class:`agents.rollout.Follower`, as the rollout's reader), and its embeddings and states are the ones
    recorded."""

    def __init__(self, k: int, cfg: ReadoutConfig, out: dict[str, list[np.ndarray]], reader: Any | None = None) -> None:
        self.cfg, self.out = cfg, out
        n = len(TARGETS[cfg.target])
        self.seen = np.zeros((k, n), dtype=np.float32)
        # The targets in view k steps back, -1 before the episode: [max lag + 1, rooms, targets].
        self.history = np.full((max(cfg.lags, default=0) + 1, k, n), -1.0, dtype=np.float32)
        self.final: np.ndarray | None = None  # [k, features], filled as the episodes end
        self.room = np.zeros((k, n), dtype=np.float32)
        self.read = None if reader is None else Follower(reader, k)

    def _recorded(self, stepper: AgentStepper) -> tuple[torch.Tensor, CoreState]:
        """The embeddings of the current frames and the state after them: the reader's, else the agent's."""
        assert stepper.out is not None
        if self.read is None:
            return stepper.out.embeddings, stepper.out.state
        assert self.read.embeddings is not None
        return self.read.embeddings, self.read.state

    def acted(self, stepper: AgentStepper) -> None:
        assert stepper.out is not None
        if self.read is not None:  # the same frames, actions and rewards through the reader's network
            self.read.consume(stepper)
        rows = stepper.rows
        views = np.stack([_in_view(info, self.cfg.min_pixels, self.cfg.target) for info in stepper.info])
        self.seen[rows] = np.maximum(self.seen[rows], views)
        self.history = np.roll(self.history, 1, axis=0)
        self.history[0, rows] = views
        if stepper.t % self.cfg.frame_stride == 0:
            z, state = self._recorded(stepper)
            self.out["z"].append(z.numpy())
            self.out["state"].append(_flat(state))
            self.out["in_view"].append(views)
            self.out["seen_t"].append(self.seen[rows])
            self.out["lagged"].append(np.stack([self.history[lag, rows] for lag in self.cfg.lags], 1))  # [k, L, C]

    def stepped(self, stepper: AgentStepper, transitions: Sequence[Transition]) -> None:
        final = _flat(self._recorded(stepper)[1])
        if self.final is None:
            self.final = np.zeros((len(self.seen), final.shape[1]), dtype=final.dtype)
        for j, tr in enumerate(transitions):
            if tr.done:  # the state after the episode's last frame; the room's objects after its last step
                self.final[tr.env] = final[j]
                self.room[tr.env] = _label_set(tr.info["objects"], self.cfg.target)
        if self.read is not None:
            self.read.drop_ended(transitions)

    def finish(self) -> None:
        """Append the chunk's per-episode rows (every episode has ended)."""
        assert self.final is not None
        self.out["final"].append(self.final)
        self.out["seen"].append(self.seen)
        self.out["room"].append(self.room)


def _play_chunk(
    model: Any,
    envs: Sequence[RoomEnv],
    seeds: Sequence[int],
    cfg: ReadoutConfig,
    sampler: ActionSampler,
    out: dict[str, list[np.ndarray]],
    reader: Any | None = None,
) -> None:
    """Play one room per env in lock-step to the end of its episode, appending its rows to ``out``."""
    frames = _Frames(len(seeds), cfg, out, reader)
    AgentStepper(model, envs, sampler, on_end="drop", recorders=[frames]).run([int(s) for s in seeds])
    frames.finish()


@torch.no_grad()
def collect(
    model: Any, env_cfg: Any, seeds: Sequence[int], cfg: ReadoutConfig, desc: str, reader: Any | None = None
) -> dict[str, np.ndarray]:
    """Play ``seeds`` with the agent's sampled policy; per-frame embeddings, states and targets, per-episode ones
    (``reader``'s embeddings and states, when given)."""
    env_cfg = replace(env_cfg, track_visibility=True)
    sampler = ActionSampler(generator=torch.Generator().manual_seed(cfg.seed))
    out: dict[str, list[np.ndarray]] = defaultdict(list)
    envs = [RoomEnv(env_cfg) for _ in range(min(cfg.batch, len(seeds)))]
    try:
        with tqdm(total=len(seeds), desc=desc, unit="episode", leave=False) as bar:
            for start in range(0, len(seeds), len(envs)):
                chunk = seeds[start : start + len(envs)]
                _play_chunk(model, envs[: len(chunk)], chunk, cfg, sampler, out, reader)
                bar.update(len(chunk))
    finally:
        for env in envs:
            env.close()
    return {key: np.concatenate(v) for key, v in out.items()}


def _reader(spec: str, checkpoint: str, env_cfg: Any) -> Any:
    """``untrained`` (the checkpoint's architecture at its run's initial weights), another checkpoint's network, or
    the network of a finished offline run (a ``lab.diagnostics.supervised --out`` folder: ``result.json`` and
    ``model.safetensors``), which must take the checkpoint's frames."""
    from agents.probing.posthoc import UNTRAINED, untrained_like

    if spec == UNTRAINED:
        return untrained_like(checkpoint)
    if (Path(spec) / "result.json").is_file():
        from lab.diagnostics.supervised import load_network

        _, network, other_env = load_network(spec)
        model = network.agent
    else:
        other = load_agent(spec)
        model, other_env = other.model, other.env_cfg
    size, own = (other_env.height, other_env.width), (env_cfg.height, env_cfg.width)
    if size != own:
        raise ValueError(
            f"reader {spec} takes {size[1]}x{size[0]} frames; {checkpoint}'s agent plays {own[1]}x{own[0]}"
        )
    return model


def run(
    checkpoint: str | None, cfg: ReadoutConfig, untrained_agent: str | None = None, reader: str | None = None
) -> dict[str, Any]:
    """Collect train and test episodes and fit the three readouts (see the module docstring); with ``reader``
    (``untrained`` or a checkpoint), that network's embeddings and states on the checkpoint's episodes."""
    start = time.perf_counter()
    if reader is not None and untrained_agent is not None:
        raise ValueError("--reader reads a checkpoint's episodes: give --checkpoint, not --untrained")
    torch.manual_seed(cfg.seed)
    read = None
    if untrained_agent is not None:
        from agents.config import preset as train_preset

        tcfg = train_preset("cpu")
        env_cfg = env_preset("cpu")
        model = make_agent(untrained_agent, tcfg.net, env_cfg.height, env_cfg.width).eval()  # type: ignore[arg-type]
        agent = {"kind": untrained_agent, "checkpoint": None, "frames": 0}
    else:
        checkpoint = checkpoint or "checkpoints/simcore_cpu_distinct"
        policy = load_agent(checkpoint)
        model, env_cfg = policy.model, policy.env_cfg
        frames = policy.checkpoint.counters.frames
        agent = {"kind": policy.checkpoint.config.agent, "checkpoint": str(checkpoint), "frames": frames}
        if reader is not None:
            read = _reader(reader, checkpoint, env_cfg).eval()
            agent["reader"] = reader
    n_train = (2 * cfg.episodes) // 3
    base = cfg.seed * 10_000
    train_seeds = [TRAIN_SEED_BASE + base + i for i in range(n_train)]
    train = collect(model, env_cfg, train_seeds, cfg, "train rooms", read)
    n_test = cfg.episodes - n_train
    test = collect(model, env_cfg, [TEST_SEED_BASE + base + i for i in range(n_test)], cfg, "test rooms", read)
    report = {
        "perception": readout_auc((train["z"], train["in_view"]), (test["z"], test["in_view"]), cfg.l2, identify=True),
        "current": readout_auc(
            (train["state"], train["in_view"]), (test["state"], test["in_view"]), cfg.l2, identify=True
        ),
        "memory": readout_auc((train["final"], train["seen"]), (test["final"], test["seen"]), cfg.l2),
        "room": readout_auc((train["final"], train["room"]), (test["final"], test["room"]), cfg.l2),
    }
    out_of_view = test["in_view"] == 0
    for name, key in (("seen_so_far", "state"), ("seen_so_far_z", "z")):
        report[name] = readout_auc(
            (train[key], train["seen_t"]), (test[key], test["seen_t"]), cfg.l2, score_where=out_of_view
        )
    lags = {}
    for i, lag in enumerate(cfg.lags):
        tr_rows, te_rows = train["lagged"][:, i, 0] >= 0, test["lagged"][:, i, 0] >= 0
        targets = train["lagged"][tr_rows, i], test["lagged"][te_rows, i]
        lags[str(lag)] = {
            "state": readout_auc((train["state"][tr_rows], targets[0]), (test["state"][te_rows], targets[1]), cfg.l2),
            "embedding": readout_auc((train["z"][tr_rows], targets[0]), (test["z"][te_rows], targets[1]), cfg.l2),
        }
    return {
        "agent": agent,
        "config": asdict(cfg),
        "readouts": report,
        "lags": lags,
        "seen_fraction": round(float(test["seen"].sum() / max(test["room"].sum(), 1)), 4),
        "seconds": round(time.perf_counter() - start, 1),
    }


def format_report(result: dict[str, Any]) -> str:
    a = result["agent"]
    names = "shapes" if result["config"].get("target") == "shape" else "colours"
    read = f"; {a['reader']} reading its episodes" if a.get("reader") else ""
    lines = [
        f"{a['kind']} agent ({a['checkpoint'] or 'untrained'}, {a['frames']:,} frames{read}); {names} in view "
        f"per frame and seen per episode, held-out ROC AUC (0.5 = none)",
        f"{'readout':<14} {'input':<24} {'target':<31} {'AUC':>6} {'test n':>7} {'top-1 (one in view)':>21}",
    ]
    what = {
        "perception": ("frame embedding z_t", f"{names} in view at t"),
        "current": ("state after frame t", f"{names} in view at t"),
        "memory": ("final state", f"{names} seen in the episode"),
        "room": ("final state", f"{names} in the room"),
        "seen_so_far": ("state after frame t", "seen in 0..t, out of view now"),
        "seen_so_far_z": ("frame embedding z_t", "seen in 0..t, out of view now"),
    }
    for name, r in result["readouts"].items():
        auc = "  n/a" if r["auc"] is None else f"{r['auc']:.3f}"
        top = r.get("top1")
        top1 = (
            ""
            if not top or top["accuracy"] is None
            else f"{top['accuracy']:.3f} (n {top['n']}, 1/{1 / top['chance']:.0f})"
        )
        lines.append(f"{name:<14} {what[name][0]:<24} {what[name][1]:<31} {auc:>6} {r['test_n']:>7} {top1:>21}")
    lines.append(f"the agent had {result['seen_fraction']:.0%} of the test rooms' {names} in view at some step")
    if result.get("lags"):
        lines.append(f"memory horizon, {names} in view k steps ago, read from:")
        lines.append(f"{'k':>4} {'state_t':>8} {'z_t':>8}")
        for lag, r in result["lags"].items():
            cells = ["  n/a" if x["auc"] is None else f"{x['auc']:.3f}" for x in (r["state"], r["embedding"])]
            lines.append(f"{lag:>4} {cells[0]:>8} {cells[1]:>8}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.diagnostics.readout [--checkpoint DIR | --untrained KIND] [--json] [--episodes N] ...``."""
    parser = argparse.ArgumentParser(prog="python -m lab.diagnostics.readout", description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="checkpoint folder (default: checkpoints/simcore_cpu_distinct)")
    parser.add_argument("--untrained", metavar="KIND", help="read a random-weights agent of this kind instead")
    parser.add_argument(
        "--reader",
        metavar="untrained|CKPT|RUN",
        help="record this network's embeddings and states on the checkpoint's episodes: 'untrained' (the "
        "checkpoint's architecture at its run's initial weights), another checkpoint, or a finished "
        "lab.diagnostics.supervised run's folder (its trained network)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--from", dest="from_file", metavar="FILE", help="print a saved --json report as a table")
    config_arguments(parser, ReadoutConfig)
    args = parser.parse_args(argv)
    if args.from_file:
        with open(args.from_file) as fh:
            print(format_report(json.load(fh)))
        return
    torch.set_num_threads(1)
    cfg = replace_arguments(ReadoutConfig(), args)
    try:
        result = run(args.checkpoint, cfg, untrained_agent=args.untrained, reader=args.reader)
    except ValueError as err:
        parser.error(str(err))
    print(json.dumps(result, indent=2) if args.json else format_report(result))


if __name__ == "__main__":
    main()

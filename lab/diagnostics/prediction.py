"""Does SimCore's prediction use the agent's state?  A check of its generative model.

SimCore is meant to make the agent's state predictive: the simulation network, started from the
agent state at time t and fed the actions, conditions a ConvDRAW model of the frame at t + k.  But
a ConvDRAW's *posterior* reads the target frame itself.  When GECO's multiplier lambda grows large
(the reconstruction target ``kappa`` is out of reach), the KL term that ties the posterior to the
state-conditioned *prior* weighs ``1 / lambda`` of the loss, the posterior can carry the whole frame
through its latents, and the agent state is no longer asked to predict anything.  The training
metrics show lambda and the KL; this tool measures the consequence on held-out episodes:

* ``posterior``: the reconstruction error (per-pixel MSE of the likelihood mean, SimCore's ``err``)
  with latents from the posterior, which sees the target: what training optimises;
* ``prior``: the error of frames drawn from the prior given the simulated state (no target seen):
  the model's actual prediction, averaged over ``samples`` draws;
* ``prior_other_room``: the same prior, given the simulated state of *another* episode of the batch
  (other room, other start and offset): what the prediction is worth without this room's state;
* baselines: ``copy`` (the frame at t, as if nothing moved) and ``mean_frame`` (the average target).

``state_gain = prior_other_room - prior`` is what the agent's state is worth to the prediction
(with a 95% interval over episodes); ``posterior`` far below ``prior`` says the posterior, not the
state, does the predicting.  Reported overall and per offset k.

Episodes are the scripted random walk's (:func:`lab.diagnostics.supervised.collect_episodes`) on held-out
room seeds, read by the agent's own network.  It needs the simulation network and ConvDRAW: a
training checkpoint (``runs/NAME``) or an export that keeps them (``head.safetensors``, as
``checkpoints/simcore_cpu_distinct`` does).

    python -m lab.diagnostics.prediction --checkpoint checkpoints/simcore_cpu_distinct --episodes 64 --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from agents.auxiliary import SimCoreAuxLoss, make_auxiliary_losses
from agents.checkpoint import CheckpointError, load_checkpoint
from agents.loading import load_agent
from agents.nets import frames_to_float
from agents.predictive.simcore import downsample_frames, object_map
from agents.predictive.simulation import gather_time
from agents.probing.evaluate import eval_seeds
from agents.probing.recency import steps_since_in_view
from env.cli import config_arguments, replace_arguments
from lab.diagnostics.episodes import Episodes, collect_episodes, time_major

PREDICTION_BLOCK = 302  # seed block of this tool's rooms (lab.diagnostics.supervised uses 300 and 301)
ERRORS = ("posterior", "prior", "prior_other_room", "prior_mean", "prior_mean_other_room", "copy", "mean_frame")
"""Per-pixel MSE per prediction.  ``posterior`` and ``prior`` are likelihood means under *sampled* latents (one
posterior draw; the prior averaged over ``samples`` draws' errors); ``prior_mean`` is the error of the mean of the
prior's draws, an estimate of the predictive mean, to set beside the point predictions ``copy`` and
``mean_frame`` (a sample's error is the mean's plus the draws' spread: comparing it with a point prediction mixes
sampling variance into the comparison)."""
PARTS = ("object", "room", "remembered")
"""Where the modelled values are: ``object`` pixels, ``room`` pixels (walls, floor, sky), and ``remembered``: object
pixels of the target frame showing an object that was in view (>= ``SEEN_PIXELS``) at some step before the
simulation's start t and is not in view at t, so a prediction of it must come from the state's memory."""
SPLIT_COLUMNS = tuple(f"{part}_values" for part in PARTS) + tuple(
    f"{which}_{part}_sq" for which in ("posterior", "prior", "prior_other_room") for part in PARTS
)
"""Per prediction, with episodes that carry object maps: the modelled values in each part (soft, from each
modelled pixel's share) and the posterior's and prior's (own state, another room's) squared error summed over them."""


@dataclass(frozen=True)
class PredictionConfig:
    """One check of a SimCore agent's predictions."""

    episodes: int = 64
    """Held-out scripted-explorer episodes."""
    batch: int = 16
    """Episodes per forward pass (also the pool the other-room states are drawn from)."""
    samples: int = 4
    """Prior draws averaged per prediction."""
    seed: int = 0
    """Seed of the rooms, the explorer, the overshoots and the draws."""

    def __post_init__(self) -> None:
        for name in ("episodes", "samples"):
            if getattr(self, name) < 1:
                raise ValueError(f"PredictionConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.batch < 2:
            raise ValueError(
                f"PredictionConfig.batch must be >= 2 (other-room states come from the batch), got {self.batch}"
            )


def load_simcore(checkpoint: str) -> tuple[Any, SimCoreAuxLoss, Any]:
    """The agent, its trained SimCore head (simulation network + ConvDRAW, GECO state) and the checkpoint."""
    ckpt = load_checkpoint(checkpoint)
    if ckpt.config.agent != "simcore":
        raise CheckpointError(f"{ckpt.folder}: a {ckpt.config.agent} agent has no SimCore model to check")
    if ckpt.head_state is None:
        raise CheckpointError(
            f"{ckpt.folder}: this export keeps no SimCore head (head.safetensors); re-export it from its training "
            "run with python -m agents.export, or pass the run (runs/NAME)"
        )
    policy = load_agent(checkpoint)
    head = make_auxiliary_losses(ckpt.config, policy.model)[0]  # built as the run built it
    try:
        head.load_state_dict(ckpt.head_state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{ckpt.folder}: the SimCore state does not fit the run's config ({e})") from e
    return policy, head.eval(), ckpt


@torch.no_grad()
def measure(model: Any, head: SimCoreAuxLoss, episodes: Episodes, cfg: PredictionConfig) -> dict[str, np.ndarray]:
    """Per valid prediction: its episode, its offset k and each error of :data:`ERRORS`, plus the KL."""
    sc = head.simcore.cfg
    gen = torch.Generator().manual_seed(cfg.seed)
    mean_frame = downsample_frames(frames_to_float(torch.from_numpy(episodes.frames)), sc.target_downsample).mean(0)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("episode", "offset", "kl", *ERRORS)}
    split = episodes.object_slots is not None  # the object and room pixels' errors apart
    if split:
        cols |= {k: [] for k in SPLIT_COLUMNS}
    if sc.oracle_condition and not split:
        raise ValueError("the oracle-conditioned head needs episodes collected with their object maps")
    n = len(episodes.objects)
    for first in tqdm(range(0, n, cfg.batch), desc="predict", unit="batch", file=sys.stderr, leave=False):
        rows = np.arange(first, min(n, first + cfg.batch))
        if len(rows) < 2:
            break  # a last batch of one episode has no other room
        frames, prev_action, prev_reward, notdone, actions = time_major(episodes, rows)
        out = model(frames, prev_action, prev_reward, notdone)
        sim = head.simulation(out.states, actions, notdone, generator=gen)
        m, b = sim.valid.shape

        targets, current = (
            downsample_frames(frames_to_float(gather_time(frames, time)), sc.target_downsample)
            for time in (sim.target_time, sim.start)
        )  # [M * B, 3, h, w] each
        states = sim.states.reshape(m * b, -1)
        other = sim.states.roll(1, dims=1).reshape(m * b, -1)  # column b gets column b-1's simulation
        draw = head.simcore.draw
        share = oracle = None
        if split:  # each modelled pixel's object share [M * B, 1, h, w]
            mask = gather_time(episodes.object_mask(rows), sim.target_time).reshape(m * b, 1, *frames.shape[2:4])
            share = downsample_frames(mask.float(), sc.target_downsample)
            oracle = object_map(targets, share) if sc.oracle_condition else None
            remembered = downsample_frames(
                remembered_mask(episodes, rows, sim.start, sim.target_time).reshape(m * b, 1, *frames.shape[2:4]),
                sc.target_downsample,
            )
        with torch.random.fork_rng():  # the draws' noise: reproducible, and the caller's RNG is left alone
            torch.manual_seed(int(torch.randint(2**31 - 1, (1,), generator=gen)))
            post = draw(states, targets, oracle)
            own_draws = _prior_draws(draw, states, cfg.samples, oracle)  # [samples, N, 3, h, w]
            other_draws = _prior_draws(draw, other, cfg.samples, oracle)
        prior_sq, other_sq = ((d - targets).pow(2).mean(0) for d in (own_draws, other_draws))  # mean over draws
        prior, prior_other = prior_sq.mean((1, 2, 3)), other_sq.mean((1, 2, 3))
        if share is not None:
            keep_np = sim.valid.reshape(-1).numpy()
            weights = {"object": share, "room": 1 - share, "remembered": remembered}
            squares = {"posterior": (post.mean - targets).pow(2), "prior": prior_sq, "prior_other_room": other_sq}
            parts = {f"{part}_values": 3 * w.sum((1, 2, 3)) for part, w in weights.items()}
            for which, sq in squares.items():
                parts |= {f"{which}_{part}_sq": (sq * w).sum((1, 2, 3)) for part, w in weights.items()}
            for name, value in parts.items():
                cols[name].append(value.numpy()[keep_np])
        errs = {
            "posterior": post.err,
            "prior": prior,
            "prior_other_room": prior_other,
            "prior_mean": (own_draws.mean(0) - targets).pow(2).mean((1, 2, 3)),
            "prior_mean_other_room": (other_draws.mean(0) - targets).pow(2).mean((1, 2, 3)),
            "copy": (current - targets).pow(2).mean((1, 2, 3)),
            "mean_frame": (mean_frame - targets).pow(2).mean((1, 2, 3)),
        }
        keep = sim.valid.reshape(-1)
        cols["episode"].append(np.repeat(rows[None], m, 0).reshape(-1)[keep.numpy()])
        cols["offset"].append(sim.offset.reshape(-1)[keep].numpy())
        cols["kl"].append(post.kl[keep].numpy())
        for name, e in errs.items():
            cols[name].append(e[keep].numpy())
    return {k: np.concatenate(v) for k, v in cols.items()}


def remembered_mask(episodes: Episodes, rows: np.ndarray, start: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per prediction ``[M, B]`` (start ``t``, target time ``t + k``), which pixels of its target frame show an
    object that was in view (>= ``SEEN_PIXELS`` pixels) in some frame before ``t`` and is not in view at ``t``:
    ``[M, B, H, W]`` float, from the segmentation (privileged)."""
    slots = torch.from_numpy(episodes.object_slots[rows].astype(np.int64))  # [B, T, H, W], -1 for the room
    b, steps = slots.shape[:2]
    kinds = int(max(episodes.object_slots.max(), 0)) + 1
    counts = F.one_hot(slots.clamp(min=0).flatten(2), kinds).mul((slots >= 0).flatten(2)[..., None]).sum(2)
    pixels = counts.numpy()  # [B, T, slots]: each object's visible pixels per frame
    since = np.stack([steps_since_in_view(pixels, t) for t in range(steps)], 1)  # [B, T, slots]
    out_of_view = torch.from_numpy(since >= 1)  # seen before t, not in view at t
    columns = torch.arange(b)
    held = out_of_view[columns, start.clamp(max=steps - 1)]  # [M, B, slots]
    shown = slots.transpose(0, 1)[target, columns]  # [M, B, H, W] slot of each target pixel
    picked = held.gather(2, shown.clamp(min=0).flatten(2)).view_as(shown)
    return (picked & (shown >= 0)).float()


def _prior_draws(draw: Any, states: torch.Tensor, samples: int, oracle: torch.Tensor | None = None) -> torch.Tensor:
    """Frames (likelihood means) drawn from the prior given ``states``, ``[samples, N, 3, h, w]`` (``oracle``: the
    targets' object maps, for the oracle-conditioned head)."""
    return torch.stack([draw.sample(states, oracle) for _ in range(samples)])


def _episode_mean_ci(values: np.ndarray, episode: np.ndarray) -> tuple[float, list[float]]:
    """Mean over predictions and a 95% normal interval from the spread of per-episode means."""
    per_episode = np.array([values[episode == e].mean() for e in np.unique(episode)])
    half = 1.96 * per_episode.std(ddof=1) / np.sqrt(len(per_episode)) if len(per_episode) > 1 else float("nan")
    mean = float(values.mean())
    return mean, [round(mean - half, 6), round(mean + half, 6)]


def _pooled_gain_ci(table: dict[str, np.ndarray], sel: np.ndarray, part: str) -> tuple[float, list[float], int]:
    """Another room's state's prior error minus this room's on ``part``'s values (pooled per value), with a 95%
    normal interval from the spread of per-episode pooled gains (episodes with none of those values left out),
    and how many episodes had some."""
    values = table[f"{part}_values"][sel]
    gain_sq = table[f"prior_other_room_{part}_sq"][sel] - table[f"prior_{part}_sq"][sel]
    episode = table["episode"][sel]
    total = float(values.sum())
    if total <= 1e-9:
        return float("nan"), [float("nan"), float("nan")], 0
    per_episode = []
    for e in np.unique(episode):
        v = values[episode == e].sum()
        if v > 1e-9:
            per_episode.append(gain_sq[episode == e].sum() / v)
    gain = float(gain_sq.sum()) / total
    if len(per_episode) < 2:
        return round(gain, 6), [float("nan"), float("nan")], len(per_episode)
    half = 1.96 * float(np.std(per_episode, ddof=1)) / np.sqrt(len(per_episode))
    return round(gain, 6), [round(gain - half, 6), round(gain + half, 6)], len(per_episode)


def summarise(table: dict[str, np.ndarray]) -> dict[str, Any]:
    """Overall and per-offset means of each error, the KL, and the state's gain with its interval."""
    if table["offset"].size == 0:
        raise ValueError("no valid prediction: episodes too short for the simulation's offsets")

    def block(sel: np.ndarray) -> dict[str, Any]:
        row: dict[str, Any] = {"n": int(sel.sum())}
        for name in ERRORS:
            row[name] = round(float(table[name][sel].mean()), 6)
        row["kl"] = round(float(table["kl"][sel].mean()), 3)
        gain, ci = _episode_mean_ci(table["prior_other_room"][sel] - table["prior"][sel], table["episode"][sel])
        row["state_gain"], row["state_gain_ci95"] = round(gain, 6), ci
        if "object_values" in table:  # pooled over the predictions: squared error per object (room) value
            values = {part: float(table[f"{part}_values"][sel].sum()) for part in PARTS}
            row["object_share"] = round(values["object"] / max(values["object"] + values["room"], 1e-9), 5)
            row["remembered_share"] = round(values["remembered"] / max(values["object"] + values["room"], 1e-9), 5)
            for which in ("posterior", "prior", "prior_other_room"):
                for part in PARTS:
                    pooled = float(table[f"{which}_{part}_sq"][sel].sum()) / max(values[part], 1e-9)
                    row[f"{which}_{part}"] = round(pooled, 6)
            for part in ("object", "remembered"):  # what this room's state saves the prior on these pixels
                gain, ci, rooms = _pooled_gain_ci(table, sel, part)
                row[f"{part}_state_gain"], row[f"{part}_state_gain_ci95"] = gain, ci
                row[f"{part}_state_gain_rooms"] = rooms
        return row

    everything = np.ones_like(table["offset"], dtype=bool)
    return {
        "overall": block(everything),
        "per_offset": {str(k): block(table["offset"] == k) for k in np.unique(table["offset"])},
    }


def run(checkpoint: str, cfg: PredictionConfig) -> dict[str, Any]:
    """Collect held-out episodes, measure, summarise (see the module docstring)."""
    start = time.perf_counter()
    torch.manual_seed(cfg.seed)
    policy, head, ckpt = load_simcore(checkpoint)
    seeds = eval_seeds(cfg.seed, PREDICTION_BLOCK, cfg.episodes)
    episodes = collect_episodes(policy.env_cfg, seeds, cfg.seed, "rooms", object_maps=True)  # the parts apart
    result = summarise(measure(policy.model, head, episodes, cfg))
    sc = head.simcore
    return {
        "agent": {"checkpoint": str(ckpt.folder), "frames": ckpt.counters.frames},
        "geco": {
            "kappa": sc.cfg.kappa,
            "lambda": round(float(sc.geco_log_multiplier.exp()), 3),
            "constraint_ma": round(float(sc.geco_constraint_ma), 6),
        },
        **result,
        "config": asdict(cfg),
        "seconds": round(time.perf_counter() - start, 1),
    }


def format_report(result: dict[str, Any]) -> str:
    g = result["geco"]
    lines = [
        f"{result['agent']['checkpoint']} ({result['agent']['frames']:,} frames): GECO kappa {g['kappa']}, "
        f"lambda {g['lambda']:,}; per-pixel MSE of predicted frames (held-out)",
        f"{'offset':>6} {'n':>6} {'posterior':>9} {'prior':>8} {'other rm':>8} {'copy':>8} {'mean fr':>8} "
        f"{'KL':>8} {'state gain [95% CI]':>28}",
    ]
    rows = [("all", result["overall"])] + list(result["per_offset"].items())
    for name, r in rows:
        lo, hi = r["state_gain_ci95"]
        lines.append(
            f"{name:>6} {r['n']:>6} {r['posterior']:>9.5f} {r['prior']:>8.5f} {r['prior_other_room']:>8.5f} "
            f"{r['copy']:>8.5f} {r['mean_frame']:>8.5f} {r['kl']:>8.1f} {r['state_gain']:>9.5f} "
            f"[{lo:.5f}, {hi:.5f}]"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.diagnostics.prediction --checkpoint RUN [--json] [--episodes N] ...``."""
    p = argparse.ArgumentParser(prog="python -m lab.diagnostics.prediction", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="a SimCore training run or checkpoint folder (not an export)")
    config_arguments(p, PredictionConfig)
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--out", default=None, help="also write the JSON report to this file")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    args = p.parse_args(argv)
    try:
        cfg = replace_arguments(PredictionConfig(), args)
        torch.set_num_threads(args.threads)
        result = run(args.checkpoint, cfg)
    except (ValueError, CheckpointError) as e:
        raise SystemExit(f"error: {e}") from None
    if args.out:
        with open(args.out, "w") as f:
            f.write(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result) if args.json else format_report(result))


if __name__ == "__main__":
    main()

"""Can the agent's encoder see what the questions ask?  Single frames -> colour and shape, from fresh weights.

    python -m lab.diagnostics.perception --checkpoint C --minutes 8 --seed 0 --json [--png confusion.png]
    python -m lab.diagnostics.perception --preset cpu_small --minutes 8 --json     # a preset, no checkpoint

The perception ceiling of a room and an encoder: C's encoder architecture (its ``NetConfig``: the conv stack, the
pixel normalisation, the embedding's LayerNorm) is built from fresh weights and trained, with two linear heads on
the frame embedding, to name the colour and the shape of the largest object in view.  Labels come from the
segmentation render (privileged; never shown to the network).  Frames come from thousands of fresh rooms of C's
room config, walked by the scripted explorer; a frame is used when its largest object has at least
``min_pixels`` visible pixels.  One core renders about a tenth of what a training core consumes, so a generator
process on the other core streams new rooms into a replay buffer while the main process trains on it with
random shifts of up to ``shift`` pixels.  Accuracy is measured on frames of held-out rooms (a seed block apart
from every other tool's), with Wilson intervals, a curve over training time and the shape confusion matrix.

What it tells: an RL agent or a probe cannot read about an object more than this network, trained on the
answers directly, can see of it in one frame.  If shape stays low here, no agent will learn shape questions.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from agents.checkpoint import load_checkpoint
from agents.config import PRESETS as TRAIN_PRESETS
from agents.config import preset as train_preset
from agents.nets import NetConfig, make_encoder, standardise_frames
from agents.probing.evaluate import wilson_interval
from env.catalog import COLORS
from env.cli import config_arguments, replace_arguments
from env.config import PRESETS as ENV_PRESETS
from env.config import EnvConfig
from env.config import preset as env_preset

PERCEPTION_BLOCK = 400  # seed block of this tool's rooms: train 400..., held-out 401..., apart from other tools
SEED_STRIDE = 1_000_000


@dataclass(frozen=True)
class PerceptionConfig:
    """Budget, data and optimiser of one perception measurement."""

    minutes: float = 8.0
    """Training time, minutes of wall clock (the held-out set's rendering before it is not counted)."""
    seed: int = 0
    """Seed of the rooms, the explorer, the batches and the initialisation."""
    test_rooms: int = 300
    """Held-out rooms whose frames are scored."""
    min_pixels: int = 50
    """A frame is used when its largest object has at least this many visible pixels."""
    views_per_room: int = 40
    """Camera poses rendered in each fresh room."""
    min_distance: float = 0.5
    """Nearest the camera stands to the object it looks at, metres (from the object's centre)."""
    max_distance: float = 2.5
    """Farthest, metres."""
    batch_size: int = 128
    """Frames per update."""
    learning_rate: float = 1e-3
    """Adam's step size."""
    shift: int = 3
    """Random translation of training frames, up to this many pixels each way (edge padding)."""
    buffer_frames: int = 60_000
    """Replay buffer of generated frames; the oldest are dropped beyond it."""
    eval_every_seconds: float = 60.0
    """How often the held-out accuracy is measured for the curve."""
    generators: int = 1
    """Processes rendering training rooms beside the trainer."""

    def __post_init__(self) -> None:
        if not self.minutes > 0:
            raise ValueError(f"minutes must be > 0, got {self.minutes}")
        for name in ("test_rooms", "min_pixels", "views_per_room", "batch_size", "buffer_frames", "generators"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.shift < 0:
            raise ValueError(f"shift must be >= 0, got {self.shift}")


# ----------------------------------------------------------------------------- data
def room_frames(room: Any, seed: int, view_seed: Sequence[int], cfg: PerceptionConfig) -> tuple[np.ndarray, ...]:
    """Views of one fresh room: frames whose largest object is big enough, its colour and shape ids.

    Building a room costs about as much as a hundred renders, so each room is seen from ``views_per_room``
    camera poses: a random object, from a random side and distance, off-centre in view by up to 40% of the field
    of view and a few degrees of pitch, at a pose the agent's body may stand (inside the L, clear of every object).
    Returns ``(frames uint8 [N, H, W, 3], colour ids [N], shape ids [N], pixels [N])``.
    """
    from env.scene import circle_fits

    rng = np.random.default_rng(list(view_seed))
    shape_ids = {s: i for i, s in enumerate(room.cfg.shape_kinds)}
    room.reset(seed=seed)
    p, agent = room.physics, room.cfg.agent
    centres = p.object_centres()
    half_fov = room.cfg.hfov / 2
    frames, colours, shapes, pixels = [], [], [], []
    for _ in range(cfg.views_per_room * 4):  # poses that do not fit are drawn again
        if len(frames) >= cfg.views_per_room:
            break
        i = int(rng.integers(len(p.objects)))
        angle, distance = rng.uniform(0, 2 * math.pi), rng.uniform(cfg.min_distance, cfg.max_distance)
        xy = centres[i, :2] + distance * np.array([math.cos(angle), math.sin(angle)])
        if not circle_fits(room.cfg.room, xy, agent.radius) or (p.depths(xy, None) > 0).any():
            continue
        look = math.degrees(math.atan2(centres[i, 1] - xy[1], centres[i, 0] - xy[0]))
        pitch = math.degrees(math.atan2(centres[i, 2] - agent.eye_height, distance)) + rng.uniform(-8, 8)
        p.position, p.yaw = xy, look + rng.uniform(-0.4, 0.4) * half_fov
        p.pitch = float(np.clip(pitch, -agent.pitch_limit, agent.pitch_limit))
        p.sync()
        visible = p.visible_pixels(room.segmentation())
        if not len(visible) or visible.max() < cfg.min_pixels:
            continue
        obj = p.objects[int(visible.argmax())]
        frames.append(room.renderer.rgb(p.data, p.ego_camera, room.cfg.width, room.cfg.height))
        colours.append(COLORS.index(obj.color))
        shapes.append(shape_ids[obj.shape])
        pixels.append(int(visible.max()))
    if not frames:
        h, w = room.cfg.height, room.cfg.width
        return np.zeros((0, h, w, 3), np.uint8), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.stack(frames), np.array(colours), np.array(shapes), np.array(pixels)


def _generate(env_dict: dict[str, Any], cfg_dict: dict[str, Any], worker: int, out: Any, stop: Any) -> None:
    """Generator process: fresh training rooms, one explorer episode each, until ``stop`` is set."""
    import env  # noqa: F401  (sets up headless GL before MuJoCo loads)
    from env.room_env import RoomEnv

    torch.set_num_threads(1)
    cfg = PerceptionConfig(**cfg_dict)
    room = RoomEnv(EnvConfig.from_dict(env_dict))
    index = worker
    try:
        while not stop.is_set():
            seed = PERCEPTION_BLOCK * SEED_STRIDE + cfg.seed * 100_000 + index
            batch = room_frames(room, seed, (cfg.seed, 0, index), cfg)
            index += cfg.generators
            while not stop.is_set():
                try:
                    out.put(batch[:3], timeout=0.5)
                    break
                except queue.Full:
                    continue
    finally:
        room.close()


def held_out_frames(env_cfg: EnvConfig, cfg: PerceptionConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames of ``cfg.test_rooms`` held-out rooms (seed block ``PERCEPTION_BLOCK + 1``)."""
    from env.room_env import RoomEnv

    room = RoomEnv(env_cfg)
    parts: list[tuple[np.ndarray, ...]] = []
    try:
        for i in tqdm(range(cfg.test_rooms), desc="held-out rooms", unit="room", file=sys.stderr):
            seed = (PERCEPTION_BLOCK + 1) * SEED_STRIDE + cfg.seed * 100_000 + i
            parts.append(room_frames(room, seed, (cfg.seed, 1, i), cfg))
    finally:
        room.close()
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(3))  # type: ignore[return-value]


class ReplayBuffer:
    """The newest ``capacity`` generated frames with their labels; batches are drawn uniformly."""

    def __init__(self, capacity: int, height: int, width: int) -> None:
        self.frames = np.zeros((capacity, height, width, 3), np.uint8)
        self.colours = np.zeros(capacity, np.int64)
        self.shapes = np.zeros(capacity, np.int64)
        self.size = self.next = self.added = 0

    def add(self, frames: np.ndarray, colours: np.ndarray, shapes: np.ndarray) -> None:
        for i in range(len(frames)):
            self.frames[self.next], self.colours[self.next], self.shapes[self.next] = frames[i], colours[i], shapes[i]
            self.next = (self.next + 1) % len(self.frames)
        self.size = min(self.size + len(frames), len(self.frames))
        self.added += len(frames)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        idx = rng.integers(0, self.size, n)
        return (
            torch.from_numpy(self.frames[idx]),
            torch.from_numpy(self.colours[idx]),
            torch.from_numpy(self.shapes[idx]),
        )


# ----------------------------------------------------------------------------- network
class FrameReader(nn.Module):
    """The agent's encoder (its pixel normalisation and embedding LayerNorm included) and two linear heads."""

    def __init__(self, net: NetConfig, height: int, width: int, shapes: int) -> None:
        super().__init__()
        from agents.nets import kaiming_init

        self.encoder = make_encoder(net, height, width)
        if net.init == "kaiming":
            kaiming_init(self.encoder)
        self.norm = nn.LayerNorm(net.embedding_size) if net.embedding_norm else nn.Identity()
        self.register_buffer("pixel_mean", torch.tensor(net.pixel_mean), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(net.pixel_std), persistent=False)
        self.colour = nn.Linear(net.embedding_size, len(COLORS))
        self.shape = nn.Linear(net.embedding_size, shapes)

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """uint8 frames [N, H, W, 3] -> (colour logits [N, C], shape logits [N, S])."""
        z = self.norm(self.encoder(standardise_frames(frames, self.pixel_mean, self.pixel_std)))
        return self.colour(z), self.shape(z)


def shift_frames(frames: torch.Tensor, shift: int, generator: torch.Generator) -> torch.Tensor:
    """Each frame [N, H, W, 3] translated by up to ``shift`` pixels each way, edges repeated."""
    if shift == 0:
        return frames
    n, h, w, _ = frames.shape
    padded = F.pad(frames.permute(0, 3, 1, 2).float(), (shift,) * 4, mode="replicate")  # [N, 3, H+2s, W+2s]
    dy = torch.randint(0, 2 * shift + 1, (n,), generator=generator)
    dx = torch.randint(0, 2 * shift + 1, (n,), generator=generator)
    rows = (dy[:, None] + torch.arange(h)[None])[:, None, :, None].expand(n, 3, h, w + 2 * shift)
    out = padded.gather(2, rows)
    cols = (dx[:, None] + torch.arange(w)[None])[:, None, None, :].expand(n, 3, h, w)
    return out.gather(3, cols).round().to(torch.uint8).permute(0, 2, 3, 1).contiguous()


# ----------------------------------------------------------------------------- measuring
def wilson(correct: int, n: int) -> list[float]:
    """The Wilson score interval of a binomial proportion (evaluation's, as a list)."""
    return list(wilson_interval(correct, n))


@torch.no_grad()
def predict(model: FrameReader, frames: np.ndarray, chunk: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    model.eval()
    colours, shapes = [], []
    for i in range(0, len(frames), chunk):
        c, s = model(torch.from_numpy(frames[i : i + chunk]))
        colours.append(c.argmax(-1).numpy())
        shapes.append(s.argmax(-1).numpy())
    model.train()
    return np.concatenate(colours), np.concatenate(shapes)


def score(predicted: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    correct = int((predicted == truth).sum())
    return {"accuracy": correct / max(len(truth), 1), "ci95": wilson(correct, len(truth)), "n": int(len(truth))}


def confusion(predicted: np.ndarray, truth: np.ndarray, labels: Sequence[str]) -> dict[str, Any]:
    matrix = np.zeros((len(labels), len(labels)), np.int64)
    np.add.at(matrix, (truth, predicted), 1)
    pairs = [
        (int(matrix[i, j] + matrix[j, i]), labels[i], labels[j])
        for i in range(len(labels))
        for j in range(i + 1, len(labels))
        if matrix[i, j] + matrix[j, i]
    ]
    top = [{"pair": [a, b], "errors": n} for n, a, b in sorted(pairs, reverse=True)[:10]]
    per_class = {
        labels[i]: (float(matrix[i, i] / matrix[i].sum()) if matrix[i].sum() else None) for i in range(len(labels))
    }
    return {"labels": list(labels), "matrix": matrix.tolist(), "per_class": per_class, "most_confused": top}


def plot_confusion(result: dict[str, Any], path: str | Path) -> Path:
    """The shape confusion matrix (rows: true shape, normalised) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = result["confusion"]["labels"]
    matrix = np.array(result["confusion"]["matrix"], float)
    matrix = matrix / np.maximum(matrix.sum(1, keepdims=True), 1)
    size = max(5.0, 0.22 * len(labels) + 2)
    fig, ax = plt.subplots(figsize=(size, size))
    ax.imshow(matrix, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=7)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_xlabel("predicted shape")
    ax.set_ylabel("true shape")
    shape, colour = result["shape"], result["color"]
    ax.set_title(
        f"{result['room']}\nshape {shape['accuracy']:.2f}, colour {colour['accuracy']:.2f} "
        f"({result['config']['minutes']:g} min, {shape['n']} held-out frames)",
        fontsize=9,
    )
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def measure(net: NetConfig, env_cfg: EnvConfig, cfg: PerceptionConfig, room_name: str = "") -> dict[str, Any]:
    """Train a fresh :class:`FrameReader` for ``cfg.minutes`` and score it on held-out rooms."""
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    shift_rng = torch.Generator().manual_seed(cfg.seed)
    labels = list(env_cfg.shape_kinds)
    ctx = mp.get_context("spawn")
    out, stop = ctx.Queue(maxsize=64), ctx.Event()
    env_dict, cfg_dict = env_cfg.to_dict(), asdict(cfg)
    workers = [
        ctx.Process(target=_generate, args=(env_dict, cfg_dict, w, out, stop), daemon=True)
        for w in range(cfg.generators)
    ]
    for w in workers:
        w.start()
    buffer = ReplayBuffer(cfg.buffer_frames, env_cfg.height, env_cfg.width)
    try:
        test_frames, test_colours, test_shapes = held_out_frames(env_cfg, cfg)
        model = FrameReader(net, env_cfg.height, env_cfg.width, len(labels))
        opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)

        def drain(block: bool) -> None:
            while True:
                try:
                    frames, colours, shapes = out.get(timeout=5.0 if block else 0.0)
                except queue.Empty:
                    if block and not any(w.is_alive() for w in workers):
                        raise RuntimeError(
                            "the frame generator died; run with --generators 1 to see its error"
                        ) from None
                    if block:
                        continue
                    return
                buffer.add(frames, colours, shapes)
                block = False

        while buffer.size < cfg.batch_size:
            drain(block=True)
        curve: list[dict[str, Any]] = []
        start = last_eval = time.perf_counter()
        updates = 0
        bar = tqdm(total=int(cfg.minutes * 60), desc="perception", unit="s", file=sys.stderr)
        while (elapsed := time.perf_counter() - start) < cfg.minutes * 60:
            drain(block=False)
            frames, colours, shapes = buffer.sample(cfg.batch_size, rng)
            colour_logits, shape_logits = model(shift_frames(frames, cfg.shift, shift_rng))
            loss = F.cross_entropy(colour_logits, colours) + F.cross_entropy(shape_logits, shapes)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            updates += 1
            bar.n = int(elapsed)
            bar.set_postfix(loss=f"{loss.item():.2f}", frames=buffer.added, refresh=False)
            bar.update(0)
            if time.perf_counter() - last_eval >= cfg.eval_every_seconds:
                last_eval = time.perf_counter()
                pc, ps = predict(model, test_frames)
                point = {"minutes": elapsed / 60, "updates": updates, "frames_generated": buffer.added}
                point |= {"color": float((pc == test_colours).mean()), "shape": float((ps == test_shapes).mean())}
                curve.append(point)
                line = f"{point['minutes']:.1f} min: colour {point['color']:.3f}, shape {point['shape']:.3f}"
                bar.write(line, file=sys.stderr)  # stdout carries the report alone (--json)
        bar.close()
    finally:
        stop.set()
        for w in workers:
            w.join(timeout=10)
            if w.is_alive():
                w.terminate()
    pc, ps = predict(model, test_frames)
    curve.append(
        {
            "minutes": cfg.minutes,
            "updates": updates,
            "frames_generated": buffer.added,
            "color": float((pc == test_colours).mean()),
            "shape": float((ps == test_shapes).mean()),
        }
    )
    return {
        "room": room_name,
        "color": score(pc, test_colours),
        "shape": score(ps, test_shapes),
        "chance": {"color": 1 / len(COLORS), "shape": 1 / len(labels)},
        "confusion": confusion(ps, test_shapes, labels),
        "curve": curve,
        "updates": updates,
        "frames_generated": buffer.added,
        "parameters": sum(p.numel() for p in model.encoder.parameters()),
        "config": asdict(cfg),
        "net": asdict(net),
        "env_config": env_cfg.to_dict(),
    }


@dataclass(frozen=True)
class PerceptionSource:
    """Whose encoder and room are measured: a checkpoint's, or a training preset's (either in another room)."""

    checkpoint: str | None = None
    """A run, checkpoint or exported folder: its encoder and room."""
    preset: str | None = None
    """A training preset instead of a checkpoint (cpu, cpu_small)."""
    room: str | None = None
    """Another room than the checkpoint's or preset's."""
    net: str | None = None
    """JSON of NetConfig fields to change, e.g. '{"conv_head": "pool"}'."""


def resolve(checkpoint: str | None, preset_name: str | None, env_name: str | None) -> tuple[NetConfig, EnvConfig, str]:
    """The encoder config and the room of a checkpoint, or of a training preset (optionally in another room)."""
    if (checkpoint is None) == (preset_name is None):
        raise ValueError("give exactly one of --checkpoint C and --preset NAME")
    if checkpoint is not None:
        ckpt = load_checkpoint(checkpoint)
        net, env_cfg, name = ckpt.config.net, EnvConfig.from_dict(ckpt.env_config), str(checkpoint)
        if env_name is not None:
            env_cfg, name = env_preset(env_name), f"{checkpoint} in {env_name}"
        return net, env_cfg, name
    cfg = train_preset(preset_name)
    room = env_name or cfg.env_preset
    return cfg.net, env_preset(room), f"preset {preset_name}, room {room}"


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.diagnostics.perception``: train C's encoder on single frames, print held-out accuracy."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m lab.diagnostics.perception", description=__doc__.split("\n\n")[0])
    options = {"preset": {"choices": sorted(TRAIN_PRESETS)}, "room": {"choices": sorted(ENV_PRESETS)}}
    config_arguments(parser, PerceptionSource, options=options, title="the encoder and room")
    config_arguments(parser, PerceptionConfig)
    parser.add_argument("--threads", type=int, default=1, help="torch threads of the trainer")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--png", default=None, help="write the shape confusion matrix here")
    parser.add_argument("--out", default=None, help="write the JSON here too")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        source = replace_arguments(PerceptionSource(), args)
        net, env_cfg, name = resolve(source.checkpoint, source.preset, source.room)
        if source.net:
            net = replace(net, **json.loads(source.net))
        cfg = replace_arguments(PerceptionConfig(), args)
    except (ValueError, TypeError, json.JSONDecodeError) as e:
        sys.exit(f"error: {e}")
    result = measure(net, env_cfg, cfg, name)
    if args.png:
        result["png"] = str(plot_confusion(result, args.png))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "env_config"}, indent=2))
    else:
        print(
            f"{name}: colour {result['color']['accuracy']:.3f} {result['color']['ci95']}, "
            f"shape {result['shape']['accuracy']:.3f} {result['shape']['ci95']} on {result['shape']['n']} frames"
        )
        for pair in result["confusion"]["most_confused"][:5]:
            print(f"  confused {pair['pair'][0]} / {pair['pair'][1]}: {pair['errors']}")


if __name__ == "__main__":
    main()

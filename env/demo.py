"""Demo: one episode of the room, written as an egocentric GIF and a top-down map.

``python -m env.demo --out out/demo --seed 0 --steps 300 --room cpu`` (the scripted explorer acts).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from env.cli import config_arguments, parse_config
from env.config import PRESETS, preset
from env.explorer import RandomWalkExplorer


@dataclass(frozen=True)
class DemoConfig:
    """One scripted episode written as pictures."""

    out: str = "out/demo"
    """Folder for ego.gif, map.png, episode.json."""
    seed: int = 0
    """Room and policy seed."""
    steps: int = 300
    """Agent steps (at most the episode length)."""
    room: str = "paper"
    """Room preset (env.config)."""


def run(out: Path, seed: int = 0, steps: int = 300, room: str = "paper", upscale: int = 4) -> dict:
    """Run the explorer ``steps`` steps in the ``room`` preset; write ``ego.gif``, ``map.png`` and ``episode.json``."""
    from env.room_env import RoomEnv

    cfg = preset(room)
    env = RoomEnv(cfg)
    obs, info = env.reset(seed=seed)
    policy = RandomWalkExplorer.for_room(np.random.default_rng(seed), cfg)
    frames, total = [obs["rgb"]], 0.0
    for _ in tqdm(range(steps), desc="demo episode", unit="step"):
        obs, reward, _, truncated, info = env.step(policy.act(env.physics.position))
        frames.append(obs["rgb"])
        total += reward
        if truncated:
            break
    out.mkdir(parents=True, exist_ok=True)
    big = [Image.fromarray(np.kron(f, np.ones((upscale, upscale, 1), np.uint8))) for f in frames[::2]]
    big[0].save(out / "ego.gif", save_all=True, append_images=big[1:], duration=1000 * 2 // 30, loop=0)
    Image.fromarray(env.render_map()).save(out / "map.png")
    summary = {
        "seed": seed,
        "steps": len(frames) - 1,
        "reward": total,
        "visits": info["visits"],
        "objects": [{"shape": o.shape, "color": o.color, "size": o.size} for o in info["objects"]],
    }
    (out / "episode.json").write_text(json.dumps(summary, indent=2))
    env.close()
    return summary


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m env.demo [--out DIR] [--seed S] [--room NAME]``: play one scripted episode, write its GIF and map."""
    parser = argparse.ArgumentParser(prog="python -m env.demo", description=__doc__.splitlines()[0])
    config_arguments(parser, DemoConfig, options={"room": {"choices": sorted(PRESETS)}}, title="the demo")
    cfg, _ = parse_config(parser, DemoConfig(), argv)
    summary = run(Path(cfg.out), cfg.seed, cfg.steps, cfg.room)
    print(f"wrote {cfg.out}/ego.gif, map.png, episode.json: {summary['steps']} steps, reward {summary['reward']:.0f}")


if __name__ == "__main__":
    main()

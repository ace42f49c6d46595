"""Rollout speed: evaluation's batch-1 loop against :func:`agents.rollout.rollout` at each batch size.

    python -m lab.benchmarks.rollout [--checkpoint C] [--episodes 32] [--batch-sizes 1,16,32] [--json]

one torch thread, in the checkpoint's room (default: an untrained ``cpu`` preset agent); prints agent
steps per second.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from agents.nets import make_agent
from agents.rollout import rollout
from env.cli import config_arguments, replace_arguments


# ----------------------------------------------------------------------------- benchmark
def benchmark(checkpoint: str | None, episodes: int, batch_sizes: Sequence[int], seed: int = 0) -> dict[str, Any]:
    """Agent steps per second of evaluation's batch-1 loop and of :func:`rollout` at each batch size."""
    from agents.config import preset
    from agents.loading import LoadedAgent, load_agent
    from agents.probe import QAProbe
    from agents.probing.evaluate import play_episode
    from env.config import preset as env_preset
    from env.questions.wrapper import QuestionWrapper
    from env.room_env import RoomEnv

    if checkpoint is not None:
        agent = load_agent(checkpoint, probe="trained")
    else:
        cfg = preset("cpu")
        env_cfg = env_preset(cfg.env_preset)
        torch.manual_seed(seed)
        model = make_agent("lstm", cfg.net, env_cfg.height, env_cfg.width).eval()
        agent = LoadedAgent(model, env_cfg, None, QAProbe(cfg.probe).eval())  # type: ignore[arg-type]
    seeds = [seed * 100_000 + i for i in range(episodes)]
    rooms = [QuestionWrapper(RoomEnv(agent.env_cfg), levels=("color",)) for _ in range(max(batch_sizes))]
    result: dict[str, Any] = {"episodes": episodes, "episode_steps": agent.env_cfg.episode_steps}
    try:
        policy = torch.Generator().manual_seed(seed)
        start = time.perf_counter()
        for s in seeds:
            play_episode(agent, rooms[0], s, "color", policy)
        result["play_episode (batch 1)"] = episodes * agent.env_cfg.episode_steps / (time.perf_counter() - start)
        for n in batch_sizes:
            start = time.perf_counter()
            done = rollout(agent.model, rooms[:n], seeds, options={"level": "color"}, generator=policy)
            result[f"rollout (batch {n})"] = float(done.lengths.sum()) / (time.perf_counter() - start)
    finally:
        for room in rooms:
            room.close()
    return result


@dataclass(frozen=True)
class RolloutBenchConfig:
    """What the rollout benchmark plays."""

    episodes: int = 32
    """Episodes per measurement."""
    batch_sizes: tuple[int, ...] = (1, 16, 32)
    """Rollout batch sizes measured."""


def main(argv: Sequence[str] | None = None) -> None:
    """CLI of the benchmark; prints agent steps per second (see the module doc)."""
    parser = argparse.ArgumentParser(prog="python -m lab.benchmarks.rollout", description="rollout speed benchmark")
    parser.add_argument("--checkpoint", default=None, help="checkpoint with a probe (default: untrained cpu agent)")
    config_arguments(parser, RolloutBenchConfig)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    cfg = replace_arguments(RolloutBenchConfig(), args)
    torch.set_num_threads(1)
    result = benchmark(args.checkpoint, cfg.episodes, list(cfg.batch_sizes))
    if args.json:
        print(json.dumps(result, indent=2))
        return
    base = result["play_episode (batch 1)"]
    for name, value in result.items():
        if name.endswith(")"):
            print(f"{name:<24} {value:>8.0f} steps/s  x{value / base:.2f}")


if __name__ == "__main__":
    main()

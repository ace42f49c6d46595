"""Benchmark of the room: environment steps per second (``python -m lab.benchmarks.room [--json] [--seconds S]``).

Measures, with random actions and 20 objects: one env on one core at 96x72 (the
paper's resolution, ``steps_per_second``), one env at the ``cpu`` preset's training
resolution, and one env per core in separate processes.  Also splits a step's time
into kinematics, the visit test (reward) and rendering.  Figures are medians over
short windows, since the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from env.cli import config_arguments, parse_config
from env.config import EnvConfig, preset


@dataclass(frozen=True)
class RoomBenchConfig:
    """How long the room is measured, and on how many processes."""

    seconds: float = 40.0
    """Time budget of the four measurements together (plus start-up)."""
    processes: int | None = None
    """Processes for the all-cores figure; none: one per core."""

    def __post_init__(self) -> None:
        if self.seconds <= 0:
            raise ValueError("--seconds must be > 0")
        if self.processes is not None and self.processes < 1:
            raise ValueError("--processes must be >= 1")


def _windows(env, seconds: float, rng: np.random.Generator, fixed: bool, windows: int = 5) -> list[float]:
    rates = []
    per = seconds / windows
    for _ in range(windows):
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < per:
            _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
            n += 1
            if term or trunc:
                env.reset(options={"num_objects": env.cfg.max_objects} if fixed else None)
        rates.append(n / (time.perf_counter() - t0))
    return rates


def bench_one(cfg: EnvConfig, seconds: float, seed: int = 0, fixed: bool = True) -> dict[str, float]:
    """Steps/s of one env in this process (median of 5 windows), plus a per-step time breakdown in µs.

    ``fixed``: every episode has ``max_objects`` objects; otherwise the config's own range (resets included).
    """
    import torch  # noqa: F401  (import cost out of the timed region; the trainer has it loaded)

    from env.room_env import RoomEnv

    env = RoomEnv(cfg)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed, options={"num_objects": cfg.max_objects} if fixed else None)
    for _ in range(200):  # warm up: llvmpipe compiles its shaders on the first frames
        env.step(int(rng.integers(env.action_space.n)))
    rates = _windows(env, seconds * 0.7, rng, fixed)
    # Breakdown: time each part of a step separately.
    from env.actions import action_spec

    p, parts = env.physics, {"kinematics": 0.0, "reward": 0.0, "render": 0.0}
    n = 0
    t_end = time.perf_counter() + seconds * 0.3
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        p.apply(action_spec(int(rng.integers(26))))
        p.sync()
        t1 = time.perf_counter()
        env.task.reward(p)
        t2 = time.perf_counter()
        env.renderer.rgb(p.data, p.ego_camera, cfg.width, cfg.height)
        t3 = time.perf_counter()
        parts["kinematics"] += t1 - t0
        parts["reward"] += t2 - t1
        parts["render"] += t3 - t2
        n += 1
    env.close()
    out = {"steps_per_second": statistics.median(rates), "min": min(rates), "max": max(rates)}
    out.update({f"us_{k}": v / max(n, 1) * 1e6 for k, v in parts.items()})
    return out


def _worker(cfg: EnvConfig, seconds: float, seed: int, queue) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    queue.put(bench_one(cfg, seconds, seed)["steps_per_second"])


def bench_parallel(cfg: EnvConfig, seconds: float, processes: int) -> float:
    """Total steps/s of ``processes`` envs, one per process, running at once."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(cfg, seconds, i, queue)) for i in range(processes)]
    for proc in procs:
        proc.start()
    total = sum(queue.get(timeout=seconds * 10 + 120) for _ in procs)
    for proc in procs:
        proc.join()
    return total


def run(seconds: float = 40.0, processes: int | None = None) -> dict:
    """Run the four measurements in about ``seconds`` (plus start-up) and return the figures as one dict."""
    seconds = seconds / 4
    processes = processes or os.cpu_count() or 1
    paper = replace(preset("paper"), max_objects=20, min_objects=20)
    cpu = replace(preset("cpu"), max_objects=20, min_objects=20, room=replace(preset("paper").room))
    one = bench_one(paper, seconds)
    low = bench_one(cpu, seconds)
    cpu_preset = bench_one(preset("cpu"), seconds, fixed=False)
    return {
        "cpu_preset": cpu_preset,
        "steps_per_second": one["steps_per_second"],
        "paper_96x72_20_objects": one,
        "cpu_resolution": f"{cpu.width}x{cpu.height}",
        "cpu_resolution_20_objects": low,
        "processes": processes,
        "steps_per_second_all_cores_96x72": bench_parallel(paper, seconds, processes),
    }


def markdown_table(result: dict) -> str:
    """The README's table of a :func:`main` result."""
    one, low, c = result["paper_96x72_20_objects"], result["cpu_resolution_20_objects"], result["cpu_preset"]
    rows = [
        ("1 env, 1 core, 96x72, 20 objects", one["steps_per_second"], "1,000"),
        (f"1 env, 1 core, {result['cpu_resolution']}, 20 objects", low["steps_per_second"], "2,000"),
        ("1 env, 1 core, `cpu` preset (48x36, 2-6 objects, resets included)", c["steps_per_second"], "2,000"),
        (f"{result['processes']} envs, {result['processes']} processes, 96x72, 20 objects (total)",
         result["steps_per_second_all_cores_96x72"], ""),
    ]  # fmt: skip
    lines = ["| measurement | steps/s | target |", "|---|---:|---:|"]
    lines += [f"| {name} | {rate:,.0f} | {target} |" for name, rate, target in rows]
    split = (
        f"kinematics {one['us_kinematics']:.0f} µs, visit test {one['us_reward']:.0f} µs, "
        f"rendering {one['us_render']:.0f} µs"
    )
    return "\n".join(lines) + "\n\nPer step (96x72, 20 objects): " + split


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.benchmarks.room [--seconds 40] [--json]``: measure and print the room's speed."""
    parser = argparse.ArgumentParser(prog="python -m lab.benchmarks.room", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--from-json", type=Path, default=None, help="print the Markdown table of a saved --json run")
    config_arguments(parser, RoomBenchConfig, title="the measurements")
    cfg, args = parse_config(parser, RoomBenchConfig(), argv)
    if args.from_json is not None:
        print(markdown_table(json.loads(args.from_json.read_text())))
        return
    result = run(cfg.seconds, cfg.processes)
    if args.json:
        print(json.dumps(result))
        return
    one, low = result["paper_96x72_20_objects"], result["cpu_resolution_20_objects"]
    print(
        f"1 env, 1 core, 96x72, 20 objects: {one['steps_per_second']:.0f} steps/s "
        f"(windows {one['min']:.0f}-{one['max']:.0f})"
    )
    print(
        f"   per step: kinematics {one['us_kinematics']:.0f} µs, reward {one['us_reward']:.0f} µs, "
        f"render {one['us_render']:.0f} µs"
    )
    print(f"1 env, 1 core, {result['cpu_resolution']}, 20 objects: {low['steps_per_second']:.0f} steps/s")
    c = result["cpu_preset"]
    print(f"1 env, 1 core, the cpu preset as it is (2-6 objects, resets included): {c['steps_per_second']:.0f} steps/s")
    print(
        f"{result['processes']} envs on {result['processes']} processes, 96x72: "
        f"{result['steps_per_second_all_cores_96x72']:.0f} steps/s in total"
    )


if __name__ == "__main__":
    main()

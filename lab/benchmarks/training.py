"""End-to-end training throughput (actors + learner) per agent kind on this machine.

    python -m agents.bench [--json] [--seconds S] [--kinds lstm,cpca,...] [--preset cpu] [--backend process,ray]
                           [--rounds R] [-- TRAIN FLAGS...]

For each kind, ``python -m agents.train`` (that is, :func:`agents.training.train.run`) runs on the preset
(default ``cpu``) into a temporary folder that is deleted afterwards.  Start-up (spawning the actors,
building the rooms, the first batch) is discarded: frames/s is measured from the run's
``metrics.jsonl`` between the first and the last logged update, over about ``S`` seconds after
the first update; the run is then interrupted (SIGINT: it checkpoints and exits, as on Ctrl-C).
Flags after ``--`` go to ``agents.training.train`` unchanged (``--impala.batch_size 8``, ...).

``--backend`` names the actors' backends (``process``, ``ray``, or both): with several, each kind runs on
each backend in turn, ``R`` rounds alternating them (a shared machine's load then falls on both alike), and
the result adds each backend's median over the rounds and its ratio to the first backend's.

Output: one JSON object keyed by kind (``kind@backend`` unless the only backend is ``process``), each
``{"frames_per_second", "seconds", "updates", "frames"}`` (with several rounds: the median of the rounds'
frames/s, the other figures of the lower-middle round, and ``"rounds"``: every round's frames/s), and
``"ratio"`` entries keyed ``kind:backend/first`` (``--json``), or a table.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.config import AGENT_KINDS, PRESETS
from agents.training.train import METRICS_FILE
from env.cli import config_arguments, replace_arguments

BACKENDS = ("process", "ray")
STARTUP_TIMEOUT_SECONDS = 600.0  # the first two updates must be logged within this
_POLL_SECONDS = 0.2


def read_updates(path: Path) -> list[dict[str, Any]]:
    """The complete metrics lines of a run so far (a line being written is skipped)."""
    if not path.exists():
        return []
    lines = []
    for line in path.read_text().splitlines():
        try:
            lines.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return lines


def throughput(lines: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Frames/s between the first and the last logged update (start-up excluded)."""
    if len(lines) < 2:
        raise ValueError(f"need at least 2 logged updates to measure, got {len(lines)}")
    first, last = lines[0], lines[-1]
    seconds = last["elapsed_seconds"] - first["elapsed_seconds"]
    frames = last["frames"] - first["frames"]
    return {
        "frames_per_second": frames / seconds if seconds > 0 else 0.0,
        "seconds": seconds,
        "updates": last["updates"] - first["updates"],
        "frames": frames,
    }


def _wait(proc: subprocess.Popen, metrics: Path, seconds: float) -> list[dict[str, Any]]:
    """Poll the run until ``seconds`` have passed since its first update (and 2 are logged), or it ends."""
    started, first_seen = time.monotonic(), None
    while proc.poll() is None:
        lines = read_updates(metrics)
        if lines and first_seen is None:
            first_seen = time.monotonic()
        if first_seen is not None and len(lines) >= 2 and time.monotonic() - first_seen >= seconds:
            break
        if first_seen is None and time.monotonic() - started > STARTUP_TIMEOUT_SECONDS:
            break
        time.sleep(_POLL_SECONDS)
    return read_updates(metrics)


def bench_kind(
    kind: str, seconds: float, train_args: Sequence[str] = (), preset: str = "cpu", backend: str = "process"
) -> dict[str, Any]:
    """Train ``kind`` on ``preset`` with the actors on ``backend`` for about ``seconds`` after its first update; its
    throughput."""
    with tempfile.TemporaryDirectory(prefix=f"bench-{kind}-") as tmp:
        out = Path(tmp) / "run"
        command = [
            sys.executable,
            "-m",
            "agents.training.train",
            "--agent",
            kind,
            "--preset",
            preset,
            "--out",
            str(out),
        ]
        command += ["--frames", str(10**12), "--checkpoint_every_seconds", "1e9", "--actor.backend", backend]
        command += train_args
        proc = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True
        )
        try:
            lines = _wait(proc, out / METRICS_FILE, seconds)
        finally:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGINT)  # main() checkpoints, closes its actors and exits
            try:
                _, stderr = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                _, stderr = proc.communicate()
        if len(lines) < 2:
            tail = "\n".join(stderr.strip().splitlines()[-15:])
            raise RuntimeError(f"{kind}: fewer than 2 updates logged (exit code {proc.returncode}):\n{tail}")
        return throughput(lines)


def bench(
    kinds: Sequence[str],
    seconds: float,
    train_args: Sequence[str] = (),
    preset: str = "cpu",
    backends: Sequence[str] = ("process",),
    rounds: int = 1,
) -> dict[str, dict[str, Any]]:
    """:func:`bench_kind` for each kind and backend, one after the other (never concurrently: they would share the
    cores), ``rounds`` times alternating the backends; see the module docstring for the result."""
    unknown = [k for k in kinds if k not in AGENT_KINDS]
    if unknown or not kinds:
        raise ValueError(f"unknown or no agent kinds {unknown}; choose from {', '.join(AGENT_KINDS)}")
    if not backends or any(b not in BACKENDS for b in backends) or rounds < 1:
        raise ValueError(f"backends must be some of {BACKENDS} and rounds >= 1, got {list(backends)}, {rounds}")
    runs: dict[str, list[dict[str, Any]]] = {}
    for kind in kinds:
        for r in range(rounds):
            for backend in backends if r % 2 == 0 else backends[::-1]:
                print(f"bench: {kind} on {backend} ({preset}), round {r + 1}/{rounds}, ~{seconds:g} s", file=sys.stderr)
                runs.setdefault(_label(kind, backend, backends), []).append(
                    bench_kind(kind, seconds, train_args, preset, backend)
                )
    results: dict[str, dict[str, Any]] = {}
    for name, measured in runs.items():
        median = sorted(measured, key=lambda m: m["frames_per_second"])[(len(measured) - 1) // 2]
        fps = [m["frames_per_second"] for m in measured]
        results[name] = {**median, "frames_per_second": statistics.median(fps), "rounds": fps} if rounds > 1 else median
    for kind in kinds:
        first = results[_label(kind, backends[0], backends)]["frames_per_second"]
        for backend in backends[1:]:
            fps = results[_label(kind, backend, backends)]["frames_per_second"]
            results.setdefault("ratio", {})[f"{kind}:{backend}/{backends[0]}"] = fps / first if first else 0.0
    return results


def _label(kind: str, backend: str, backends: Sequence[str]) -> str:
    """A result's key: the kind alone when only the process backend runs (the output as before backends)."""
    return kind if tuple(backends) == ("process",) else f"{kind}@{backend}"


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """A human-readable table of :func:`bench`'s results."""
    lines = [f"{'agent':<22} {'frames/s':>10} {'seconds':>8} {'updates':>8}  rounds"]
    for kind, r in results.items():
        if kind == "ratio":
            continue
        rounds = " ".join(f"{x:.0f}" for x in r.get("rounds", []))
        lines.append(f"{kind:<22} {r['frames_per_second']:>10.1f} {r['seconds']:>8.1f} {r['updates']:>8d}  {rounds}")
    lines += [f"{name:<22} {ratio:>10.3f}" for name, ratio in results.get("ratio", {}).items()]
    return "\n".join(lines)


@dataclass(frozen=True)
class BenchConfig:
    """What :func:`bench` measures."""

    seconds: float = 60.0
    """Measured seconds per kind (after start-up)."""
    kinds: tuple[str, ...] = AGENT_KINDS
    """Agent kinds benchmarked."""
    preset: str = "cpu"
    """Training preset (``cpu``, ``paper``, ...; agents.config)."""
    backend: tuple[str, ...] = ("process",)
    """Actor backends (``process``, ``ray``), each run in turn."""
    rounds: int = 1
    """Runs per kind and backend, alternating the backends; the median is reported."""


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line (flags after ``--`` go to ``agents.train``), benchmark, print JSON or a table."""
    argv = list(sys.argv[1:] if argv is None else argv)
    train_args = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(prog="python -m agents.bench", description=__doc__.split("\n\n")[0])
    config_arguments(parser, BenchConfig, options={"preset": {"choices": sorted(PRESETS)}})
    parser.add_argument("--json", action="store_true", help="print one JSON object keyed by kind")
    args = parser.parse_args(argv)
    cfg = replace_arguments(BenchConfig(), args)
    results = bench(list(cfg.kinds), cfg.seconds, train_args, cfg.preset, cfg.backend, cfg.rounds)
    print(json.dumps(results, indent=2) if args.json else format_table(results))


if __name__ == "__main__":
    main()

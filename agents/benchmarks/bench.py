"""End-to-end training throughput (actors + learner) per agent kind on this machine.

    python -m agents.bench [--json] [--seconds S] [--kinds lstm,cpca,...] [-- TRAIN FLAGS...]

For each kind, ``python -m agents.train`` (that is, :func:`agents.training.train.run`) runs on the ``cpu``
preset into a temporary folder that is deleted afterwards.  Start-up (spawning the actors,
building the rooms, the first batch) is discarded: frames/s is measured from the run's
``metrics.jsonl`` between the first and the last logged update, over about ``S`` seconds after
the first update; the run is then interrupted (SIGINT: it checkpoints and exits, as on Ctrl-C).
Flags after ``--`` go to ``agents.training.train`` unchanged (``--impala.batch_size 8``, ...).

Output: one JSON object keyed by kind, each ``{"frames_per_second", "seconds", "updates", "frames"}``
(``--json``), or a table.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.config import AGENT_KINDS, config_arguments, replace_arguments
from agents.training.train import METRICS_FILE

STARTUP_TIMEOUT_SECONDS = 300.0  # the first two updates must be logged within this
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


def bench_kind(kind: str, seconds: float, train_args: Sequence[str] = ()) -> dict[str, Any]:
    """Train ``kind`` on the cpu preset for about ``seconds`` after its first update; its throughput."""
    with tempfile.TemporaryDirectory(prefix=f"bench-{kind}-") as tmp:
        out = Path(tmp) / "run"
        command = [sys.executable, "-m", "agents.training.train", "--agent", kind, "--preset", "cpu", "--out", str(out)]
        command += ["--frames", str(10**12), "--checkpoint_every_seconds", "1e9", *train_args]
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


def bench(kinds: Sequence[str], seconds: float, train_args: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """:func:`bench_kind` for each kind, one after the other (never concurrently: they would share the cores)."""
    unknown = [k for k in kinds if k not in AGENT_KINDS]
    if unknown or not kinds:
        raise ValueError(f"unknown or no agent kinds {unknown}; choose from {', '.join(AGENT_KINDS)}")
    results = {}
    for kind in kinds:
        print(f"bench: {kind} for ~{seconds:g} s after start-up", file=sys.stderr)
        results[kind] = bench_kind(kind, seconds, train_args)
    return results


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """A human-readable table of :func:`bench`'s results."""
    lines = [f"{'agent':<14} {'frames/s':>10} {'seconds':>8} {'updates':>8}"]
    for kind, r in results.items():
        lines.append(f"{kind:<14} {r['frames_per_second']:>10.1f} {r['seconds']:>8.1f} {r['updates']:>8d}")
    return "\n".join(lines)


@dataclass(frozen=True)
class BenchConfig:
    """What :func:`bench` measures."""

    seconds: float = 60.0
    """Measured seconds per kind (after start-up)."""
    kinds: tuple[str, ...] = AGENT_KINDS
    """Agent kinds benchmarked."""


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line (flags after ``--`` go to ``agents.train``), benchmark, print JSON or a table."""
    argv = list(sys.argv[1:] if argv is None else argv)
    train_args = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(prog="python -m agents.bench", description=__doc__.split("\n\n")[0])
    config_arguments(parser, BenchConfig)
    parser.add_argument("--json", action="store_true", help="print one JSON object keyed by kind")
    args = parser.parse_args(argv)
    cfg = replace_arguments(BenchConfig(), args)
    results = bench(list(cfg.kinds), cfg.seconds, train_args)
    print(json.dumps(results, indent=2) if args.json else format_table(results))


if __name__ == "__main__":
    main()

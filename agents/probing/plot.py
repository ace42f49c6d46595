"""Training curves of runs: ``python -m agents.probing.plot runs/A runs/B --out curves.png``.

Reads each run's ``metrics.jsonl`` (or a metrics file given directly) and plots episode
return, frames per second and, where logged, QA accuracy against frames, with the
scripted baselines of ``docs/results/baseline_returns/baseline_returns_cpu.json`` as horizontal lines if present.
``--metrics`` picks other logged keys, one panel each (``--metrics geco``: SimCore's
reconstruction error, KL and GECO multiplier, on log axes):

    python -m agents.probing.plot docs/results/training_curves/simcore_cpu10.metrics.jsonl --metrics geco --out geco.png

A run given as ``LABEL=PATH`` is drawn under that label instead of its file's name (runs of two presets that share
a name: ``"objects SimCore=docs/results/cpu_distinct_objects/simcore_3m_s0.metrics.jsonl"``).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from env.cli import config_arguments, parse_config


@dataclass(frozen=True)
class PlotConfig:
    """What the figure shows and where it goes."""

    out: str = "curves.png"
    """PNG to write."""
    baselines: str = "docs/results/baseline_returns/baseline_returns_cpu.json"
    """Baselines' returns (drawn as horizontal lines if the file is there)."""
    window: int = 20
    """Moving-average window, in logged updates."""
    metrics: str = "default"
    """A group or comma-separated logged keys, one panel each."""


def read_metrics(path: Path) -> list[dict]:
    """The rows of a run's metrics.jsonl; a clear error if there is none."""
    file = path / "metrics.jsonl" if path.is_dir() else path
    if not file.is_file():
        raise FileNotFoundError(f"no metrics file at {file} (expected a run folder or a metrics.jsonl)")
    return [json.loads(line) for line in file.read_text().splitlines() if line.strip()]


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (window clipped at the start)."""
    out = np.empty_like(values, dtype=float)
    for i in range(len(values)):
        out[i] = np.nanmean(values[max(0, i - window + 1) : i + 1])
    return out


DEFAULT_METRICS = ("episode_return_mean", "frames_per_second", "qa_accuracy")
TITLES = {
    "episode_return_mean": "episode return",
    "frames_per_second": "frames/s",
    "qa_accuracy": "QA accuracy",
    "simcore_err": "SimCore err (MSE per value)",
    "simcore_kl": "SimCore KL (nats per prediction)",
    "simcore_lambda": "GECO multiplier lambda",
}
#: Named groups of metrics for ``--metrics``.
GROUPS = {"default": DEFAULT_METRICS, "geco": ("simcore_err", "simcore_kl", "simcore_lambda")}
LOG_SCALE = {"simcore_err", "simcore_kl", "simcore_lambda"}


def parse_metrics(text: str) -> tuple[str, ...]:
    """A named group (:data:`GROUPS`) or comma-separated metric keys."""
    if text in GROUPS:
        return GROUPS[text]
    keys = tuple(k.strip() for k in text.split(",") if k.strip())
    if not keys:
        raise ValueError(f"--metrics needs a group ({', '.join(GROUPS)}) or comma-separated keys, got {text!r}")
    return keys


def plot_runs(
    runs: list[Path],
    out: Path,
    baselines: Path | None = None,
    window: int = 20,
    metrics: tuple[str, ...] = DEFAULT_METRICS,
    labels: dict[Path, str] | None = None,
) -> None:
    """One panel per metric, one line per run.  The default panels show what is logged; an asked-for metric
    that no run logged is a ``ValueError`` listing the keys that were.  ``labels`` names runs in the legend
    (default: :func:`run_label`)."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = {run: read_metrics(run) for run in runs}
    for key in metrics if metrics != DEFAULT_METRICS else ():
        if not any(key in r for rows in table.values() for r in rows):
            logged = sorted({k for rows in table.values() for r in rows for k in r})
            raise ValueError(f"no run logged {key!r}; logged keys: {', '.join(logged)}")
    keys = [(k, TITLES.get(k, k)) for k in metrics]
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 4.2), layout="constrained")
    axes = np.atleast_1d(axes)
    for run, rows in table.items():
        frames = np.array([r["frames"] for r in rows], dtype=float)
        for ax, (key, _) in zip(axes, keys, strict=True):
            vals = np.array([np.nan if r.get(key) is None else r[key] for r in rows], dtype=float)
            if np.isfinite(vals).any():
                ax.plot(frames, smooth(vals, window), label=(labels or {}).get(run) or run_label(run))
    if baselines is not None and baselines.is_file() and keys[0][0] == "episode_return_mean":
        for name, stats in json.loads(baselines.read_text()).items():
            axes[0].axhline(stats["mean"], ls="--", lw=1, color="grey")
            axes[0].annotate(name.replace("_", " "), (0, stats["mean"]), fontsize=8, color="grey", va="bottom")
    millions = matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1e6:g}M")
    for ax, (_, label) in zip(axes, keys, strict=True):
        ax.xaxis.set_major_formatter(millions)
        ax.set_xlabel("frames")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    for ax, (key, _) in zip(axes, keys, strict=True):
        if key in LOG_SCALE:
            ax.set_yscale("log")
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:  # below the panels: inside one, eight runs' names covered its curves
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 4), fontsize=8)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def run_label(run: Path) -> str:
    """A run's name in the legend: its folder (also for its ``metrics.jsonl``), or its file without
    ``.metrics.jsonl`` / ``.jsonl`` (``docs/results/training_curves/NAME.metrics.jsonl``)."""
    if run.is_dir():
        return run.name
    if run.name == "metrics.jsonl":
        return run.parent.name
    return run.name.removesuffix(".jsonl").removesuffix(".metrics")


def parse_run(text: str) -> tuple[str | None, Path]:
    """A positional run: ``PATH``, or ``LABEL=PATH`` where the part before the first ``=`` is not a path
    (it has no ``/``); returns (label or None, path)."""
    label, sep, rest = text.partition("=")
    if sep and "/" not in label and label.strip():
        return label.strip(), Path(rest)
    return None, Path(text)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m agents.probing.plot RUN [RUN ...] [--out curves.png]``."""
    parser = argparse.ArgumentParser(prog="python -m agents.probing.plot", description=__doc__.splitlines()[0])
    parser.add_argument(
        "runs", nargs="+", type=parse_run, help="run folders (or metrics.jsonl files), each optionally LABEL=PATH"
    )
    groups = f"A group ({', '.join(GROUPS)}) or comma-separated logged keys, one panel each (default: default)"
    config_arguments(parser, PlotConfig, options={"metrics": {"help": groups}}, title="the figure")
    cfg, args = parse_config(parser, PlotConfig(), argv)
    try:
        runs = [path for _, path in args.runs]
        labels = {path: label for label, path in args.runs if label}
        plot_runs(runs, Path(cfg.out), Path(cfg.baselines), cfg.window, parse_metrics(cfg.metrics), labels)
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"error: {e}") from None
    print(f"wrote {cfg.out}")


if __name__ == "__main__":
    main()

"""Our Table 2 beside the paper's: QA accuracy per level from evaluation JSON files, as markdown and a figure.

    python -m agents.probing.report NAME=EVAL.json [NAME=A.json,B.json ...] [--markdown OUT.md] [--figure OUT.png]
        [--curve NAME=RUN[,RUN...] ...] [--curves OUT.png]

Each ``EVAL.json`` is one object in the format of ``python -m agents.evaluate --json`` (and of
``python -m agents.probe train --json``): ``overall`` and one entry per level codename, each with
``accuracy`` (a fraction, or null when the level had no questions) and ``ci95`` (Wilson bounds),
optionally with a ``ceiling`` (the question-only ceiling of that level).  ``NAME`` labels the row.
Nothing is typed in by hand: our rows come from those files, the paper's from
:data:`PAPER_TABLE2`, copied from the paper's Table 2 (``table:results_v1``).

Several files after one name (``NAME=A.json,B.json,C.json``: one per seed) make one row: the mean accuracy
across the seeds, ``±`` their standard deviation (the paper's ``±`` is over seeds too); the cell says how many
seeds.  Where the files hold the seen-object protocol's ``seen`` entries (``agents.evaluate --json``), a second
table gives the accuracy on questions about objects the agent saw.  ``--curve NAME=RUN`` (a run folder with
``metrics.jsonl``, or the file; several seeds comma-separated) and ``--curves OUT.png`` draw the online probe's
QA accuracy against training frames per row, the mean across seeds with their range shaded (the paper's
Figure 3).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from env.cli import config_arguments, parse_config
from env.questions.templates import LEVELS

#: The paper's Table 2 (top-1 accuracy, %, mean and its +- as printed), per level and overall.
PAPER_TABLE2: dict[str, dict[str, tuple[int, int]]] = {
    "Question-only": {
        "overall": (29, 3),
        "shape": (4, 2),
        "color": (10, 2),
        "existence_shape": (63, 4),
        "count_shape": (24, 3),
        "count_color": (24, 3),
        "compare_n_color": (49, 3),
        "compare_n_shape": (70, 3),
        "near_shape": (4, 2),
        "near_color": (9, 3),
    },
    "LSTM": {
        "overall": (31, 4),
        "shape": (4, 1),
        "color": (10, 2),
        "existence_shape": (54, 6),
        "count_shape": (34, 3),
        "count_color": (38, 3),
        "compare_n_color": (53, 3),
        "compare_n_shape": (70, 3),
        "near_shape": (4, 2),
        "near_color": (9, 3),
    },
    "CPC|A": {
        "overall": (32, 3),
        "shape": (6, 2),
        "color": (8, 2),
        "existence_shape": (64, 3),
        "count_shape": (39, 3),
        "count_color": (39, 3),
        "compare_n_color": (50, 4),
        "compare_n_shape": (70, 3),
        "near_shape": (6, 2),
        "near_color": (10, 3),
    },
    "SimCore": {
        "overall": (60, 3),
        "shape": (72, 3),
        "color": (81, 3),
        "existence_shape": (72, 3),
        "count_shape": (39, 3),
        "count_color": (57, 3),
        "compare_n_color": (56, 3),
        "compare_n_shape": (73, 3),
        "near_shape": (30, 3),
        "near_color": (59, 3),
    },
    "No SG (oracle)": {
        "overall": (63, 3),
        "shape": (96, 2),
        "color": (81, 2),
        "existence_shape": (60, 3),
        "count_shape": (45, 3),
        "count_color": (57, 3),
        "compare_n_color": (51, 3),
        "compare_n_shape": (76, 3),
        "near_shape": (41, 3),
        "near_color": (72, 3),
    },
}

COLUMNS: tuple[str, ...] = ("overall", *LEVELS)


def load_result(path: str | Path) -> dict[str, Any]:
    """One evaluation JSON object; a clear ``ValueError`` if it is not one."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: no such evaluation file") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e}); expected the output of python -m agents.evaluate --json") from e
    if not isinstance(data, dict) or "overall" not in data:
        raise ValueError(
            f"{path}: expected an object with 'overall' and per-level entries (agents.probing.evaluate --json)"
        )
    return data


def combine_seeds(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One result from one evaluation per seed: per column (and its ``seen`` entry) the mean accuracy,
    ``seeds`` (each seed's), ``std`` (their standard deviation) and the summed ``n``."""
    if len(results) == 1:
        return dict(results[0])

    def merge(entries: list[Mapping[str, Any]]) -> dict[str, Any] | None:
        accs = [float(e["accuracy"]) for e in entries if e and e.get("accuracy") is not None]
        if not accs:
            return None
        mean = sum(accs) / len(accs)
        std = (sum((a - mean) ** 2 for a in accs) / len(accs)) ** 0.5
        out: dict[str, Any] = {
            "accuracy": mean,
            "std": std,
            "seeds": accs,
            "n": sum(int(e.get("n", 0)) for e in entries),
        }
        ceilings = [e.get("ceiling", e.get("ceiling_analytic")) for e in entries if e]
        if ceilings and ceilings[0] is not None:
            out["ceiling"] = ceilings[0]
        seen = [e["seen"] for e in entries if e and isinstance(e.get("seen"), Mapping)]
        if len(seen) == len(entries):
            out["seen"] = merge(seen)
        return out

    columns = [c for c in COLUMNS if any(isinstance(r.get(c), Mapping) for r in results)]
    return {c: merge([r.get(c) or {} for r in results]) for c in columns}


def cell(entry: Mapping[str, Any] | None) -> str:
    """``acc +- half-width`` in percent from an entry with ``accuracy`` and ``ci95``, or ``acc +- std (k seeds)``
    from a :func:`combine_seeds` entry; an en dash when absent."""
    if not entry or entry.get("accuracy") is None:
        return "–"
    acc = 100.0 * float(entry["accuracy"])
    if "seeds" in entry:
        return f"{acc:.0f} ± {100.0 * float(entry['std']):.0f} ({len(entry['seeds'])} seeds)"
    lo, hi = entry.get("ci95", (entry["accuracy"], entry["accuracy"]))
    half = 100.0 * (float(hi) - float(lo)) / 2.0
    return f"{acc:.0f} ± {half:.0f}"


def markdown_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """Our rows (from ``results``) under the paper's, one column per level, accuracies in percent."""
    header = "| | " + " | ".join(f"`{c}`" for c in COLUMNS) + " |"
    rule = "|---|" + "---:|" * len(COLUMNS)
    lines = [header, rule]
    for name, row in PAPER_TABLE2.items():
        lines.append(
            f"| paper: {_cell_text(name)} | " + " | ".join(f"{row[c][0]} ± {row[c][1]}" for c in COLUMNS) + " |"
        )
    for name, data in results.items():
        lines.append(f"| **ours: {_cell_text(name)}** | " + " | ".join(cell(data.get(c)) for c in COLUMNS) + " |")
    ceilings = _ceilings(results)
    if ceilings:
        lines.append("| ours: question-only ceiling | " + " | ".join(ceilings.get(c, "–") for c in COLUMNS) + " |")
    return "\n".join(lines)


def seen_table(results: Mapping[str, Mapping[str, Any]]) -> str | None:
    """Our rows on questions about seen objects (each column's ``seen`` entry, with its n); None if no result
    has any.  The paper has no such protocol, so there are no paper rows."""
    if not any(isinstance((data.get(c) or {}).get("seen"), Mapping) for data in results.values() for c in COLUMNS):
        return None
    lines = ["| seen objects only | " + " | ".join(f"`{c}`" for c in COLUMNS) + " |", "|---|" + "---:|" * len(COLUMNS)]
    for name, data in results.items():
        cells = []
        for c in COLUMNS:
            seen = (data.get(c) or {}).get("seen")
            cells.append(f"{cell(seen)} (n={seen['n']})" if seen and seen.get("accuracy") is not None else "–")
        lines.append(f"| **ours: {_cell_text(name)}** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _cell_text(name: str) -> str:
    """A row label safe inside a markdown table cell ("CPC|A" would split the row)."""
    return name.replace("|", "\\|")


def _ceilings(results: Mapping[str, Mapping[str, Any]]) -> dict[str, str]:
    """The first ceiling reported per column by any result (``ceiling`` or ``ceiling_analytic``), in percent."""
    out: dict[str, str] = {}
    for data in results.values():
        for c in COLUMNS:
            entry = data.get(c)
            if isinstance(entry, Mapping) and c not in out:
                value = entry.get("ceiling", entry.get("ceiling_analytic"))
                if value is not None:
                    out[c] = f"{100.0 * float(value):.0f}"
    return out


def figure(results: Mapping[str, Mapping[str, Any]], out: str | Path, rows_drawn: Sequence[str] | None = None) -> Path:
    """Grouped bars per level: the paper's SimCore and question-only beside our rows, with 95% intervals.

    ``rows_drawn`` names the rows of ``results`` to draw (all by default): a table of many rows stays readable as a
    figure of its main ones.  A name that is not a row is refused with the rows there are."""
    if rows_drawn is not None:
        missing = [name for name in rows_drawn if name not in results]
        if missing:
            raise ValueError(f"no row named {missing!r} to draw; the rows are {list(results)!r}")
        results = {name: results[name] for name in rows_drawn}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows: list[tuple[str, list[float], list[float], dict[str, Any]]] = []
    for name in ("Question-only", "SimCore"):
        paper = PAPER_TABLE2[name]
        rows.append((f"paper: {name}", [paper[c][0] for c in COLUMNS], [paper[c][1] for c in COLUMNS], {"alpha": 0.45}))
    for name, data in results.items():
        accs, errs = [], []
        for c in COLUMNS:
            entry = data.get(c) or {}
            acc = entry.get("accuracy")
            accs.append(float("nan") if acc is None else 100.0 * acc)
            if "std" in entry:
                errs.append(100.0 * float(entry["std"]))
            else:
                lo, hi = entry.get("ci95", (acc or 0.0, acc or 0.0))
                errs.append(100.0 * (float(hi) - float(lo)) / 2.0)
        rows.append((f"ours: {name}", accs, errs, {}))
    x = np.arange(len(COLUMNS))
    width = 0.8 / len(rows)
    fig, ax = plt.subplots(figsize=(15, 4.6))
    # tab10 repeats its colours after ten rows, which makes two rows look like one; tab20 has twenty.
    colours = plt.get_cmap("tab10" if len(rows) <= 10 else "tab20").colors
    for i, (label, accs, errs, style) in enumerate(rows):
        ax.bar(
            x + (i - (len(rows) - 1) / 2) * width,
            accs,
            width,
            yerr=errs,
            capsize=2,
            label=label,
            color=colours[i % len(colours)],
            **style,
        )
    ax.set_xticks(x, COLUMNS, rotation=30, ha="right")
    ax.set_ylabel("top-1 accuracy (%)")
    ax.set_ylim(0, 100)
    ax.set_title("QA accuracy per level: the paper's Table 2 beside this repository's agents")
    # Beside the axes, not over the bars: with many rows an in-axes legend hides the paper's.
    ax.legend(fontsize=8, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _split_named(item: str) -> tuple[str, list[str]]:
    name, sep, paths = item.partition("=")
    if not sep:
        name, paths = Path(item).stem, item
    if not name:
        raise ValueError(f"{item!r}: empty name; write NAME=PATH")
    parts = [p for p in paths.split(",") if p]
    if not parts:
        raise ValueError(f"{item!r}: no file after the name; write NAME=PATH[,PATH...]")
    return name, parts


def parse_named(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``NAME=PATH[,PATH...]`` items (a bare path is named by its file stem) to loaded results, in order; several
    paths are one evaluation per seed, combined by :func:`combine_seeds`."""
    results: dict[str, dict[str, Any]] = {}
    for item in items:
        name, paths = _split_named(item)
        results[name] = combine_seeds([load_result(p) for p in paths])
    return results


def curves_figure(
    curves: Sequence[str], out: str | Path, metric: str = "qa_accuracy", window: int = 20, points: int = 200
) -> Path:
    """QA accuracy against frames, one line per ``NAME=RUN[,RUN...]`` (the mean of the seeds' smoothed curves
    on a common frame grid, their range shaded): the paper's Figure 3 from the runs' metrics files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from agents.probing.plot import read_metrics, smooth

    fig, ax = plt.subplots(figsize=(7.5, 4.4), layout="constrained")
    for item in curves:
        name, runs = _split_named(item)
        series = []
        for run in runs:
            rows = [r for r in read_metrics(Path(run)) if r.get(metric) is not None and "frames" in r]
            if not rows:
                raise ValueError(f"{run}: no {metric!r} logged; is it a training run with a QA probe?")
            frames = np.array([r["frames"] for r in rows], dtype=float)
            series.append((frames, smooth(np.array([r[metric] for r in rows], dtype=float), window)))
        end = min(f[-1] for f, _ in series)
        grid = np.linspace(max(f[0] for f, _ in series), end, points)
        ys = np.stack([np.interp(grid, f, v) for f, v in series])
        label = f"{name} ({len(runs)} seeds)" if len(runs) > 1 else name
        (line,) = ax.plot(grid, 100 * ys.mean(0), label=label)
        if len(runs) > 1:
            ax.fill_between(grid, 100 * ys.min(0), 100 * ys.max(0), color=line.get_color(), alpha=0.2)
    ax.set_xlabel("training frames")
    ax.set_ylabel("QA accuracy (%)")
    ax.set_title("Online QA probe over training (the paper's Figure 3)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


@dataclass(frozen=True)
class ReportConfig:
    """What the report writes besides the table it prints."""

    markdown: str | None = None
    """Also write the table(s) to this file."""
    figure: str | None = None
    """Write a bar chart PNG here."""
    figure_row: tuple[str, ...] = ()
    """Draw only this row in --figure (repeat for several); none: every row."""
    curve: tuple[str, ...] = ()
    """NAME=RUN[,RUN...]: a training run (one per seed) for --curves; repeat for several."""
    curves: str | None = None
    """Write the QA-accuracy-over-training PNG of the --curve runs here."""


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m agents.probing.report``: print the markdown table, optionally write it and the figure."""
    parser = argparse.ArgumentParser(prog="python -m agents.probing.report", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "results", nargs="+", help="NAME=EVAL.json[,EVAL.json...] (agents.probing.evaluate --json; one per seed)"
    )
    repeated = {"action": "append", "nargs": None, "type": str}
    options = {"figure_row": {**repeated, "metavar": "NAME"}, "curve": repeated}
    config_arguments(parser, ReportConfig, options=options, title="what to write")
    cfg, args = parse_config(parser, ReportConfig(), argv)
    if bool(cfg.curve) != bool(cfg.curves):
        parser.exit(2, "error: --curve NAME=RUN and --curves OUT.png go together\n")
    try:
        results = parse_named(args.results)
    except ValueError as e:
        parser.exit(2, f"error: {e}\n")
    table = markdown_table(results)
    seen = seen_table(results)
    if seen:
        table += "\n\n" + seen
    print(table)
    if cfg.markdown:
        Path(cfg.markdown).write_text(table + "\n")
    if cfg.figure_row and not cfg.figure:
        parser.exit(2, "error: --figure-row picks rows of --figure OUT.png; give --figure too\n")
    if cfg.figure:
        try:
            print(f"figure: {figure(results, cfg.figure, list(cfg.figure_row) or None)}", file=sys.stderr)
        except ValueError as e:
            parser.exit(2, f"error: {e}\n")
    if cfg.curves:
        try:
            print(f"curves: {curves_figure(list(cfg.curve), cfg.curves)}", file=sys.stderr)
        except (ValueError, FileNotFoundError) as e:
            parser.exit(2, f"error: {e}\n")


if __name__ == "__main__":
    main()

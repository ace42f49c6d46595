"""Our Table 2 beside the paper's: QA accuracy per level from evaluation JSON files, as markdown and a figure.

    python -m agents.probing.report NAME=EVAL.json [NAME=EVAL.json ...] [--markdown OUT.md] [--figure OUT.png]

Each ``EVAL.json`` is one object in the format of ``python -m agents.evaluate --json`` (and of
``python -m agents.probe train --json``): ``overall`` and one entry per level codename, each with
``accuracy`` (a fraction, or null when the level had no questions) and ``ci95`` (Wilson bounds),
optionally with a ``ceiling`` (the question-only ceiling of that level).  ``NAME`` labels the row.
Nothing is typed in by hand: our rows come from those files, the paper's from
:data:`PAPER_TABLE2`, copied from the paper's Table 2 (``table:results_v1``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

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


def cell(entry: Mapping[str, Any] | None) -> str:
    """``acc +- half-width`` in percent from an entry with ``accuracy`` and ``ci95``; an en dash when absent."""
    if not entry or entry.get("accuracy") is None:
        return "–"
    acc = 100.0 * float(entry["accuracy"])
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


def figure(results: Mapping[str, Mapping[str, Any]], out: str | Path) -> Path:
    """Grouped bars per level: the paper's SimCore and question-only beside our rows, with 95% intervals."""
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
            lo, hi = entry.get("ci95", (acc or 0.0, acc or 0.0))
            errs.append(100.0 * (float(hi) - float(lo)) / 2.0)
        rows.append((f"ours: {name}", accs, errs, {}))
    x = np.arange(len(COLUMNS))
    width = 0.8 / len(rows)
    fig, ax = plt.subplots(figsize=(15, 4.6))
    for i, (label, accs, errs, style) in enumerate(rows):
        ax.bar(x + (i - (len(rows) - 1) / 2) * width, accs, width, yerr=errs, capsize=2, label=label, **style)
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


def parse_named(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``NAME=PATH`` items (a bare path is named by its file stem) to loaded results, in order."""
    results: dict[str, dict[str, Any]] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep:
            name, path = Path(item).stem, item
        if not name:
            raise ValueError(f"{item!r}: empty name; write NAME=PATH")
        results[name] = load_result(path)
    return results


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m agents.probing.report``: print the markdown table, optionally write it and the figure."""
    parser = argparse.ArgumentParser(prog="python -m agents.probing.report", description=__doc__.split("\n\n")[0])
    parser.add_argument("results", nargs="+", help="NAME=EVAL.json (agents.probing.evaluate --json output)")
    parser.add_argument("--markdown", help="also write the table to this file")
    parser.add_argument("--figure", help="write a bar chart PNG here")
    args = parser.parse_args(argv)
    try:
        results = parse_named(args.results)
    except ValueError as e:
        parser.exit(2, f"error: {e}\n")
    table = markdown_table(results)
    print(table)
    if args.markdown:
        Path(args.markdown).write_text(table + "\n")
    if args.figure:
        print(f"figure: {figure(results, args.figure)}", file=sys.stderr)


if __name__ == "__main__":
    main()

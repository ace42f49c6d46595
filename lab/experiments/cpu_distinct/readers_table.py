"""Rebuild the paired-readers section of a results folder's README.md from its readers_*.json.

    python lab/experiments/cpu_distinct/readers_table.py                                 # docs/results/cpu_distinct
    python lab/experiments/cpu_distinct/readers_table.py --preset cpu_distinct_objects   # another training preset

Each readers_NAME.json is `agents.probe run --readers ... --json` as `paired_readers.sh` wrote it: the agent, the
untrained network and another agent's network reading the agent's episodes, one probe each on the same batches.
The section is written between the README's markers; nothing in it is typed by hand.
"""

from __future__ import annotations

import json
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[3] / "docs" / "results"
BEGIN, END = "<!-- readers:begin -->", "<!-- readers:end -->"
LEVELS = ("color", "shape", "overall")
BUCKETS = ("0", "1-4", "5-9", "10+")
"""Steps since the question's objects were last in view (``by_recency``), for the recency table."""


def cell(d: dict) -> str:
    lo, hi = d["ci95"]
    return f"{100 * d['diff']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"


def section(here: Path) -> str:
    lines = []
    for path in sorted(here.glob("readers_*.json")):
        report = json.loads(path.read_text())
        data = report["probe_data"]
        lines += [
            f"**[`{path.name}`]({path.name})**: {data['train_rooms']:,} training rooms ({data['variant']}, "
            f"{data['passes']:.2f} passes over its pairs), {data['test_rooms']} held-out rooms, "
            f"{data['seconds'] / 60:.0f} minutes.",
            "",
            "| reader | " + " | ".join(f"{lv} seen | {lv} 5+" for lv in LEVELS) + " |",
            "|" + "---|" * (1 + 2 * len(LEVELS)),
        ]
        for name, levels in report["readers"].items():
            cells = []
            for lv in LEVELS:
                seen = levels[lv]["seen"]
                five = seen["by_recency"]["5+"]
                cells += [f"{seen['accuracy']:.3f}", "n/a" if five["accuracy"] is None else f"{five['accuracy']:.3f}"]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        for pair, levels in report["paired"].items():
            cells = [cell(levels[lv][sub]) for lv in LEVELS for sub in ("seen", "5+")]
            lines.append(f"| {pair} (points) | " + " | ".join(cells) + " |")
        lines += ["", *recency(report), ""]
    return "\n".join(lines)


def recency(report: dict) -> list[str]:
    """Seen colour and shape accuracy by steps since the objects were last in view, one row per reader."""
    head = " | ".join(f"{lv} {b}" for lv in ("color", "shape") for b in BUCKETS)
    lines = [
        "Seen questions by steps since their objects were last in view (accuracy, n):",
        "",
        f"| reader | {head} |",
        "|" + "---|" * (1 + 2 * len(BUCKETS)),
    ]
    for name, levels in report["readers"].items():
        cells = []
        for lv in ("color", "shape"):
            for b in BUCKETS:
                d = levels[lv]["seen"]["by_recency"][b]
                cells.append("n/a" if d["accuracy"] is None else f"{d['accuracy']:.3f} ({d['n']})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu_distinct", help="the results folder docs/results/PRESET")
    args = parser.parse_args(argv)
    here = RESULTS / args.preset
    if not here.is_dir():
        parser.error(f"no results folder {here}: run paired_readers.sh with PRESET={args.preset} first")
    readme = here / "README.md"
    if not readme.exists():
        readme.write_text(f"# {args.preset}\n")
    text = readme.read_text()
    if BEGIN not in text:
        text = text.rstrip("\n") + f"\n\n## Paired readers (issue 31, step 1)\n\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{BEGIN}\n{section(here)}{END}{tail}")
    print(f"wrote {readme}")


if __name__ == "__main__":
    main()

"""Regenerate docs/results/simcore_memory/README.md's table from each run's result.json.

    python lab/experiments/simcore_memory/table.py

Every sub-folder of docs/results/simcore_memory/ holds one offline run of ``lab.diagnostics.supervised`` (run as
``agents.diagnostics.supervised`` before the move to lab/): ``result.json`` as the tool wrote it and ``command.txt``,
the command that made it.  The table is written between the README's markers; nothing in it is typed by hand.
Differences against the frozen control are unpaired normal intervals (the runs score the same held-out questions, so
a paired interval would be narrower: these are conservative).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

HERE = Path(__file__).resolve().parents[3] / "docs" / "results" / "simcore_memory"  # the results it tables
BEGIN, END = "<!-- table:begin -->", "<!-- table:end -->"


def knobs(cfg: dict) -> str:
    """What the run changed from today's offline SimCore."""
    bias = f"forget bias {cfg['core_forget_bias']:g}" if cfg.get("core_forget_bias") is not None else ""
    if cfg["objective"] in ("cpca", "colour"):  # CPC|A's or colour content's loss: the overshoot is its only knob
        parts = [p for p in (bias, f"overshoot {cfg['overshoot']}" if cfg.get("overshoot") is not None else "") if p]
        return cfg["objective"] + (": " + ", ".join(parts) if parts else "")
    if cfg["objective"] != "simcore":
        return cfg["objective"] + (f": {bias}" if bias else "")
    parts = [bias] if bias else []
    names = {
        "overshoot": "overshoot {}",
        "lambda_max": "λ cap {:g}",
        "lambda_init": "λ init {:g}",
        "kappa": "κ {:g}",
        "target_downsample": "target ÷{}",
        "latent_downsample": "latent ÷{}",
        "head_learning_rate": "head Adam {:g} apart",
        "object_weight": "object pixels +{:g} (privileged)",
        "remembered_weight": "remembered-object pixels +{:g} (privileged)",
        "chroma_weight": "coloured pixels +{:g}",
    }
    if cfg.get("head_preset", "cpu") != "cpu":
        parts.append(f"{cfg['head_preset']}'s head")
    for key, fmt in names.items():
        if cfg.get(key) is not None:
            parts.append(fmt.format(cfg[key]))
    for key, label in (
        ("spatial_condition", "spatial map"),
        ("oracle_condition", "ORACLE object map"),
        ("freeze_core", "core frozen"),
    ):
        if cfg.get(key):
            parts.append(label)
    if cfg.get("agent_learning_rate") not in (None, 1e-4):
        parts.append(f"agent Adam {cfg['agent_learning_rate']:g}")
    return "simcore" + (": " + ", ".join(parts) if parts else " (today's)")


def acc(cell: dict | None) -> str:
    if not cell or cell.get("accuracy") is None:
        return "n/a"
    return f"{cell['accuracy']:.3f}"


def diff(cell: dict | None, base: dict | None) -> str:
    """``cell - base`` in points with a 95% unpaired normal interval."""
    if not cell or not base or cell.get("accuracy") is None or base.get("accuracy") is None:
        return ""
    p, q, n, m = cell["accuracy"], base["accuracy"], cell["n"], base["n"]
    half = 1.96 * math.sqrt(p * (1 - p) / n + q * (1 - q) / m) * 100
    d = (p - q) * 100
    return f"{d:+.1f} [{d - half:+.1f}, {d + half:+.1f}]"


def seen(result: dict, level: str) -> dict:
    return result.get(level, {}).get("seen", {})


def row(name: str, result: dict, control: dict | None) -> list[str]:
    cfg = result["config"]
    five = {lv: seen(result, lv).get("by_recency", {}).get("5+") for lv in ("color", "shape", "overall")}
    base5 = (
        {lv: seen(control, lv).get("by_recency", {}).get("5+") for lv in ("color", "shape", "overall")}
        if control
        else {}
    )
    pred = result.get("prediction", {}).get("overall", {})
    geco = result.get("geco", {})
    steps = result["env_config"]["episode_steps"]
    if result.get("simcore_seconds"):  # probe_after: SimCore's own phase, frames through the network per second
        sim_updates = cfg.get("simcore_updates") or cfg["updates"]
        seconds = result["simcore_seconds"]
        speed = f"{seconds / 60:.1f} ({sim_updates * cfg['rooms_per_update'] * steps / seconds:.0f})"
    elif cfg["objective"] == "frozen":
        speed = ""
    else:  # the probe beside SimCore: the whole training loop
        seconds = result["train_seconds"]
        speed = f"{seconds / 60:.1f} ({cfg['updates'] * cfg['rooms_per_update'] * steps / seconds:.0f})"
    cells = [
        name,
        knobs(cfg),
        acc(seen(result, "color")),
        acc(seen(result, "shape")),
        acc(seen(result, "overall")),
        acc(seen(result, "color").get("by_recency", {}).get("0")),
        f"{acc(five['color'])} (n {five['color']['n'] if five['color'] else 0})",
        f"{acc(five['shape'])} (n {five['shape']['n'] if five['shape'] else 0})",
        acc(five["overall"]),
        diff(five["color"], base5.get("color")) if control is not result else "",
        diff(five["shape"], base5.get("shape")) if control is not result else "",
        f"{pred['posterior_object']:.4f}" if "posterior_object" in pred else "",
        f"{pred['prior_object']:.4f}" if "prior_object" in pred else "",
        f"{pred['kl']:.1f}" if "kl" in pred else "",
        f"{geco['lambda']:.3g}" if "lambda" in geco else "",
        f"{pred['state_gain']:.4f}" if "state_gain" in pred else "",
        speed,
        f"{cfg.get('simcore_updates') or cfg['updates']} / {cfg['updates']}"
        if cfg["objective"] in ("simcore", "cpca", "colour")
        else f"0 / {cfg['updates']}",
    ]
    return cells


HEADER = [
    "run",
    "what trains the network",
    "seen colour",
    "seen shape",
    "seen overall",
    "colour, in view (0)",
    "colour 5+",
    "shape 5+",
    "overall 5+",
    "colour 5+ minus its frozen control, points",
    "shape 5+ minus its frozen control, points",
    "posterior object MSE",
    "prior object MSE",
    "KL (nats)",
    "final λ",
    "prior's state gain",
    "head's minutes (frames/s)",
    "head's / probe updates",
]


def control_of(result: dict, runs: dict[str, dict]) -> dict | None:
    """The frozen run of the same network at initialisation (same forget-gate bias and seed): each run's control."""
    key = (result["config"].get("core_forget_bias"), result["config"]["seed"])
    for other in runs.values():
        if (
            other["config"]["objective"] == "frozen"
            and (other["config"].get("core_forget_bias"), other["config"]["seed"]) == key
        ):
            return other
    return None


def paired_table() -> list[str]:
    """Each run minus its control on identical questions, 95% interval of a bootstrap over rooms (``paired.json``,
    written by ``python -m lab.experiments.simcore_memory.paired`` from the runs' weights)."""
    path = HERE / "paired.json"
    if not path.is_file():
        return []
    paired = json.loads(path.read_text())
    cols = [(lv, sub) for lv in ("color", "shape", "overall") for sub in ("seen", "5+")]
    names = {"color": "colour", "shape": "shape", "overall": "overall"}
    lines = [
        "",
        "Paired over rooms (`paired.json`: the same held-out questions, bootstrap over the 500 rooms), points:",
        "",
        "| run | control | " + " | ".join(f"{names[lv]} {sub}" for lv, sub in cols) + " |",
        "|" + "---|" * (2 + len(cols)),
    ]
    pooled = paired.pop("pooled", {})
    rows = [(name, row["control"], row) for name, row in paired.items()]
    for name, row in pooled.items():  # a recipe's seeds, each against its own seed's control, in one bootstrap
        rows.append((f"{name}, pooled: {', '.join(row['runs'])}", "each seed's own frozen", row))
    for name, control, row in rows:
        cells = []
        for lv, sub in cols:
            d = row.get(lv, {}).get(sub)
            if not d or d.get("diff") is None:
                cells.append("")
                continue
            lo, hi = d["ci95"]
            cells.append(f"{100 * d['diff']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] (n {d['n']})")
        lines.append(f"| {name} | {control} | " + " | ".join(cells) + " |")
    return lines


def table() -> str:
    runs = {p.parent.name: json.loads(p.read_text()) for p in sorted(HERE.glob("*/result.json"))}
    frozen = [n for n in runs if runs[n]["config"]["objective"] == "frozen"]
    order = frozen + [n for n in runs if n not in frozen]
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(row(n, runs[n], control_of(runs[n], runs))) + " |" for n in order]
    lines += paired_table()
    lines.append("")
    lines.append("Commands (each run's `command.txt`):")
    lines.append("")
    for n in order:
        command = (HERE / n / "command.txt").read_text().strip() if (HERE / n / "command.txt").is_file() else "?"
        lines.append(f"- `{n}`: `{command}`")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    import argparse

    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)  # --help, no stray arguments
    readme = HERE / "README.md"
    text = readme.read_text() if readme.is_file() else f"# SimCore's state and memory, offline\n\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{BEGIN}\n{table()}\n{END}{tail}")


if __name__ == "__main__":
    main()

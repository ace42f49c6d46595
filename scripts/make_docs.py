"""Rebuild the docs' generated tables (and figures) from the committed result files.

    python scripts/make_docs.py            # rewrite every generated table, its .md file and its figure
    python scripts/make_docs.py --check    # exit 1 if a page or a table file is out of date (figures not compared)
    python scripts/make_docs.py --no-figures

A page asks for a table with a pair of marker comments; everything between them is replaced::

    <!-- table:NAME -->
    ...
    <!-- /table:NAME -->

The Table 2 tables come from ``python -m agents.probing.report`` (their rows, labels and files are listed in
``REPORTS``); ``deviations`` from the training presets in ``agents/config.py`` and the room presets in
``env/config.py``; ``probe_validation`` from the configs recorded in ``docs/results/probe_validation/*.json``;
``bench_env`` and ``bench_app`` by ``python -m lab.benchmarks.room|app.bench --from-json``; ``agents_speed`` from
``bench_agents.json`` and ``profile_agents.json``.
Nothing is trained or rendered.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"


#: Table 2 tables: name -> (folder under docs/results, [(row label, result file in that folder)]).  Several files,
#: comma-separated, make one row of their mean across seeds (``agents.probing.report NAME=A.json,B.json``).
def seeds(stem: str, n: int = 3) -> str:
    """The result files of seeds 0..n-1 of a row, ``STEM_s0.json,STEM_s1.json,...``."""
    return ",".join(f"{stem}_s{k}.json" for k in range(n))


REPORTS: dict[str, tuple[str, list[tuple[str, str]]]] = {
    "table2_cpu": (
        "table2_cpu",
        [
            ("LSTM online probe", "eval_lstm_cpu.json"),
            ("SimCore online probe", "eval_simcore_cpu.json"),
            ("No-SG online probe (12 extra questions, rate 1e-3)", "eval_nosg_cpu.json"),
            ("SimCore post-hoc probe", "posthoc_simcore_cpu.json"),
            ("SimCore without embedding LayerNorm, post-hoc", "posthoc_simcore_noln_cpu.json"),
            ("LSTM post-hoc, 2000 rooms, 6000 updates", "posthoc_lstm_cpu_2k.json"),
            ("SimCore post-hoc, 2000 rooms, 6000 updates", "posthoc_simcore_cpu_2k.json"),
            ("SimCore post-hoc, 6000 rooms, 12000 updates", "posthoc_simcore_cpu_6k.json"),
            ("untrained SimCore post-hoc, 6000 rooms, 12000 updates", "posthoc_untrained_simcore_6k.json"),
        ],
    ),
    "table2_cpu10": (
        "table2_cpu10",
        [
            ("SimCore, ten-shape room, online probe", "eval_simcore_cpu10.json"),
            ("CPC|A, ten-shape room, online probe", "eval_cpca_cpu10.json"),
            ("No-SG oracle, ten-shape room, online probe", "eval_nosg_cpu10.json"),
            ("question-only agent, ten-shape room, online probe", "eval_question_only_cpu10.json"),
            ("SimCore, ten-shape room, post-hoc", "posthoc_simcore_cpu10.json"),
            ("CPC|A, ten-shape room, post-hoc (2000 rooms, 4000 updates)", "posthoc_cpca_cpu10_2k.json"),
            ("No-SG oracle, ten-shape room, post-hoc", "posthoc_nosg_cpu10.json"),
            ("SimCore (50-shape training), post-hoc in ten-shape rooms", "posthoc_simcore_cpu_on_cpu10.json"),
            ("LSTM (50-shape training), post-hoc in ten-shape rooms", "posthoc_lstm_cpu_on_cpu10.json"),
            ("untrained SimCore, post-hoc in ten-shape rooms", "posthoc_untrained_simcore_on_cpu10.json"),
        ],
    ),
    "table2_cpu_distinct": (
        "cpu_distinct",
        [
            ("SimCore, post-hoc probe", seeds("posthoc_simcore")),
            ("LSTM, post-hoc probe", seeds("posthoc_lstm")),
            ("CPC|A, post-hoc probe", seeds("posthoc_cpca")),
            ("No-SG oracle, post-hoc probe", "posthoc_nosg_s0.json"),
            ("question-only agent, post-hoc probe", "posthoc_question_only_s0.json"),
            ("SimCore seed 2 trained on to 3M frames, post-hoc probe", "posthoc_simcore_3m_s2.json"),
            ("LSTM seed 2 trained on to 3M frames, post-hoc probe", "posthoc_lstm_3m_s2.json"),
            ("CPC|A seed 2 trained on to 3M frames, post-hoc probe", "posthoc_cpca_3m_s2.json"),
            ("SimCore 3M seed 2, post-hoc probe on 8,000 rooms", "posthoc_simcore_3m_s2_8000rooms.json"),
            ("untrained SimCore network, post-hoc probe", "posthoc_untrained_simcore.json"),
            (
                "untrained network reading SimCore seed 1's episodes, post-hoc",
                "posthoc_untrained_reads_simcore_s1.json",
            ),
            ("LSTM seed 1 reading SimCore seed 1's episodes, post-hoc", "posthoc_lstm_s1_reads_simcore_s1.json"),
            ("SimCore seed 1 reading LSTM seed 1's episodes, post-hoc", "posthoc_simcore_s1_reads_lstm_s1.json"),
            ("untrained network reading LSTM seed 1's episodes, post-hoc", "posthoc_untrained_reads_lstm_s1.json"),
            (
                "SimCore served with its post-hoc probe, agents.evaluate",
                seeds("eval_simcore"),
            ),
            (
                "LSTM served with its post-hoc probe, agents.evaluate",
                seeds("eval_lstm"),
            ),
            (
                "CPC|A served with its post-hoc probe, agents.evaluate",
                seeds("eval_cpca"),
            ),
            ("No-SG oracle served with its post-hoc probe, agents.evaluate", "eval_nosg_s0.json"),
            ("SimCore 3M seed 2 served with its post-hoc probe, agents.evaluate", "eval_simcore_3m_s2.json"),
            ("LSTM 3M seed 2 served with its post-hoc probe, agents.evaluate", "eval_lstm_3m_s2.json"),
            ("CPC|A 3M seed 2 served with its post-hoc probe, agents.evaluate", "eval_cpca_3m_s2.json"),
            ("question-only agent served with its post-hoc probe, agents.evaluate", "eval_question_only_s0.json"),
            (
                "SimCore served with its online probe, agents.evaluate",
                seeds("eval_online_simcore"),
            ),
            (
                "LSTM served with its online probe, agents.evaluate",
                seeds("eval_online_lstm"),
            ),
            (
                "CPC|A served with its online probe, agents.evaluate",
                seeds("eval_online_cpca"),
            ),
            ("No-SG oracle served with its online probe, agents.evaluate", "eval_online_nosg_s0.json"),
            ("SimCore 3M seed 2 served with its online probe, agents.evaluate", "eval_online_simcore_3m_s2.json"),
            ("LSTM 3M seed 2 served with its online probe, agents.evaluate", "eval_online_lstm_3m_s2.json"),
            ("CPC|A 3M seed 2 served with its online probe, agents.evaluate", "eval_online_cpca_3m_s2.json"),
            (
                "question-only agent served with its online probe, agents.evaluate",
                "eval_online_question_only_s0.json",
            ),
        ],
    ),
    "table2_cpu_distinct_objects": (
        "cpu_distinct_objects",
        [
            ("SimCore, objects preset, 3M seed 0, post-hoc probe", "posthoc_simcore_3m_s0.json"),
            ("LSTM, objects preset, 3M seed 0, post-hoc probe", "posthoc_lstm_3m_s0.json"),
            ("CPC|A, objects preset, 3M seed 0, post-hoc probe", "posthoc_cpca_3m_s0.json"),
            ("SimCore, cpu_distinct, 3M seed 2, post-hoc probe", "../cpu_distinct/posthoc_simcore_3m_s2.json"),
            ("LSTM, cpu_distinct, 3M seed 2, post-hoc probe", "../cpu_distinct/posthoc_lstm_3m_s2.json"),
            ("CPC|A, cpu_distinct, 3M seed 2, post-hoc probe", "../cpu_distinct/posthoc_cpca_3m_s2.json"),
            (
                "untrained SimCore network (cpu_distinct), post-hoc probe",
                "../cpu_distinct/posthoc_untrained_simcore.json",
            ),
            ("SimCore, objects preset, 3M seed 0, served with its post-hoc probe", "eval_simcore_3m_s0.json"),
            ("LSTM, objects preset, 3M seed 0, served with its post-hoc probe", "eval_lstm_3m_s0.json"),
            ("CPC|A, objects preset, 3M seed 0, served with its post-hoc probe", "eval_cpca_3m_s0.json"),
            (
                "SimCore, cpu_distinct, 3M seed 2, served with its post-hoc probe",
                "../cpu_distinct/eval_simcore_3m_s2.json",
            ),
            ("SimCore, objects preset, 3M seed 0, served with its online probe", "eval_online_simcore_3m_s0.json"),
            ("LSTM, objects preset, 3M seed 0, served with its online probe", "eval_online_lstm_3m_s0.json"),
            ("CPC|A, objects preset, 3M seed 0, served with its online probe", "eval_online_cpca_3m_s0.json"),
            (
                "SimCore, cpu_distinct, 3M seed 2, served with its online probe",
                "../cpu_distinct/eval_online_simcore_3m_s2.json",
            ),
        ],
    ),
    "table2_cpu10_small": (
        "small_room",
        [
            ("SimCore, loss in nats per frame (cpu_small), post-hoc", "posthoc_simcore_cpu10_small_nats.json"),
            ("SimCore, nats per frame, second seed, post-hoc", "posthoc_simcore_cpu10_small_nats_s1.json"),
            ("SimCore, GECO's multiplier capped at 10, cost 1, post-hoc", "posthoc_simcore_cpu10_small_lmax10.json"),
            ("CPC|A, post-hoc", "posthoc_cpca_cpu10_small.json"),
            ("LSTM, post-hoc", "posthoc_lstm_cpu10_small.json"),
            ("untrained SimCore network, post-hoc", "posthoc_untrained_simcore_cpu10_small.json"),
        ],
    ),
}

#: The rows a Table 2 figure draws, where the table has too many to read as bars (default: every row).
FIGURE_ROWS: dict[str, list[str]] = {
    "table2_cpu_distinct": [
        "SimCore, post-hoc probe",
        "LSTM, post-hoc probe",
        "CPC|A, post-hoc probe",
        "No-SG oracle, post-hoc probe",
        "question-only agent, post-hoc probe",
        "untrained SimCore network, post-hoc probe",
    ],
}

#: Written in a table's links where the results folder goes; :func:`fill` makes it relative to the page.
RESULTS_LINK = "@RESULTS@"

MARKER = re.compile(r"<!-- table:(?P<name>[A-Za-z0-9_]+) -->\n(?P<body>.*?)<!-- /table:(?P=name) -->", re.S)


def report(name: str, figures: bool, check: bool) -> tuple[str, list[str]]:
    """One Table 2 by ``agents.probing.report``; returns the table and the problems found when checking."""
    folder, rows = REPORTS[name]
    base = RESULTS / folder
    md_file = base / f"{name}.md"
    args = [f"{label}=" + ",".join(str(base / f) for f in files.split(",")) for label, files in rows]
    problems: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / f"{name}.md" if check else md_file
        cmd = [sys.executable, "-m", "agents.probing.report", *args, "--markdown", str(out)]
        if figures and not check:
            cmd += ["--figure", str(base / f"{name}.png")]
            for label in FIGURE_ROWS.get(name, []):
                cmd += ["--figure-row", label]
        run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if run.returncode:
            raise SystemExit(f"{' '.join(cmd)}\n{run.stderr}")
        table = out.read_text().strip("\n")
    if check:
        if not md_file.exists() or md_file.read_text().strip("\n") != table:
            problems.append(f"{md_file.relative_to(ROOT)} is out of date")
        if not (base / f"{name}.png").exists():
            problems.append(f"{(base / f'{name}.png').relative_to(ROOT)} is missing")
    return table, problems


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _value(key: str, v: Any) -> str:
    if key == "env.shapes":
        return "all 50" if v is None else f"{len(v)}: " + ", ".join(v)
    if isinstance(v, list | tuple):
        return " x ".join(str(x) for x in v) if key.endswith(("channels", "strides", "hidden")) else str(tuple(v))
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        return f"{v:g}" if abs(v) < 1e5 else f"{v:.0e}"
    return str(v)


#: Why a setting differs, for the deviations table (the presets' own comments say more).
WHY = {
    "env_preset": "the room the preset trains in (its `env.*` rows follow)",
    "env.width": "frames at half the paper's resolution: rendering and the encoder on 2 cores",
    "env.height": "as `env.width`",
    "env.max_objects": "fewer objects per room",
    "env.episode_steps": "short episodes: more updates per hour, a shorter memory to keep",
    "env.shapes": "ten shapes of distinct silhouettes: each shape word gets the data a colour word gets",
    "env.room.width": "a smaller L-shaped room",
    "env.room.object_scale": "larger objects fill more of the low-resolution view",
    "env.agent.turn_step": "faster turns in a shorter episode",
    "net.encoder": "the paper's ResNet runs ~30 frames/s on 2 cores; a 3-layer conv instead",
    "net.embedding_norm": "not in the paper: without it the trained states barely differ between rooms",
    "net.embedding_relu": "no ReLU straight before the LayerNorm (it left 22-30% of the units dead)",
    "net.conv_head": "pooled: an object reads the same wherever it is in view",
    "net.init": "Kaiming: at PyTorch's default the embedding barely differs across frames",
    "net.core_forget_bias": "1: at 0 the core halves its memory every step at init; 3 (`cpu_distinct_memory`): "
    "at 1 SimCore's gradient shortens the core's memory (docs/results/simcore_memory)",
    "net.pixel_mean": "standardised pixels",
    "net.pixel_std": "standardised pixels",
    "actor.num_actors": "one actor process steps all rooms with batched inference; the other core learns",
    "simulation.overshoot": "a shorter prediction horizon (`cpu_distinct_objects`: the paper's 16)",
    "simcore.chroma_weight": "not in the paper (`cpu_distinct_objects`): coloured pixels' squared error counts 11 "
    "times a grey pixel's, so the likelihood models the objects (docs/results/simcore_memory)",
    "simcore.target_downsample": "SimCore models the frame at half resolution",
    "simcore.latent_downsample": "a coarser ConvDRAW latent grid",
    "simcore.hidden_channels": "a smaller ConvDRAW",
    "simcore.lambda_max": "GECO's multiplier capped: uncapped, the posterior carries the frame",
    "auxiliary.simcore_cost": "SimCore's loss summed over the frame's modelled values (nats per frame)",
    "auxiliary.simcore_normalise": "not divided by 1 + lambda, so its gradient is not swamped by the RL terms",
    "auxiliary.qa_steps_per_trajectory": "the probe asked at a few steps of each unroll, not every step",
    "auxiliary.qa_extra_questions": "more questions of the room per episode for the online probe",
    "auxiliary.qa_learning_rate": "the online probe's own Adam rate (`paper`: none, the agent's)",
    "impala.unroll_length": "as the paper",
    "impala.batch_size": "not in the paper's table",
    "impala.learning_rate": "as the paper",
    "net.lstm_size": "as the paper",
    "probe.decoding_steps": "as the paper (the post-hoc and oracle runs often use 3)",
    "simcore.kappa": "as the paper: GECO's target, out of reach of the smaller ConvDRAW",
    "total_frames": "the training budget",
    "device": "the learner on a GPU where there is one (`auto`); the actors act on CPU either way",
    "encoder_init": "not in the paper (`cpu_distinct_perceiving`): every agent starts from one encoder taught colour "
    "and shape by privileged labels, so the probes compare cores (docs/notes/2026-12-25-perception-first.md)",
    "freeze_encoder": "not in the paper (`cpu_distinct_perceiving`): that encoder kept fixed; the core, heads and "
    "auxiliary losses train",
}

#: Settings shown even where the three presets agree.
ALWAYS = (
    "impala.unroll_length",
    "impala.batch_size",
    "impala.learning_rate",
    "net.lstm_size",
    "probe.decoding_steps",
    "simcore.kappa",
)

#: Derived or bookkeeping fields the deviations table leaves out.
SKIP = ("simcore.frame_height", "simcore.frame_width", "seed", "out_dir", "checkpoint_every_seconds")


def deviations() -> str:
    """Every setting that differs between the ``paper``, ``cpu``, ``cpu_small``, ``cpu_distinct``,
    ``cpu_distinct_memory``, ``cpu_distinct_objects`` and ``cpu_distinct_perceiving`` presets."""
    sys.path.insert(0, str(ROOT))
    from agents.config import PRESETS
    from env.config import PRESETS as ENV_PRESETS

    names = (
        "paper",
        "cpu",
        "cpu_small",
        "cpu_distinct",
        "cpu_distinct_memory",
        "cpu_distinct_objects",
        "cpu_distinct_perceiving",
    )
    flat = {}
    for n in names:
        cfg = PRESETS[n]
        d = _flatten(cfg.to_dict())
        d.update(_flatten(asdict(ENV_PRESETS[cfg.env_preset]), "env."))
        flat[n] = d
    lines = ["| setting | " + " | ".join(f"`{n}`" for n in names) + " | why |", "|---|" + "---|" * (len(names) + 1)]
    for key in flat["paper"]:
        if key in SKIP:
            continue
        values = [_value(key, flat[n].get(key)) for n in names]
        if len(set(values)) > 1 or key in ALWAYS:
            lines.append(f"| `{key}` | " + " | ".join(values) + f" | {WHY.get(key, '')} |")
    return "\n".join(lines)


def probe_validation() -> str:
    """The probe-validation runs told apart by their recorded configs."""
    lines = [
        "| file | state | oracle code | room preset | rooms | levels | updates | lr | decoding steps | overall"
        " | ceiling |",
        "|---|---|---|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for path in sorted((RESULTS / "probe_validation").glob("*.json")):
        d = json.loads(path.read_text())
        c = d["config"]
        code = c.get("oracle_code", "learned") if d["kind"] == "oracle" else "–"
        levels = "all nine" if len(c["levels"]) == 9 else ", ".join(c["levels"])
        overall = d["overall"]
        lines.append(
            f"| [`{path.stem}`]({RESULTS_LINK}/probe_validation/{path.name}) | {d['kind']} | {code} | "
            f"`{c['preset']}` | {c['rooms']:,} | {levels} | "
            f"{c['updates']:,} | {c['lr']:g} | {c['probe']['decoding_steps']} | {overall['accuracy']:.3f} | "
            f"{overall['ceiling_analytic']:.3f} |"
        )
    return "\n".join(lines)


def perception() -> str:
    """The perception diagnostic's runs (``lab.diagnostics.perception``): room, head, accuracy along time."""
    lines = [
        "| file | room | shapes | conv head | minutes | colour | shape | shape at 1 / 2 / 4 min | held-out views"
        " | most confused |",
        "|---|---|---:|---|---:|---:|---:|---|---:|---|",
    ]
    for path in sorted((RESULTS / "perception").glob("*.json")):
        d = json.loads(path.read_text())
        at = {round(c["minutes"]): c["shape"] for c in d["curve"]}
        curve = " / ".join(f"{at[m]:.3f}" if m in at else "–" for m in (1, 2, 4))
        pair = d["confusion"]["most_confused"][0]
        lines.append(
            f"| [`{path.stem}`]({RESULTS_LINK}/perception/{path.name}) | {d['room']} | "
            f"{len(d['confusion']['labels'])} | {d['net']['conv_head']} | {d['config']['minutes']:g} | "
            f"{d['color']['accuracy']:.3f} | {d['shape']['accuracy']:.3f} | {curve} | {d['shape']['n']:,} | "
            f"{pair['pair'][0]} / {pair['pair'][1]} ({pair['errors']}) |"
        )
    return "\n".join(lines)


def frames_to_answers() -> str:
    """The network at initialisation (``lab.diagnostics.health``) and the explorer's coverage (``env.explorer
    stats``), before and after the fixes."""
    folder = RESULTS / "frames_to_answers"
    lines = [
        "| network | preset | encoder output, mean abs | its spread across frames | dead units | spread after the"
        " LayerNorm | gradient from 9 / 19 / 49 steps back | probe's initial loss (ln V) | policy entropy (ln A) |",
        "|---|---|---:|---:|---:|---:|---|---:|---:|",
    ]
    for path in sorted(folder.glob("health_*.json")):
        d = json.loads(path.read_text())
        back = " / ".join(f"{d['final_state_gradient_k_steps_back'][k]:.2g}" for k in ("9", "19", "49"))
        lines.append(
            f"| [{d['network']}]({RESULTS_LINK}/frames_to_answers/{path.name}) | `{d['preset']}` | "
            f"{d['embedding_mean_abs']:.3g} | {d['embedding_spread_across_frames']:.3g} | "
            f"{d['embedding_dead_units']:.2f} | {d['embedding_spread_after_norm']:.2f} | {back} | "
            f"{d['probe_initial_loss']:.2f} ({d['ln_V']:.2f}) | {d['policy_entropy']:.2f} ({d['ln_A']:.2f}) |"
        )
    lines += [
        "",
        "| explorer | room | forward steps stuck | episodes stuck >= 30% | frames showing an object >= 20 px"
        " | objects seen (>= 50 px) | objects never visible | rooms fully seen |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for path in sorted(folder.glob("explorer_*.json")):
        d = json.loads(path.read_text())
        which = "before" if "before" in path.stem else "after"
        lines.append(
            f"| [{which}]({RESULTS_LINK}/frames_to_answers/{path.name}) | `{d['preset']}` | "
            f"{d['stuck_forward_share']:.3f} | {d['stuck_episode_share']:.2f} | {d['frames_with_object']:.3f} | "
            f"{d['objects_seen']:.3f} | {d['objects_never_visible']:.3f} | {d['rooms_fully_seen']:.2f} |"
        )
    return "\n".join(lines)


def supervised_dense() -> str:
    """End-to-end QA without RL, dense questions (``lab.diagnostics.supervised --dense``): all and seen."""
    lines = [
        "| run | level | accuracy | n | seen | seen n | question-only ceiling |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for path in sorted((RESULTS / "supervised_dense").glob("*.json")):
        d = json.loads(path.read_text())
        for lv in [k for k in d if isinstance(d[k], dict) and "accuracy" in d[k]]:
            r, seen = d[lv], d[lv].get("seen", {})
            acc = "–" if seen.get("accuracy") is None else f"{seen['accuracy']:.3f}"
            lines.append(
                f"| [`{path.stem}`]({RESULTS_LINK}/supervised_dense/{path.name}) | {lv} | {r['accuracy']:.3f} | "
                f"{r['n']:,} | {acc} | {seen.get('n', 0):,} | {r['ceiling']:.3f} |"
            )
    return "\n".join(lines)


#: The reader square: networks (rows) reading the episodes one agent played (columns); name -> result-file stem.
#: Every reader but the untrained network also plays the episodes (a column).
READERS = {"SimCore seed 1": "simcore_s1", "LSTM seed 1": "lstm_s1", "untrained network": "untrained"}
READERS_3M = {"SimCore 3M seed 2": "simcore_3m_s2", "LSTM 3M seed 2": "lstm_3m_s2", "untrained network": "untrained"}


def readers(by: dict[str, str] = READERS, frames: str = "1M") -> str:
    """Seen colour and shape of each network in ``by`` (label: result stem) reading the episodes of each agent in
    ``by`` (``agents.probe run --reader``), from ``posthoc_READER_reads_AGENT.json``; an agent reading its own
    episodes is its ``posthoc_AGENT.json``."""
    sys.path.insert(0, str(ROOT))
    from agents.probing.report import cell

    folder = RESULTS / "cpu_distinct"
    episodes_of = [label for label, stem in by.items() if stem != "untrained"]
    head = "| read by | " + " | ".join(f"{a}'s episodes: colour | shape" for a in episodes_of) + " |"
    lines = [head, "|---|" + "---:|" * (2 * len(episodes_of))]
    ns = {}
    for reader, stem in by.items():
        cells = []
        for agent in episodes_of:
            own = by[agent]
            name = f"posthoc_{own}.json" if stem == own else f"posthoc_{stem}_reads_{own}.json"
            d = json.loads((folder / name).read_text())
            colour, shape = d["color"]["seen"], d["shape"]["seen"]
            cells += [f"[{cell(colour)}]({RESULTS_LINK}/cpu_distinct/{name})", cell(shape)]
            # the same episodes give every reader the same seen questions
            ns[agent] = f"{agent}'s episodes: n {colour['n']} colour, {shape['n']} shape"
        lines.append(f"| {reader} | " + " | ".join(cells) + " |")
    return (
        "\n".join(lines)
        + f"\n\nSeen questions, 300 held-out rooms, agents trained for {frames} frames, ± half the 95% interval; "
        + "; ".join(ns.values())
        + "."
    )


#: Issue 31 step 4: the paired-readers report the README's ordering table reads, and each reader's label.
ORDERING_REPORT = "cpu_distinct_objects/readers_simcore_3m_s0.json"
ORDERING_AGENT = "SimCore (`cpu_distinct_objects`, 3M, seed 0)"
ORDERING_LABELS = {
    "untrained": "untrained network",
    "simcore_cpu_distinct": "SimCore (`cpu_distinct`, served)",
    "lstm_cpu_distinct": "LSTM (`cpu_distinct`, served)",
}
ORDERING_MIN_N = 30
"""Fewer paired questions than this at a level and its comparison is not judged."""
#: Reports of other agents that read the ordering agent's network on *their* episodes (report, the agent's reader
#: name there, column label): each gives a column of ordering agent − that report's agent, the paired difference
#: read backwards.  A column waits until its report exists.
ORDERING_MIRRORS = [
    (
        "cpu_distinct_objects/readers_lstm_3m_s0.json",
        "simcore_cpu_distinct_objects_s0",
        "LSTM (`cpu_distinct_objects`, 3M, seed 0; on its episodes)",
    ),
    (
        "cpu_distinct_objects/readers_cpca_3m_s0.json",
        "simcore_cpu_distinct_objects_s0",
        "CPC\\|A (`cpu_distinct_objects`, 3M, seed 0; on its episodes)",
    ),
]
#: Further reports on the ordering agent's own episodes, with readers its report lacks (report, reader name, column
#: label): each adds a column of agent − that reader as it stands.  A column waits until its report exists.
ORDERING_MORE = [
    (
        "cpu_distinct_objects/readers_simcore_3m_s0_lstm.json",
        "lstm_cpu_distinct_objects_s0",
        "LSTM (`cpu_distinct_objects`, 3M, seed 0; on SimCore's episodes)",
    ),
]


def verdict(diff: dict) -> str:
    """A paired difference's reading: above, below, or level (its 95% interval holds 0)."""
    lo, hi = diff["ci95"]
    return "**above**" if lo > 0 else "**below**" if hi < 0 else "level"


def mirror(paired: dict) -> dict:
    """``agent - reader`` paired differences read as ``reader - agent``: each level's difference negated and its
    interval flipped (the bootstrap's percentiles of the negated difference)."""
    return {
        lv: {sub: {**d, "diff": -d["diff"], "ci95": [-d["ci95"][1], -d["ci95"][0]]} for sub, d in subs.items()}
        for lv, subs in paired.items()
    }


def ordering(
    report: str = ORDERING_REPORT,
    mirrors: list[tuple[str, str, str]] = ORDERING_MIRRORS,
    more: list[tuple[str, str, str]] = ORDERING_MORE,
) -> str:
    """Level by level, the agent of ``report`` against every other reader of its episodes (seen questions, and
    colour and shape on objects last seen 5+ steps ago), paired differences in points with their 95% interval from
    a bootstrap over rooms, beside the paper's SimCore − LSTM; nothing in it is typed by hand.  Each of ``mirrors``
    whose report exists adds a column from the other side: that agent's episodes, read by both networks; each of
    ``more`` a column from another report on the agent's own episodes."""
    sys.path.insert(0, str(ROOT))
    from agents.probing.report import PAPER_TABLE2

    data = json.loads((RESULTS / report).read_text())
    pairs = {}
    for key, paired in data["paired"].items():
        name = key.removeprefix("agent-")
        pairs[ORDERING_LABELS.get(name, name)] = paired
    notes = []
    for (other, reader, label), backwards in [(m, False) for m in more] + [(m, True) for m in mirrors]:
        if not (RESULTS / other).exists():
            continue
        paired = json.loads((RESULTS / other).read_text())["paired"][f"agent-{reader}"]
        pairs[label] = mirror(paired) if backwards else paired
        how = (
            "is the other way round: that agent's episodes, both networks reading them (its own n per level)"
            if backwards
            else "is a second step-1 run on the same episodes with that reader (its own probes)"
        )
        notes.append(f" The column from [{Path(other).stem}]({RESULTS_LINK}/{other}) {how}.")
    head = " | ".join(f"− {name}" for name in pairs)
    lines = [
        f"| level | n | {ORDERING_AGENT} | {head} | paper: SimCore − LSTM |",
        "|---|---:|---:|" + "---:|" * len(pairs) + "---:|",
    ]
    levels = [lv for lv in data["readers"]["agent"] if lv in PAPER_TABLE2["SimCore"]]
    rows = [(lv, "seen") for lv in levels] + [("color", "5+"), ("shape", "5+")]
    for lv, sub in rows:
        agent = data["readers"]["agent"][lv]["seen"]
        if sub == "5+":
            agent = agent["by_recency"]["5+"]
        n = next(iter(pairs.values()))[lv][sub]["n"]
        cells = []
        for diff in (p[lv][sub] for p in pairs.values()):
            lo, hi = diff["ci95"]
            cells.append(
                "too few"
                if min(n, diff["n"]) < ORDERING_MIN_N
                else f"{100 * diff['diff']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] {verdict(diff)}"
            )
        paper = PAPER_TABLE2["SimCore"][lv][0] - PAPER_TABLE2["LSTM"][lv][0] if sub == "seen" else None
        name = f"`{lv}`" + (" (last seen 5+ steps ago)" if sub == "5+" else "")
        acc = "n/a" if agent["accuracy"] is None else f"{100 * agent['accuracy']:.1f}"
        lines.append(
            f"| {name} | {n:,} | {acc} | " + " | ".join(cells) + f" | {'–' if paper is None else f'{paper:+d}'} |"
        )
    probe = data["probe_data"]
    return (
        "\n".join(lines) + f"\n\nSeen questions about objects the agent saw (percent; differences in points), "
        f"[one probe per network]({RESULTS_LINK}/{report}) on the same {probe['train_rooms']:,}-room pool "
        f"({probe['passes']:.2f} passes) and the same {probe['test_rooms']} held-out rooms, the agent's episodes; "
        f"**above** / **below**: the 95% interval excludes 0; levels with fewer than {ORDERING_MIN_N} paired "
        "questions are not judged." + "".join(notes)
    )


#: Where the agents lose shape (``lab.diagnostics.readout --target shape --min-pixels 50``): result files under
#: docs/results and their column labels, each agent beside its untrained network reading its episodes
#: (``--reader untrained``).  A column waits until its file exists.
OBJ = "cpu_distinct_objects"
SHAPE_READOUTS = [
    (f"{OBJ}/shape_readout_simcore_3m_s0.json", "SimCore"),
    (f"{OBJ}/shape_readout_simcore_3m_s0_untrained.json", "untrained, SimCore's episodes"),
    (f"{OBJ}/shape_readout_lstm_3m_s0.json", "LSTM"),
    (f"{OBJ}/shape_readout_lstm_3m_s0_untrained.json", "untrained, LSTM's episodes"),
    (f"{OBJ}/shape_readout_cpca_3m_s0.json", "CPC|A"),
    (f"{OBJ}/shape_readout_cpca_3m_s0_untrained.json", "untrained, CPC|A's episodes"),
]
#: The same readouts of the colours (``--target colour``), the positive control: where the QA probe says a
#: network gained over its initial weights, the readout must say so too.
COLOUR_READOUTS = [
    (f"{OBJ}/colour_readout_simcore_3m_s0.json", "SimCore"),
    (f"{OBJ}/colour_readout_simcore_3m_s0_untrained.json", "untrained, SimCore's episodes"),
]
#: The offline networks of issue 31 step 2 (``docs/results/simcore_memory``), each reading the objects-preset
#: SimCore's episodes (``--reader runs/simcore_memory/NAME``): has any offline objective taught the encoder shape?
OFFLINE_SHAPE = [
    (f"{OBJ}/shape_readout_simcore_3m_s0_untrained.json", "RL SimCore's initial weights"),
    ("simcore_memory/shape_readout_frozen_fb3.json", "offline initial weights (frozen_fb3)"),
    ("simcore_memory/shape_readout_sc400_fb3_os16_hcd_cw10.json", "SimCore, chroma x11 (the preset's recipe)"),
    ("simcore_memory/shape_readout_sc400_fb3_os16_hcd_cw10_td1.json", "the same at 48x36"),
    ("simcore_memory/shape_readout_sc400_fb3_os16_hcd_ow10.json", "SimCore, object pixels x11 (privileged)"),
    ("simcore_memory/shape_readout_sc400_fb3_td1.json", "SimCore at 48x36, unweighted"),
    ("simcore_memory/shape_readout_sc1500_fb3.json", "SimCore, 1,500 updates"),
    ("simcore_memory/shape_readout_cpca400_fb3.json", "CPC|A"),
    (
        "simcore_memory/shape_readout_sc400_fb3_os16_hcd_cw10_alr3.json",
        "chroma x11, agent Adam 1e-3 (encoder moves as in RL)",
    ),
    ("simcore_memory/shape_readout_sc400_fb3_os16_hcd_cw10_td1_alr3.json", "the same at 48x36"),
]

# Issue 31's search for a loss that teaches the encoder shape (lab/experiments/shape_readout/queue_shape.sh): every
# trained network 400 updates with the agent's Adam at 1e-3; the pooled conv head (cpu_distinct) and the flattened
# one (cpu_small's network); readouts on the objects-preset SimCore's episodes.
SHAPE_SEARCH = [
    ("simcore_memory/shape_readout_frozen_fb3.json", "pooled head, initial weights"),
    ("simcore_memory/shape_readout_sc400_fb3_os16_hcd_cw10_alr3.json", "pooled, SimCore chroma x11"),
    ("simcore_memory/shape_readout_fr400_fb3_emb_cw10_alr3.json", "pooled, z_t decoded to x_t"),
    ("simcore_memory/shape_readout_fr400_fb3_os16_cw10_alr3.json", "pooled, s_t^k decoded to x_{t+k}"),
    ("simcore_memory/shape_readout_frozen_fb3_flat.json", "flattened head, initial weights"),
    ("simcore_memory/shape_readout_sc400_fb3_os16_hcd_cw10_alr3_flat.json", "flattened, SimCore chroma x11"),
    ("simcore_memory/shape_readout_fr400_fb3_emb_cw10_alr3_flat.json", "flattened, z_t decoded to x_t"),
    ("simcore_memory/shape_readout_fr400_fb3_emb_cw10_ew30_alr3.json", "pooled, z_t to x_t, edges x31 more"),
    ("simcore_memory/shape_readout_fr1500_fb3_emb_cw10_alr3.json", "pooled, z_t to x_t, 1,500 updates"),
    ("simcore_memory/shape_readout_fr3000_fb3_emb_cw10_alr3.json", "pooled, z_t to x_t, 3,000 updates"),
    ("simcore_memory/shape_readout_pre500_frozen_fb3.json", "positive control: encoder taught shape (privileged)"),
]


def readout_table(entries: list[tuple[str, str]], noun: str) -> str:
    """Linear readouts of ``noun`` (shapes, colours) from the frame embedding and the state, per network of
    ``entries``: the held-out ROC AUC (mean over the targets, one-vs-rest) and, where one object is in view, the
    top-1 accuracy of naming it."""
    found = [(RESULTS / f, label) for f, label in entries if (RESULTS / f).exists()]
    data = [json.loads(path.read_text()) for path, _ in found]

    def auc(r: dict | None) -> str:
        return "–" if r is None or r["auc"] is None else f"{r['auc']:.3f}"

    sys.path.insert(0, str(ROOT))
    from agents.probing.evaluate import wilson_interval

    def top1(r: dict) -> str:
        t = r.get("top1")
        if not t or t["accuracy"] is None:
            return "–"
        lo, hi = wilson_interval(round(t["accuracy"] * t["n"]), t["n"])
        return f"{t['accuracy']:.3f} [{lo:.3f}, {hi:.3f}]"

    chance = sorted({d["readouts"]["current"].get("top1", {}).get("chance") for d in data} - {None})
    one = f"… the one {noun[:-1]} in view, top-1 (chance {', '.join(f'{c:g}' for c in chance)})"
    rows: list[tuple[str, Callable[[dict], str]]] = [
        (f"frame embedding z_t → {noun} in view at t (AUC)", lambda d: auc(d["readouts"]["perception"])),
        (one, lambda d: top1(d["readouts"]["perception"])),
        (f"state after frame t → {noun} in view at t (AUC)", lambda d: auc(d["readouts"]["current"])),
        (one, lambda d: top1(d["readouts"]["current"])),
        (f"state after t → {noun} seen before, out of view at t (AUC)", lambda d: auc(d["readouts"]["seen_so_far"])),
        ("… the same from z_t (AUC; control)", lambda d: auc(d["readouts"]["seen_so_far_z"])),
        (f"state after t → {noun} in view at t − 10 (AUC)", lambda d: auc(d["lags"].get("10", {}).get("state"))),
        (f"final state → {noun} seen in the episode (AUC)", lambda d: auc(d["readouts"]["memory"])),
    ]
    links = [
        f"[{label.replace('|', chr(92) + '|')}]({RESULTS_LINK}/{p.relative_to(RESULTS).as_posix()})"
        for p, label in found
    ]
    lines = ["| readout | " + " | ".join(links) + " |", "|---|" + "---:|" * len(found)]
    lines += [f"| {name} | " + " | ".join(get(d) for d in data) + " |" for name, get in rows]
    n = sorted({d["readouts"]["current"].get("top1", {}).get("n") for d in data} - {None})
    cfg = data[0]["config"]
    return (
        "\n".join(lines)
        + f"\n\nHeld-out rooms of each agent's own sampled policy ({cfg['episodes'] - 2 * cfg['episodes'] // 3} of "
        f"{cfg['episodes']} episodes; every {cfg['frame_stride']}th frame), an object in view when it covers "
        f"{cfg['min_pixels']}+ pixels; one L2 logistic regression per {noun[:-1]} on standardised features; top-1 "
        f"on the held-out frames with exactly one {noun[:-1]} in view (n {', '.join(f'{x:,}' for x in n)}; 95% "
        "Wilson interval; frames of one room are not independent, so it is a lower bound on the uncertainty)."
    )


def shape_search_runs() -> str:
    """Per network of :data:`SHAPE_SEARCH` (its run folder in docs/results/simcore_memory): the offline QA probe's
    held-out seen colour and seen shape, and how far its encoder's convolutions moved from their initial weights
    (docs/results/simcore_memory/weight_change.json)."""
    sys.path.insert(0, str(ROOT))
    from agents.probing.evaluate import wilson_interval

    moved = json.loads((RESULTS / "simcore_memory" / "weight_change.json").read_text())

    def seen(r: dict, level: str) -> str:
        s = r[level]["seen"]
        lo, hi = wilson_interval(round(s["accuracy"] * s["n"]), s["n"])
        return f"{s['accuracy']:.3f} [{lo:.3f}, {hi:.3f}]"

    lines = [
        "| network | objective | QA probe: seen colour | seen shape | encoder convs moved |",
        "|---|---|---:|---:|---:|",
    ]
    for readout, label in SHAPE_SEARCH:
        name = readout.removeprefix("simcore_memory/shape_readout_").removesuffix(".json")
        result = RESULTS / "simcore_memory" / name / "result.json"
        if not result.exists():
            continue
        r = json.loads(result.read_text())
        cfg = r["config"]
        objective = cfg["objective"]
        if objective == "frames":
            objective += f" ({cfg['frame_source'] or 'simulation'})"
        change = moved.get(f"offline {name}", {}).get("encoder convs")
        if change is not None:
            moved_text = f"{change:.1%}"
        elif objective == "frozen" and not cfg["encoder_pretrain_updates"]:
            moved_text = "0 (initial weights)"
        else:
            moved_text = "–"
        link = f"[{label}]({RESULTS_LINK}/simcore_memory/{name}/)"
        lines.append(f"| {link} | {objective} | {seen(r, 'color')} | {seen(r, 'shape')} | {moved_text} |")
    return "\n".join(lines) + (
        "\n\nThe offline tool's QA probe on each network's detached final state (1,500 updates on 3,000 "
        "scripted-explorer rooms, 500 held out; 95% Wilson interval); the weight change is ||trained − initial|| / "
        "||initial|| over the encoder's conv weights (`lab/experiments/shape_readout/weight_change.py`)."
    )


# Issue 31, perception first (lab/experiments/perception_first/queue.sh): the encoder taught colour and shape by
# privileged labels (500 updates) and frozen; then a loss trains the core alone, or nothing does (the control).
PERCEPTION_FIRST = [
    ("pre500_frozen_fb3", "control: core at its initial weights"),
    ("pre500_sc1500_os16_cw10_fenc", "SimCore trains the core (overshoot 16, chroma x11)"),
    ("pre500_cpca1500_os16_fenc", "CPC|A trains the core (overshoot 16)"),
    ("pre500_qa1500_fenc", "the QA loss trains the core (No-SG's path)"),
    ("pre500_frozen_fb3_s1", "seed 1: control"),
    ("pre500_sc1500_os16_cw10_fenc_s1", "seed 1: SimCore"),
    ("pre500_cpca1500_os16_fenc_s1", "seed 1: CPC|A"),
    ("pre500_frozen_fb3_s2", "seed 2: control"),
    ("pre500_sc1500_os16_cw10_fenc_s2", "seed 2: SimCore"),
    ("pre500_sc625_os16_cw10_fenc_alr4", "SimCore at RL's budget (625 updates at Adam 1e-4), seed 0"),
]

PERCEPTION_FIRST_READOUTS = [(f"simcore_memory/shape_readout_{name}.json", label) for name, label in PERCEPTION_FIRST]


def perception_first() -> str:
    """Per run of :data:`PERCEPTION_FIRST` (docs/results/simcore_memory/NAME): the offline QA probe's held-out
    seen colour and shape, the same on objects last in view 5+ steps before the question, and each run minus the
    control on identical questions (``paired.json``, a bootstrap over rooms)."""
    sys.path.insert(0, str(ROOT))
    from agents.probing.evaluate import wilson_interval

    paired = json.loads((RESULTS / "simcore_memory" / "paired.json").read_text())

    def acc(s: dict) -> str:
        lo, hi = wilson_interval(round(s["accuracy"] * s["n"]), s["n"])
        return f"{s['accuracy']:.3f} [{lo:.3f}, {hi:.3f}]"

    def diff(name: str, level: str, sub: str, among: dict | None = None) -> str:
        d = (paired if among is None else among).get(name, {}).get(level, {}).get(sub)
        if not d or d.get("diff") is None:
            return "–"
        lo, hi = d["ci95"]
        return f"{100 * d['diff']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"

    lines = [
        "| core trained by | seen colour | seen shape | colour, last seen 5+ steps ago | shape, 5+ | "
        "minus control: colour 5+ | shape 5+ | overall 5+ |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, label in PERCEPTION_FIRST:
        path = RESULTS / "simcore_memory" / name / "result.json"
        if not path.exists():
            continue
        r = json.loads(path.read_text())
        c, sh = r["color"]["seen"], r["shape"]["seen"]
        cells = [acc(c), acc(sh), acc(c["by_recency"]["5+"]), acc(sh["by_recency"]["5+"])]
        cells += [diff(name, lv, "5+") for lv in ("color", "shape", "overall")]
        link = f"[{label.replace('|', chr(92) + '|')}]({RESULTS_LINK}/simcore_memory/{name}/)"
        lines.append(f"| {link} | " + " | ".join(cells) + " |")
    pooled = paired.get("pooled", {})
    for name, label in PERCEPTION_FIRST:
        if name in pooled:  # the recipe's seeds, each against its own seed's control, in one bootstrap
            seeds_of = f"{len(pooled[name]['runs'])} seeds pooled"
            cells = ["–"] * 4 + [diff(name, lv, "5+", pooled) for lv in ("color", "shape", "overall")]
            lines.append(f"| {label.replace('|', chr(92) + '|')}: {seeds_of} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + (
        "\n\nThe offline tool's QA probe on each network's detached final state (the QA row: the core trained "
        "with the probe), 1,500 updates on 3,000 scripted-explorer rooms, 500 held out; within a seed every encoder is "
        "the same (500 updates on privileged colour and shape labels, then frozen), and each seed has its own rooms, "
        "pretraining and initial core. 95% Wilson intervals; the differences are points, paired on identical "
        "questions, 95% interval of a bootstrap over rooms (pooled rows: each seed against its own control, all in "
        "one bootstrap)."
    )


#: The README's headline rows: our agent (label) -> its post-hoc result files in docs/results/cpu_distinct (seeds
#: comma-separated, averaged) and the paper's Table 2 row it stands beside (None: the paper has no such row).
HEADLINE: list[tuple[str, str, str | None]] = [
    ("SimCore", seeds("posthoc_simcore"), "SimCore"),
    ("CPC|A", seeds("posthoc_cpca"), "CPC|A"),
    ("LSTM", seeds("posthoc_lstm"), "LSTM"),
    ("No-SG (oracle)", "posthoc_nosg_s0.json", "No SG (oracle)"),
    ("question-only", "posthoc_question_only_s0.json", "Question-only"),
    (
        "untrained network (random weights), reading SimCore seed 1's episodes",
        "posthoc_untrained_reads_simcore_s1.json",
        None,
    ),
]


def headline() -> str:
    """The README's one table: per agent, seen colour, seen shape and overall, the paper's beside ours (post hoc,
    ``cpu_distinct``, 1M frames), then what the figures say of the paper's ordering, computed from them."""
    sys.path.insert(0, str(ROOT))
    from agents.probing.report import PAPER_TABLE2, _cell_text, cell, combine_seeds, load_result

    folder = RESULTS / "cpu_distinct"
    lines = [
        "| agent | seeds | seen colour: paper | ours | seen shape: paper | ours | overall: paper | ours |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    ours: dict[str, dict[str, float]] = {}
    for label, files, paper_row in HEADLINE:
        result = combine_seeds([load_result(folder / f) for f in files.split(",")])
        paper = PAPER_TABLE2.get(paper_row or "", {})
        n_seeds = len(files.split(","))
        cells = [str(n_seeds)]
        for level, entry in (("color", result["color"]["seen"]), ("shape", result["shape"]["seen"])):
            cells += [f"{paper[level][0]}" if paper else "–", cell(entry).removesuffix(f" ({n_seeds} seeds)")]
        cells += [
            f"{paper['overall'][0]}" if paper else "–",
            cell(result["overall"]).removesuffix(f" ({n_seeds} seeds)"),
        ]
        link = f"[{_cell_text(label)}]({RESULTS_LINK}/cpu_distinct/{files.split(',')[0]})"
        lines.append(f"| {link} | " + " | ".join(cells) + " |")
        ours[label] = {
            "color": 100 * result["color"]["seen"]["accuracy"],
            "shape": 100 * result["shape"]["seen"]["accuracy"],
            "overall": 100 * result["overall"]["accuracy"],
        }

    def gap(a: str, b: str, level: str) -> str:
        return f"{ours[a][level] - ours[b][level]:+.0f}"

    def paper_gap(a: str, b: str, level: str) -> str:
        return f"{PAPER_TABLE2[a][level][0] - PAPER_TABLE2[b][level][0]:+d}"

    untrained = HEADLINE[-1][0]
    notes = [
        "",
        "Accuracies in percent on questions about objects the agent saw (overall: all questions), post-hoc probe "
        "on 300 held-out rooms; several seeds give their mean ± the standard deviation across seeds, one seed ± "
        "half its 95% interval. SimCore − LSTM, in points, ours (paper): "
        + ", ".join(
            f"{lv} {gap('SimCore', 'LSTM', lv)} ({paper_gap('SimCore', 'LSTM', lv)})"
            for lv in ("color", "shape", "overall")
        )
        + "; SimCore − the untrained network: "
        + ", ".join(f"{lv} {gap('SimCore', untrained, lv)}" for lv in ("color", "shape", "overall"))
        + "; No-SG − SimCore: "
        + ", ".join(f"{lv} {gap('No-SG (oracle)', 'SimCore', lv)}" for lv in ("color", "shape", "overall"))
        + ".",
    ]
    return "\n".join(lines + notes)


def from_json(module: str, file: str) -> str:
    """What a benchmark prints for its committed JSON (``python -m MODULE --from-json FILE``)."""
    cmd = [sys.executable, "-m", module, "--from-json", str(RESULTS / "benchmarks" / file)]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if run.returncode:
        raise SystemExit(f"{' '.join(cmd)}\n{run.stderr}")
    return run.stdout.strip("\n")


def agents_speed() -> str:
    """End-to-end training speed (``agents.bench``) beside the learner's phases (``lab.benchmarks.profile``)."""
    bench = json.loads((RESULTS / "benchmarks" / "bench_agents.json").read_text())
    prof = json.loads((RESULTS / "benchmarks" / "profile_agents.json").read_text())
    kinds = ("lstm", "cpca", "simcore")

    def ms(key: str) -> list[str]:
        return [f"{1000 * prof[k][key]:,.0f}" for k in kinds]

    rows = [
        (
            "end-to-end training, frames/s (quiet machine)",
            [f"{bench[k]['frames_per_second']:,.0f}" for k in kinds],
            "1,000 (lstm), 600 (simcore)",
        ),
        ("learner: replay forward, ms", ms("forward"), ""),
        ("learner: backward, ms", ms("backward"), ""),
        ("learner: whole update, ms", ms("total"), ""),
        (
            "learner: auxiliary losses (forward), ms",
            [f"{1000 * sum(v for key, v in prof[k].items() if key.startswith('aux/')):,.0f}" for k in kinds],
            "",
        ),
        ("learner bound, frames/s", [f"{prof[k]['learner_frames_per_second']:,.0f}" for k in kinds], ""),
        (
            "actor bound (32 rooms, one process), frames/s",
            [f"{prof[k]['actor_frames_per_second']:,.0f}" for k in kinds],
            "",
        ),
    ]
    lines = ["| | " + " | ".join(kinds) + " | target |", "|---|" + "---:|" * (len(kinds) + 1)]
    lines += [f"| {name} | " + " | ".join(values) + f" | {target} |" for name, values, target in rows]
    return "\n".join(lines)


def fill(text: str, tables: dict[str, str], page: Path) -> str:
    def repl(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in tables:
            raise SystemExit(f"{page.relative_to(ROOT)}: unknown table {name!r}; known: {sorted(tables)}")
        table = tables[name].replace(RESULTS_LINK, os.path.relpath(RESULTS, page.parent))
        return f"<!-- table:{name} -->\n{table}\n<!-- /table:{name} -->"

    return MARKER.sub(repl, text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if anything is out of date")
    parser.add_argument("--no-figures", action="store_true", help="rewrite the tables only")
    args = parser.parse_args(argv)

    problems: list[str] = []
    tables: dict[str, str] = {}
    for name in REPORTS:
        tables[name], found = report(name, figures=not args.no_figures, check=args.check)
        problems += found
    builders: dict[str, Callable[[], str]] = {
        "deviations": deviations,
        "probe_validation": probe_validation,
        "bench_env": lambda: from_json("lab.benchmarks.room", "bench_env.json"),
        "bench_app": lambda: from_json("app.bench", "bench_app.json"),
        "agents_speed": agents_speed,
        "perception": perception,
        "frames_to_answers": frames_to_answers,
        "supervised_dense": supervised_dense,
        "readers": readers,
        "readers_3m": lambda: readers(READERS_3M, "3M"),
        "headline": headline,
    }
    for name, entries, noun in (
        ("shape_readout", SHAPE_READOUTS, "shapes"),
        ("colour_readout", COLOUR_READOUTS, "colours"),
        ("offline_shape", OFFLINE_SHAPE, "shapes"),
        ("shape_search", SHAPE_SEARCH, "shapes"),
        ("perception_first_readout", PERCEPTION_FIRST_READOUTS, "shapes"),
    ):
        if any((RESULTS / f).exists() for f, _ in entries):
            builders[name] = lambda e=entries, w=noun: readout_table(e, w)
    if (RESULTS / "simcore_memory" / "weight_change.json").exists():
        builders["shape_search_runs"] = shape_search_runs
    if (RESULTS / "simcore_memory" / "pre500_frozen_fb3" / "result.json").exists():
        builders["perception_first"] = perception_first
    if (RESULTS / ORDERING_REPORT).exists():  # issue 31 step 3's first run; until it is scored the table waits
        builders["ordering"] = ordering
    for name, build in builders.items():
        tables[name] = build()

    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    used: set[str] = set()
    for page in pages:
        text = page.read_text()
        used |= {m.group("name") for m in MARKER.finditer(text)}
        new = fill(text, tables, page)
        if new != text:
            if args.check:
                problems.append(f"{page.relative_to(ROOT)} is out of date")
            else:
                page.write_text(new)
                print(f"wrote {page.relative_to(ROOT)}")
    for name in sorted(set(tables) - used):
        problems.append(f"table {name!r} is shown on no page")
    for p in problems:
        print(p, file=sys.stderr)
    if problems and args.check:
        print("run: python scripts/make_docs.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Paired differences between the offline runs and their frozen controls, from a bootstrap over rooms.

    python -m lab.experiments.simcore_memory.paired [--cache runs/cache] [--runs runs/simcore_memory]

Every run of ``lab.diagnostics.supervised`` scores the same held-out questions of the same 500 rooms, so a run and
its control (the frozen network with the same forget-gate bias and seed) can be compared question by question: the
interval of a paired bootstrap over rooms is narrower than the unpaired one the table gives.  The result files
keep accuracies, not per-question answers, so each run is scored again from its saved weights (``model`` and
``probe.safetensors`` in its run folder, under ``--runs``) on the cached test episodes; the re-scored accuracies
are checked against the run's ``result.json`` before they are used.  Each run's answers are kept in its results
folder as ``scored.json.gz`` (so the comparison can be redone without the weights), and the differences are
written to ``docs/results/simcore_memory/paired.json``.
"""

from __future__ import annotations

import argparse
import functools
import gzip
import json
import sys
from pathlib import Path

import safetensors.torch
import torch

from agents.probing.posthoc import PosthocConfig, paired_readers, score_levels
from env.questions import LEVELS, QuestionConfig
from lab.diagnostics import supervised

HERE = Path(__file__).resolve().parents[3] / "docs" / "results" / "simcore_memory"
SCORED = "scored.json.gz"


@torch.no_grad()
def rescore(result: dict, weights: Path, cache: str) -> dict:
    """The run's probe on its held-out questions, every answer kept (``score_levels`` with ``keep``)."""
    cfg = supervised.config_of(result)
    model, env_cfg = supervised.build_model(cfg)
    model.load_state_dict(safetensors.torch.load_file(weights / "model.safetensors"))
    qcfg = QuestionConfig.for_env(env_cfg)
    probe = supervised.build_probe(model, qcfg, cfg)
    probe.load_state_dict(safetensors.torch.load_file(weights / "probe.safetensors"))
    model.eval(), probe.eval()
    _, test, train_q, test_q, _ = supervised.run_data(cfg, env_cfg, qcfg, cache)  # the run's own questions
    levels = [lv for lv in LEVELS if lv in train_q.answers and lv in test_q.answers]
    states = supervised.state_set(model, test, env_cfg, cfg.blind)
    pcfg = PosthocConfig(eval_per_level=cfg.eval_per_level, seed=cfg.seed, control=False, compositional=False)
    report = score_levels({"probe": (probe, False)}, train_q, states, test_q, levels, pcfg, qcfg, keep=True)
    scored = report.pop("_scored")
    for lv in levels:  # the weights and questions are the run's: its accuracies must come back
        was, now = result[lv]["accuracy"], report[lv]["accuracy"]
        if abs(was - now) > 0.002:
            raise ValueError(f"{weights}: {lv} re-scored {now:.4f}, result.json says {was:.4f}: not the same run")
    return scored


@functools.cache
def scored_of(name: str, runs: Path, cache: str) -> dict:
    path = HERE / name / SCORED
    if path.is_file():
        return json.loads(gzip.decompress(path.read_bytes()))
    result = json.loads((HERE / name / "result.json").read_text())
    print(f"re-scoring {name} from {runs / name}", file=sys.stderr)
    scored = rescore(result, runs / name, cache)
    path.write_bytes(gzip.compress(json.dumps(scored).encode(), mtime=0))
    return scored


def recipe(result: dict) -> str:
    """A run's configuration without its seed: the runs of one recipe on other rooms, explorers and weights.  Unset
    settings (None) are left out, so a run recorded before a setting existed pools with the later runs of its
    recipe."""
    return json.dumps({k: v for k, v in result["config"].items() if k != "seed" and v is not None}, sort_keys=True)


def control_key(result: dict) -> tuple:
    """What a run's control shares with it: the frozen network of the same forget-gate bias and seed (same rooms),
    built by the same preset (the pooled or the flattened conv head) and with the same encoder pretraining (none, or
    the same privileged updates): a run's initial weights, which the control keeps.  (The key was the bias and the
    seed alone until the flattened and pretrained controls joined the folder; then every run would have been
    paired with whichever control came last.)"""
    cfg = result["config"]
    return (
        cfg.get("core_forget_bias"),
        cfg["seed"],
        cfg.get("train_preset", "cpu_distinct"),
        cfg.get("encoder_pretrain_updates") or 0,
        bool(cfg.get("encoder_pretrain_joint")),
    )


def pool_seeds(results: dict[str, dict], controls: dict[tuple, str], runs: Path, cache: str) -> dict[str, dict]:
    """Per recipe run with two or more seeds, each against its own seed's control: every seed's paired questions
    in one bootstrap over rooms (a seed's rooms are its own: they are renumbered apart), so the interval covers
    the spread between seeds' rooms as well as within them."""
    groups: dict[str, list[str]] = {}
    for name, result in sorted(results.items()):
        if result["config"]["objective"] != "frozen":
            groups.setdefault(recipe(result), []).append(name)
    pooled: dict[str, dict] = {}
    for names in groups.values():
        if len(names) < 2:
            continue
        pairs = []
        for name in names:
            control = controls.get(control_key(results[name]))
            if control is None:
                continue
            try:
                pairs.append((name, scored_of(name, runs, cache), scored_of(control, runs, cache)))
            except (FileNotFoundError, ValueError) as e:
                print(f"{name}: left out of the pooled figures ({e})", file=sys.stderr)
        if len(pairs) < 2:
            continue
        merged_a: dict[str, dict[str, list]] = {}
        merged_b: dict[str, dict[str, list]] = {}
        for k, (_, a, b) in enumerate(pairs):
            for lv in a:
                if lv not in b or a[lv]["seen"] is None or a[lv]["recency"] is None:
                    continue
                for merged, scored in ((merged_a, a), (merged_b, b)):
                    into = merged.setdefault(lv, {"hits": [], "rooms": [], "seen": [], "recency": []})
                    into["hits"] += scored[lv]["hits"]
                    into["rooms"] += [k * 1_000_000 + r for r in scored[lv]["rooms"]]
                    into["seen"] += scored[lv]["seen"]
                    into["recency"] += scored[lv]["recency"]
        paired = paired_readers(merged_a, merged_b)
        label = names[0]
        pooled[label] = {
            "runs": [n for n, _, _ in pairs],
            **{lv: paired[lv] for lv in ("color", "shape", "overall") if lv in paired},
        }
    return pooled


def summary(row: dict) -> str:
    """One line of a comparison's differences: level, subset, points and interval."""
    cells = []
    for lv in ("color", "shape", "overall"):
        for sub in ("seen", "5+"):
            d = row.get(lv, {}).get(sub)
            if d and d.get("diff") is not None:
                lo, hi = d["ci95"]
                cells.append(f"{lv} {sub} {100 * d['diff']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]")
    return "; ".join(cells)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cache", default="runs/cache", help="the runs' --episode-cache")
    p.add_argument("--runs", default="runs/simcore_memory", help="folder of the run folders with their weights")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    results = {q.parent.name: json.loads(q.read_text()) for q in sorted(HERE.glob("*/result.json"))}
    controls = {control_key(r): n for n, r in results.items() if r["config"]["objective"] == "frozen"}
    out: dict = {}
    for name, result in results.items():
        control = controls.get(control_key(result))
        if control is None or control == name:
            continue
        try:
            a, b = scored_of(name, Path(args.runs), args.cache), scored_of(control, Path(args.runs), args.cache)
        except (FileNotFoundError, ValueError) as e:
            print(f"{name}: skipped ({e})", file=sys.stderr)
            continue
        paired = paired_readers(a, b)
        out[name] = {"control": control, **{lv: paired[lv] for lv in ("color", "shape", "overall") if lv in paired}}
    pooled = pool_seeds(results, controls, Path(args.runs), args.cache)
    (HERE / "paired.json").write_text(json.dumps(out | ({"pooled": pooled} if pooled else {}), indent=1) + "\n")
    for name, row in out.items():
        print(f"{name} - {row['control']}: {summary(row)}")
    for name, row in pooled.items():
        print(f"pooled {name} ({', '.join(row['runs'])}): {summary(row)}")


if __name__ == "__main__":
    main()

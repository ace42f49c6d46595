"""Refit the served probes' calibration on an audit's held-out rooms, masked to each level's answers.

    nice -n 10 python -m app.recalibrate --checkpoint checkpoints/simcore_cpu_distinct \\
        --logits runs/audit/simcore.npz [--write]

Why (issue 33; docs/results/audit): one temperature per level over the whole answer vocabulary leaves the post-hoc
probes' count questions at an ECE of about 0.2: their top answer is right a quarter of the time whatever it says,
and no temperature over 66 answers makes every confidence read 25%.  Restricting each question's softmax to the
answers a question of its level can have in these rooms (0 to 3 for a count, yes or no, the room's ten colours or
shapes: :meth:`app.agent.InspectedAgent.level_answers`) and fitting the level's temperature on that softmax by NLL
can (a large T then spreads the 4 counts evenly).  It is still a map from the probe's own input (the question
gives the level), it moves no top answer within the level's answers, and it only ever replaces an impossible top
answer (a colour for a count question, always wrong) by a possible one.

Method: from every logit an audit kept (``python -m app.audit --save-logits``), per probe and level, a 2-fold
cross-fit measures the method on held-out questions -- each question scored at the temperature fitted on the other
half of its level's rooms (alternate rooms) -- and the temperatures served are then fitted on all of them.  The
audit is rescored as served after the refit: its calibration is the cross-fit's (every question held out), its
answers, accuracy by recency and confident wrong answers those of the new served probabilities, each failure's
question and step read again by replaying its episode as a session does (and checked against the kept logits).
``--write`` writes the temperatures (``"answer_mask": "level"``) beside each probe and the rescored audit beside
the checkpoint; without it the tool only prints the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.probing.served import fit_level_temperature, served_probabilities
from agents.probing.temperature import Temperatures, write_online_temperature, write_posthoc_temperature
from app.accuracy import AUDIT_FILE, POSTHOC_DIR, read_audit
from app.agent import InspectedAgent, ProbeKind, checkpoint_agent
from app.audit import AuditConfig, Moment, play_moment, report, score
from app.sessions.stepping import EpisodeStepper

FOLDS = 2
METHOD = (
    "temperature scaling per question level over the level's own answers (issue 33): each level's softmax runs over "
    "the answers a question of that level can have in the agent's rooms, its T > 0 minimising the NLL on the audit's "
    "held-out rooms of the level; questions of no template keep the pooled T over every answer"
)


def fit_level(agent: InspectedAgent, logits: torch.Tensor, truth: torch.Tensor, level: str) -> float:
    """The level's temperature over its own answers (:func:`agents.probing.served.fit_level_temperature`, which
    ``agents.probe calibrate --answer-mask`` fits with too)."""
    return fit_level_temperature(logits, truth, level, agent.answer_sets)


def refit(
    agent: InspectedAgent, probe: ProbeKind, logits: torch.Tensor, truth: torch.Tensor, levels: np.ndarray
) -> tuple[Temperatures, torch.Tensor, dict[str, list[float]]]:
    """The probe's new temperatures (fitted on every question), each question's cross-fitted probabilities ``[N,
    answers]`` (fitted without it), and each level's fold temperatures."""
    held_out = torch.zeros_like(logits)
    own, folds = {}, {}
    for level in dict.fromkeys(levels.tolist()):
        rows = torch.from_numpy(np.flatnonzero(levels == level))
        fold = torch.arange(len(rows)) % FOLDS
        folds[level] = []
        for f in range(FOLDS):
            t = fit_level(agent, logits[rows[fold != f]], truth[rows[fold != f]], level)
            test = rows[fold == f]
            scored_at = Temperatures(t, {}, answer_mask=True)  # the fold's T, as served
            held_out[test] = served_probabilities(logits[test], [level] * len(test), scored_at, agent.answer_sets)
            folds[level].append(round(t, 4))
        own[level] = fit_level(agent, logits[rows], truth[rows], level)
    old = agent.temperatures_for(probe)
    return Temperatures(old.default, own, answer_mask=True), held_out, folds


def _moments(npz: Any, agent: InspectedAgent) -> list[Moment]:
    data = {k: npz[k] for k in npz.files}  # an NpzFile reads (and decompresses) an array at every access
    names = [str(a) for a in data["answers"]]
    if names != list(agent.vocab.answers):
        raise ValueError("the kept logits are of another vocabulary than this agent's")
    steps = data["steps"] if "steps" in data else np.full(len(data["levels"]), -1)
    questions = data["questions"] if "questions" in data else np.full(len(data["levels"]), "")
    return [
        Moment(int(seed), str(level), int(step), str(q), int(truth), int(recency),
               {k: data[f"logits_{k}"][i] for k in agent.probe_kinds})
        for i, (seed, level, step, q, truth, recency) in enumerate(
            zip(data["seeds"], data["levels"], steps, questions, data["truth"], data["recency"], strict=True))
    ]  # fmt: skip


def replayer(agent: InspectedAgent) -> tuple[Any, EpisodeStepper]:
    """A function that replays a moment's episode as a session does (its question and step read again) and checks
    that the probes' logits there are the kept ones; and the stepper to close."""
    stepper = EpisodeStepper(agent, track_visibility=True)

    def look_up(m: Moment) -> Moment:
        again = play_moment(agent, stepper, m.seed, m.level)
        for k in agent.probe_kinds:
            gap = float(np.abs(again.logits[k] - m.logits[k]).max())
            if gap > 1e-3:
                raise RuntimeError(f"room {m.seed} ({m.level}) replays with other {k} logits (off by {gap:.2g})")
        if (again.truth, again.recency) != (m.truth, m.recency):
            raise RuntimeError(f"room {m.seed} ({m.level}) replays with another truth or recency")
        return again

    return look_up, stepper


def recalibrate(checkpoint: str | Path, logits_path: str | Path, write: bool = False) -> dict[str, Any]:
    """Refit every probe's temperatures on the kept logits, cross-fitted; with ``write``, write them and the
    rescored audit (module docstring).  Returns the rescored audit."""
    agent = checkpoint_agent(checkpoint)
    folder = agent.folder
    assert folder is not None
    previous = read_audit(folder)
    with np.load(logits_path) as data:
        moments = _moments(data, agent)
    levels = np.asarray([m.level for m in moments])
    truth = torch.tensor([m.truth for m in moments])
    per_level = {lv: int((levels == lv).sum()) for lv in dict.fromkeys(levels.tolist())}
    cfg = AuditConfig(**{**(previous or {}).get("config", {}), "levels": tuple(per_level)})
    held_out, folds, fitted = {}, {}, {}
    for probe in agent.probe_kinds:
        logits = torch.from_numpy(np.stack([m.logits[probe] for m in moments])).double()
        fitted[probe], held_out[probe], folds[probe] = refit(agent, probe, logits, truth, levels)
    before = {k: agent.temperatures_for(k) for k in agent.probe_kinds}
    # Served from here on with the new temperatures: the rescored audit describes what the page then shows.
    agent.temperatures, agent.posthoc_temperatures = fitted["online"], fitted.get("posthoc", Temperatures())
    look_up, stepper = replayer(agent)
    try:
        rescored = report(agent, moments, cfg, seconds=(previous or {}).get("seconds"), commit=(previous or {}).get(
            "commit"))  # fmt: skip
        for probe in agent.probe_kinds:
            rescored["probes"][probe] = score(agent, moments, probe, cfg, held_out=held_out[probe], look_up=look_up)
            rescored["probes"][probe]["previous"] = (previous or {}).get("probes", {}).get(probe)
            rescored["probes"][probe]["fold_temperatures"] = folds[probe]
            rescored["probes"][probe]["previous_temperatures"] = before[probe].to_json()
    finally:
        stepper.close()
    protocol = (
        f"{FOLDS}-fold cross-fit on app.audit's held-out rooms ({min(per_level.values())} per level): each question "
        "scored at its level's temperature fitted on the other rooms of its level"
    )
    rescored["recalibration"] = {"method": METHOD, "check": protocol, "logits": str(logits_path)}
    if write:
        for probe in agent.probe_kinds:
            details = calibration_details(rescored["probes"][probe], fitted[probe], protocol, per_level)
            if probe == "online":
                write_online_temperature(folder, fitted[probe], details)
            else:
                write_posthoc_temperature(folder / POSTHOC_DIR, fitted[probe], details)
        (folder / AUDIT_FILE).write_text(json.dumps(rescored, indent=1) + "\n")
    return rescored


def calibration_details(scored: dict[str, Any], t: Temperatures, protocol: str, per_level: dict[str, int]) -> dict:
    """What is written beside the probe with its temperatures: the method, and the cross-fit as its check."""
    check = {lv: scored[lv]["calibration"] for lv in (*per_level, "overall") if lv in scored}
    return {
        "method": METHOD,
        **t.to_json(),
        "fit": {"source": "app.audit's kept logits", "episodes_per_level": per_level},
        "check": {"protocol": protocol, "episodes_per_level": min(per_level.values()), **check},
    }


def format_table(rescored: dict[str, Any]) -> str:
    lines = []
    for probe, r in rescored["probes"].items():
        lines.append(f"== {rescored['agent']} {probe}")
        lines.append(f"{'level':<18} {'n':>6} {'T':>8} {'ECE T=1':>8} {'served':>8} {'masked T':>8}")
        for lv, entry in r.items():
            if not isinstance(entry, dict) or "calibration" not in entry:
                continue
            c = entry["calibration"]
            old = ((r.get("previous") or {}).get(lv) or {}).get("calibration", {}).get("after", {}).get("ece")
            t = c["temperature"] if c["temperature"] is not None else "-"
            lines.append(f"{lv:<18} {entry['n']:>6} {t:>8} {c['before']['ece']:>8} {old!s:>8} {c['after']['ece']:>8}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="python -m app.recalibrate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", required=True, help="checkpoint folder whose audit kept the logits")
    parser.add_argument("--logits", required=True, type=Path, help="the .npz of python -m app.audit --save-logits")
    parser.add_argument("--write", action="store_true", help="write the temperatures and the rescored audit")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rescored = recalibrate(args.checkpoint, args.logits, args.write)
    print(format_table(rescored), file=sys.stdout)
    return rescored


if __name__ == "__main__":
    main()

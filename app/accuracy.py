"""How good a served probe is, read from the files its evaluation wrote (never typed in).

The page shows these figures beside the answer bars, so that 13% for "white" is read against what the probe
achieves on held-out rooms and what a guess from the question alone achieves:

* the online probe (trained beside the agent): ``<checkpoint>/eval.json``, the JSON that
  ``python -m agents.evaluate --checkpoint C --json`` prints (``agents.export --eval`` copies it there);
  per level and ``overall``, the top-1 accuracy at the episode's end on held-out rooms (an ``eval.json`` that
  records ``"probe": "posthoc"`` scored the other probe, and is not read as the online probe's);
* a post-hoc probe (``python -m agents.probe run --checkpoint C --out C/posthoc``): ``<checkpoint>/posthoc/eval.json``
  where ``agents.evaluate --probe posthoc`` scored it (``agents.export --eval`` puts it there), so that both probes'
  figures come from the same protocol; else its own report in ``<checkpoint>/posthoc/config.json`` (``result``).

"Guessing from the question alone" is :func:`env.questions.question_only_ceiling` for the agent's rooms (the
best any answer chosen from the question's words can do under the episode sampler's balanced answers); a
post-hoc report records the same ceiling per level, and that figure is used where it is there.  Where a file
is absent the accuracy is None and the page says "not measured".

Calibration (issue 33): per level and ``overall``, the expected calibration error and the reliability bins of the
probe's top-1 probability, ``{"temperature", "before": {"ece", "reliability", "n"}, "after": {...}}``, before and
after dividing its logits by its temperature (:mod:`agents.probing.temperature`).  They come from the evaluation
where it was run at the probe's current temperature (``agents.evaluate --json`` reports them per level), else from
the held-out check rooms of ``agents.probe calibrate`` (``calibration.json``'s or ``posthoc/config.json``'s
``"calibration"``); None where neither has them.

The audit (issue 33, :mod:`app.audit`: ``<checkpoint>/audit.json``) measures the served probabilities themselves on
held-out rooms played as a session plays them; where it was run at the probe's current temperatures its calibration
is the one shown (it has the most questions: 1,000 or more per level), and it gives the accuracy by recency bin
(``by_recency``: the steps since the question's objects were last in view) and the confident wrong answers the
page's gallery of failures opens (:func:`failures`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from agents.probing.saved_probe import POSTHOC_DIR
from agents.probing.saved_probe import PROBE_CONFIG as POSTHOC_CONFIG
from agents.probing.saved_probe import PROBE_EVAL as POSTHOC_EVAL
from agents.probing.temperature import ONLINE_CALIBRATION, Temperatures
from env.questions.balance import question_only_ceiling
from env.questions.config import QuestionConfig
from env.questions.templates import LEVELS

AUDIT_FILE = "audit.json"
"""The served probes' audit beside a checkpoint (:mod:`app.audit`)."""
AUDIT_FORMAT = "probing-emergent-semantics/audit/1"
EVAL_FILE = "eval.json"
"""The online probe's evaluation beside a checkpoint (:mod:`agents.probing.evaluate`'s ``--json`` output)."""
# POSTHOC_DIR / POSTHOC_CONFIG: a post-hoc probe saved beside a checkpoint (agents.probing.saved_probe); the web
# app, agents.export --probe and agents.evaluate --probe posthoc use the same folder.


@dataclass(frozen=True)
class Accuracy:
    """A probe's measured top-1 accuracy per level and ``overall``, and the question-only guess beside it."""

    probe: dict[str, float] | None
    """Level (and ``overall``) -> accuracy on held-out rooms; None when no evaluation file is there."""
    question_only: dict[str, float]
    """Level (and ``overall``) -> the accuracy of the best guess from the question alone."""
    n: dict[str, int]
    """Level -> held-out questions the accuracy was measured on (empty when not measured)."""
    source: str | None
    """What measured it, for people: the file's name and the protocol (never a path on the server's disk)."""
    calibration: dict[str, dict[str, Any]] | None = None
    """Level (and ``overall``) -> ``{"temperature", "before", "after"}``, each ``{"ece", "reliability", "n"}``;
    None when nothing measured it."""
    calibration_source: str | None = None
    """What measured the calibration, for people (a file's name and the protocol)."""
    by_recency: dict[str, dict[str, Any]] | None = None
    """Level (and ``overall``) -> recency bin -> ``{"accuracy", "ci95", "n"}``; None where nothing measured it."""
    by_recency_source: str | None = None

    def describe(self) -> dict[str, Any]:
        return {
            "by_recency": self.by_recency,
            "by_recency_source": self.by_recency_source,
            "probe_accuracy": self.probe,
            "question_only": self.question_only,
            "n": self.n,
            "source": self.source,
            "calibration": self.calibration,
            "calibration_source": self.calibration_source,
        }


def question_only(qcfg: QuestionConfig, weights: dict[str, int] | None = None) -> dict[str, float]:
    """The question-only ceiling of every level in rooms of ``qcfg``, and ``overall`` weighted by ``weights``."""
    out = {level: round(question_only_ceiling(level, "all", qcfg), 4) for level in LEVELS}
    w = {lv: n for lv, n in (weights or {}).items() if lv in out and n} or dict.fromkeys(LEVELS, 1)
    out["overall"] = round(sum(out[lv] * n for lv, n in w.items()) / sum(w.values()), 4)
    return out


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _levels(report: dict[str, Any], field: str = "accuracy") -> dict[str, float]:
    """``{level: report[level][field]}`` for every level (and overall) the report measured."""
    out = {}
    for key in (*LEVELS, "overall"):
        entry = report.get(key)
        if isinstance(entry, dict) and isinstance(entry.get(field), int | float):
            out[key] = float(entry[field])
    return out


def _counts(report: dict[str, Any]) -> dict[str, int]:
    return {k: int(v["n"]) for k, v in report.items() if k in (*LEVELS, "overall") and isinstance(v, dict) and "n" in v}


def _calibrated_levels(report: dict[str, Any], nested: bool = True) -> dict[str, dict[str, Any]]:
    """``{level: report[level]["calibration"]}`` (``report[level]`` itself unless ``nested``) for each level (and
    overall) that has before and after figures."""
    out = {}
    for key in (*LEVELS, "overall"):
        entry = report.get(key)
        c = (entry.get("calibration") if nested else entry) if isinstance(entry, dict) else None
        if isinstance(c, dict) and isinstance(c.get("before"), dict) and isinstance(c.get("after"), dict):
            out[key] = {"temperature": c.get("temperature"), "before": c["before"], "after": c["after"]}
    return out


def _same_temperatures(report: dict[str, Any], temperatures: Temperatures) -> bool:
    """Whether ``report`` (an evaluation) was measured at the probe's current temperatures (else it describes the
    probe as it answered before a calibration)."""
    recorded = {"temperature": report.get("temperature", 1.0), "temperatures": report.get("temperatures", {})}
    if "answer_mask" in report:
        recorded["answer_mask"] = report["answer_mask"]
    return recorded == temperatures.to_json()


def _calibration(
    evaluation: dict[str, Any] | None,
    label: str,
    fitted: dict[str, Any] | None,
    fitted_label: str,
    temperatures: Temperatures,
) -> tuple[dict[str, dict[str, Any]] | None, str | None]:
    """The calibration figures (module docstring): the evaluation's at the probe's temperatures, else the fit's
    check."""
    if evaluation and _same_temperatures(evaluation, temperatures) and (levels := _calibrated_levels(evaluation)):
        return levels, f"{label}: held-out rooms per level, at the probe's temperatures)"
    check = fitted.get("check") if isinstance(fitted, dict) else None
    if isinstance(check, dict) and (levels := _calibrated_levels(check, nested=False)):
        rooms = check.get("episodes_per_level", "?")
        how = check.get("protocol") or f"agents.probe calibrate: {rooms} check rooms per level"
        return levels, f"{fitted_label} ({how})"
    return None, None


def read_audit(checkpoint_folder: str | Path | None) -> dict[str, Any] | None:
    """The checkpoint's :data:`AUDIT_FILE` (``python -m app.audit``), or None where there is none (or not one)."""
    data = None if checkpoint_folder is None else _read_json(Path(checkpoint_folder) / AUDIT_FILE)
    if not data or data.get("format") != AUDIT_FORMAT or not isinstance(data.get("probes"), dict):
        return None
    return data


def _audited(audit: dict[str, Any] | None, probe: str) -> dict[str, Any] | None:
    entry = None if audit is None else audit["probes"].get(probe)
    return entry if isinstance(entry, dict) else None


def _audit_label(audit: dict[str, Any]) -> str:
    rooms = min((n for n in audit.get("episodes_per_level", {}).values()), default=0)
    return f"{AUDIT_FILE} (app.audit: {rooms} held-out rooms per level, played as a session plays them"


def _with_audit(figures: Accuracy, audit: dict[str, Any] | None, probe: str, temperatures: Temperatures) -> Accuracy:
    """``figures`` with the audit's calibration (where it was run at the probe's temperatures) and recency split."""
    entry = _audited(audit, probe)
    if entry is None or audit is None:
        return figures
    label = _audit_label(audit)
    recency = {k: v["by_recency"] for k, v in entry.items() if k in (*LEVELS, "overall") and "by_recency" in v}
    figures = replace(figures, by_recency=recency or None, by_recency_source=f"{label})" if recency else None)
    if _same_temperatures(entry, temperatures) and (levels := _calibrated_levels(entry)):
        refit = audit.get("recalibration")
        how = f"; {refit['check']}" if isinstance(refit, dict) and refit.get("check") else ", as served"
        return replace(figures, calibration=levels, calibration_source=f"{label}{how})")
    return figures


def failures(checkpoint_folder: str | Path | None, probe: str) -> tuple[list[dict[str, Any]], str | None] | None:
    """The audit's confident wrong answers of ``probe`` (most confident first) and what measured them; None where
    the checkpoint has no audit of that probe."""
    audit = read_audit(checkpoint_folder)
    entry = _audited(audit, probe)
    if entry is None or audit is None or not isinstance(entry.get("failures"), list):
        return None
    return entry["failures"], f"{_audit_label(audit)}, as served)"


def _evaluated(report: dict[str, Any], qcfg: QuestionConfig, label: str) -> Accuracy:
    """A probe's figures from ``agents.evaluate --json``'s ``report`` (``label``: the file and the command)."""
    n = _counts(report)
    episodes = max((v for k, v in n.items() if k != "overall"), default=0)
    source = (
        f"{label}: {episodes} held-out rooms per level, answered at the episode's end, "
        f"{report.get('policy', 'sampled')} policy, seed {report.get('seed', '?')})"
    )
    return Accuracy(_levels(report), question_only(qcfg, n), n, source)


def online_accuracy(
    folder: str | Path | None, qcfg: QuestionConfig, temperatures: Temperatures | None = None
) -> Accuracy:
    """The online probe's figures from ``folder/eval.json`` (and its calibration, ``folder/calibration.json``);
    ``probe`` None when the folder has none."""
    report = None if folder is None else _read_json(Path(folder) / EVAL_FILE)
    if report and report.get("probe", "online") != "online":
        report = None  # ``agents.evaluate --probe posthoc`` wrote it: another probe's figures, not the online one's
    fitted = None if folder is None else _read_json(Path(folder) / ONLINE_CALIBRATION)
    label = f"{EVAL_FILE} (agents.evaluate"
    calibration, calibration_source = _calibration(
        report, label, (fitted or {}).get("calibration"), ONLINE_CALIBRATION, temperatures or Temperatures()
    )
    audit = read_audit(folder)
    t = temperatures or Temperatures()
    if not (report and _levels(report)):
        return _with_audit(
            Accuracy(None, question_only(qcfg), {}, None, calibration, calibration_source), audit, "online", t
        )
    figures = replace(_evaluated(report, qcfg, label), calibration=calibration, calibration_source=calibration_source)
    return _with_audit(figures, audit, "online", t)


def posthoc_accuracy(folder: str | Path, qcfg: QuestionConfig, temperatures: Temperatures | None = None) -> Accuracy:
    """A saved post-hoc probe's figures (with the audit of the checkpoint it sits in, where there is one)."""
    audit = read_audit(Path(folder).parent)
    return _with_audit(_posthoc_accuracy(folder, qcfg, temperatures), audit, "posthoc", temperatures or Temperatures())


def _posthoc_accuracy(folder: str | Path, qcfg: QuestionConfig, temperatures: Temperatures | None = None) -> Accuracy:
    """A saved post-hoc probe's figures: ``agents.evaluate --probe posthoc``'s ``eval.json`` beside it where there,
    else its ``config.json`` report (its own ceilings where recorded); its calibration likewise, else the fit's."""
    evaluation = _read_json(Path(folder) / POSTHOC_EVAL)
    config = _read_json(Path(folder) / POSTHOC_CONFIG) or {}
    eval_label = f"{POSTHOC_DIR}/{POSTHOC_EVAL} (agents.evaluate --probe posthoc"
    scored = evaluation if evaluation and evaluation.get("probe") == "posthoc" else None
    calibrated = _calibration(
        scored, eval_label, config.get("calibration"), f"{POSTHOC_DIR}/{POSTHOC_CONFIG}", temperatures or Temperatures()
    )
    if scored and _levels(scored):
        figures = _evaluated(scored, qcfg, eval_label)
        return replace(figures, calibration=calibrated[0], calibration_source=calibrated[1])
    report = config.get("result") if isinstance(config.get("result"), dict) else {}
    measured = _levels(report)
    n = _counts(report)
    ceilings = {**question_only(qcfg, n), **_levels(report, "ceiling")}
    if not measured:
        return Accuracy(None, ceilings, {}, None, *calibrated)
    test_rooms = report.get("test_episodes", "?")
    source = f"{POSTHOC_DIR}/{POSTHOC_CONFIG} (agents.probe: trained post hoc, scored on {test_rooms} test rooms)"
    return Accuracy(measured, ceilings, n, source, *calibrated)

"""app.accuracy: each probe's figures come from its own evaluation file, never from the other probe's."""

from __future__ import annotations

import json
from pathlib import Path

from app.accuracy import online_accuracy, posthoc_accuracy
from env.config import preset
from env.questions.config import QuestionConfig

QCFG = QuestionConfig.for_env(preset("distinct_small"))


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))


def test_the_online_probe_never_shows_a_posthoc_evaluation(tmp_path: Path) -> None:
    _write(tmp_path / "eval.json", {"probe": "posthoc", "seed": 1, "color": {"accuracy": 0.7, "n": 9}})
    assert online_accuracy(tmp_path, QCFG).probe is None  # the page says "not measured"
    _write(tmp_path / "eval.json", {"seed": 1, "color": {"accuracy": 0.2, "n": 9}})  # older files: no "probe"
    older = online_accuracy(tmp_path, QCFG)
    assert older.probe == {"color": 0.2} and older.source.startswith("eval.json")


def test_a_posthoc_probe_shows_its_evaluation_else_its_own_report(tmp_path: Path) -> None:
    _write(tmp_path / "posthoc" / "config.json", {"result": {"color": {"accuracy": 0.4, "n": 30, "ceiling": 0.1}}})
    report = posthoc_accuracy(tmp_path / "posthoc", QCFG)
    assert report.probe == {"color": 0.4} and report.question_only["color"] == 0.1
    assert report.source.startswith("posthoc/config.json")
    _write(tmp_path / "posthoc" / "eval.json", {"probe": "posthoc", "seed": 1, "color": {"accuracy": 0.3, "n": 9}})
    scored = posthoc_accuracy(tmp_path / "posthoc", QCFG)
    assert scored.probe == {"color": 0.3} and scored.n == {"color": 9}
    assert scored.source.startswith("posthoc/eval.json (agents.evaluate --probe posthoc: 9 held-out rooms")
    _write(tmp_path / "posthoc" / "eval.json", {"probe": "online", "color": {"accuracy": 0.9, "n": 9}})
    assert posthoc_accuracy(tmp_path / "posthoc", QCFG).probe == {"color": 0.4}  # the online one's: not read


def _figures(ece: float, n: int = 9) -> dict:
    return {"ece": ece, "reliability": [{"confidence": 0.5, "accuracy": 0.5 - ece, "n": n}], "n": n}


def _calibrated(t: float, before: float, after: float) -> dict:
    return {"temperature": t, "before": _figures(before), "after": _figures(after)}


def test_calibration_comes_from_the_evaluation_at_the_probes_temperature_else_the_fits_check(tmp_path: Path) -> None:
    from agents.probing.saved_probe import save_probe
    from agents.probing.temperature import Temperatures, write_online_temperature, write_posthoc_temperature

    stale = {"seed": 0, "color": {"accuracy": 0.2, "n": 9, "calibration": _calibrated(1.0, 0.3, 0.3)}}
    _write(tmp_path / "eval.json", stale)
    assert online_accuracy(tmp_path, QCFG).calibration == {"color": _calibrated(1.0, 0.3, 0.3)}
    assert online_accuracy(tmp_path, QCFG, Temperatures(2.0)).calibration is None  # measured at another T
    check = {"episodes_per_level": 9, "color": _calibrated(2.0, 0.3, 0.04), "overall": _calibrated(2.0, 0.3, 0.03)}
    write_online_temperature(tmp_path, 2.0, {"check": check})
    fitted = online_accuracy(tmp_path, QCFG, Temperatures(2.0))
    assert fitted.calibration["color"]["after"]["ece"] == 0.04 and fitted.calibration["overall"]["before"]["ece"] == 0.3
    assert fitted.calibration_source.startswith("calibration.json (agents.probe calibrate: 9 check rooms")
    assert fitted.probe == {"color": 0.2}  # the accuracy still comes from eval.json: T moves no top answer
    at_two = {**stale, "temperature": 2.0, "color": {**stale["color"], "calibration": _calibrated(2.0, 0.3, 0.05)}}
    _write(tmp_path / "eval.json", at_two)
    scored = online_accuracy(tmp_path, QCFG, Temperatures(2.0))
    assert scored.calibration["color"]["after"]["ece"] == 0.05 and scored.calibration_source.startswith("eval.json")
    assert scored.describe()["calibration"] == scored.calibration

    from agents.probe import ProbeConfig, QAProbe

    folder = save_probe(tmp_path / "posthoc", QAProbe(ProbeConfig(decoder_hidden=8)), {"color": {"accuracy": 0.4}})
    assert posthoc_accuracy(folder, QCFG).calibration is None  # not calibrated, not evaluated
    write_posthoc_temperature(folder, 3.0, {"check": check | {"color": _calibrated(3.0, 0.5, 0.02)}})
    report = posthoc_accuracy(folder, QCFG, Temperatures(3.0))
    assert report.calibration["color"]["after"]["ece"] == 0.02 and report.probe == {"color": 0.4}
    assert report.calibration_source.startswith("posthoc/config.json (agents.probe calibrate")

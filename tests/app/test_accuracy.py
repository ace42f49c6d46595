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

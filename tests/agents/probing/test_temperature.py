"""agents.probing.temperature: the temperature fit, and where each probe keeps its temperature."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from agents.checkpoint import CheckpointError
from agents.probe import ProbeConfig, QAProbe
from agents.probing.saved_probe import save_probe
from agents.probing.temperature import (
    ONLINE_CALIBRATION,
    Temperatures,
    before_after,
    confidence,
    fit_temperature,
    fit_temperatures,
    online_temperature,
    online_temperatures,
    posthoc_temperature,
    posthoc_temperatures,
    temperature_nll,
    write_online_temperature,
    write_posthoc_temperature,
)


def overconfident(n: int = 4000, vocab: int = 6, sharpen: float = 3.0, seed: int = 0):
    """Answers drawn from softmax(z), and a probe that states softmax(sharpen * z): right as often, surer."""
    gen = torch.Generator().manual_seed(seed)
    z = torch.randn(n, vocab, generator=gen) * 1.5
    answers = torch.multinomial(z.softmax(-1), 1, generator=gen).squeeze(1)
    return sharpen * z, answers


def test_the_fit_undoes_an_over_confident_probe_and_lowers_its_ece() -> None:
    logits, answers = overconfident(sharpen=3.0)
    t = fit_temperature(logits, answers)
    assert t == pytest.approx(3.0, rel=0.1)  # the answers were drawn at temperature 3 of these logits
    figures = before_after(logits, answers, t)
    assert figures["before"]["ece"] > 0.15 and figures["after"]["ece"] < 0.03
    assert figures["before"]["n"] == figures["after"]["n"] == len(answers)
    assert {"confidence", "accuracy", "n"} == set(figures["after"]["reliability"][0])
    # the top-1 answers do not move: the bins hold the same questions, only their stated confidence changes
    assert sum(b["n"] for b in figures["after"]["reliability"]) == len(answers)


def test_the_fit_is_the_minimum_of_the_nll() -> None:
    logits, answers = overconfident(n=500, sharpen=0.5, seed=1)  # an under-confident probe: T < 1
    t = fit_temperature(logits, answers)
    assert t < 1
    grid = [math.exp(x / 50) for x in range(-150, 150)]
    best = min(grid, key=lambda g: temperature_nll(logits, answers, g))
    assert temperature_nll(logits, answers, t) <= temperature_nll(logits, answers, best) + 1e-9
    assert confidence(logits, t).max() <= 1 and confidence(logits).shape == (500,)


def test_bad_fits_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="no question pair"):
        fit_temperature(torch.zeros(0, 3), torch.zeros(0, dtype=torch.long))
    with pytest.raises(ValueError, match=r"logits \[N, V\]"):
        fit_temperature(torch.zeros(4), torch.zeros(4, dtype=torch.long))


def test_a_probe_folder_without_a_temperature_loads_at_one(tmp_path: Path) -> None:
    folder = save_probe(tmp_path / "posthoc", QAProbe(ProbeConfig(decoder_hidden=8)), {"overall": {}})
    assert "temperature" not in json.loads((folder / "config.json").read_text())
    assert posthoc_temperature(folder) == 1.0
    write_posthoc_temperature(folder, 1.7, {"fit": {"n": 10}})
    config = json.loads((folder / "config.json").read_text())
    assert posthoc_temperature(folder) == 1.7 and config["calibration"] == {"fit": {"n": 10}}
    assert config["result"] == {"overall": {}}  # the rest of the file is kept
    save_probe(folder, QAProbe(ProbeConfig(decoder_hidden=8)), {})  # a new probe: its temperature is not fitted yet
    assert posthoc_temperature(folder) == 1.0
    config["temperature"] = -1
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="finite number > 0"):
        posthoc_temperature(folder)


def test_the_online_probes_temperature_is_a_file_beside_the_checkpoint(tmp_path: Path) -> None:
    assert online_temperature(tmp_path) == 1.0  # checkpoints written before calibration
    write_online_temperature(tmp_path, 2.5, {"fit": {}})
    assert online_temperature(tmp_path) == 2.5
    (tmp_path / ONLINE_CALIBRATION).write_text('{"temperature": 2}')
    with pytest.raises(CheckpointError, match="not a probe calibration"):
        online_temperature(tmp_path)
    (tmp_path / ONLINE_CALIBRATION).write_text("{")
    with pytest.raises(CheckpointError, match="unreadable"):
        online_temperature(tmp_path)
    with pytest.raises(CheckpointError, match="finite number > 0"):
        write_online_temperature(tmp_path, float("nan"), {})


def test_one_temperature_per_level_calibrates_what_a_pooled_one_cannot() -> None:
    """A probe surer than it should be on one level (x3) and calibrated on another: the pooled T lands between
    and leaves both off; each level's own T calibrates both."""
    sure, calibrated = overconfident(sharpen=3.0, seed=2), overconfident(sharpen=1.0, seed=3)
    t = fit_temperatures({"color": sure, "existence_shape": calibrated})
    assert t.of("color") == pytest.approx(3.0, rel=0.1) and t.of("existence_shape") == pytest.approx(1.0, rel=0.1)
    assert 1.1 < t.default < 2.9 and t.of(None) == t.default and t.of("shape") == t.default
    for level, (logits, answers) in (("color", sure), ("existence_shape", calibrated)):
        pooled = before_after(logits, answers, t.default)["after"]["ece"]
        assert before_after(logits, answers, t.of(level))["after"]["ece"] < min(0.03, pooled)
    few = fit_temperatures({"color": (sure[0][:10], sure[1][:10]), "shape": calibrated})
    assert set(few.levels) == {"shape"}  # 10 pairs are too few for a level's own: it keeps the pooled T
    rows = torch.tensor([t.of("color")] * len(sure[1]))
    assert before_after(*sure, rows)["after"] == before_after(*sure, t.of("color"))["after"]
    assert before_after(*sure, rows)["temperature"] is None


def test_per_level_temperatures_round_trip_and_are_checked(tmp_path: Path) -> None:
    folder = save_probe(tmp_path / "posthoc", QAProbe(ProbeConfig(decoder_hidden=8)), {})
    write_posthoc_temperature(folder, Temperatures(2.0, {"color": 3.0}), {})
    assert posthoc_temperatures(folder) == Temperatures(2.0, {"color": 3.0}) and posthoc_temperature(folder) == 2.0
    write_online_temperature(tmp_path, Temperatures(1.2, {"shape": 0.9}), {})
    assert online_temperatures(tmp_path).of("shape") == 0.9 and online_temperatures(tmp_path).of("color") == 1.2
    with pytest.raises(CheckpointError, match="question levels"):
        write_online_temperature(tmp_path, Temperatures(1.0, {"colour": 2.0}), {})
    assert Temperatures().to_json() == {"temperature": 1.0, "temperatures": {}}


def test_a_level_mask_round_trips_and_is_dropped_by_temperatures_without_one(tmp_path: Path) -> None:
    """``"answer_mask": "level"`` (issue 33: each level's softmax over its own answers) is kept beside the
    temperatures it was fitted with, and only with them: new temperatures without a mask remove it."""
    folder = save_probe(tmp_path / "posthoc", QAProbe(ProbeConfig(decoder_hidden=8)), {})
    masked = Temperatures(2.0, {"count_shape": 250.0}, answer_mask=True)
    write_posthoc_temperature(folder, masked, {})
    assert posthoc_temperatures(folder) == masked
    assert masked.to_json() == {"temperature": 2.0, "temperatures": {"count_shape": 250.0}, "answer_mask": "level"}
    write_posthoc_temperature(folder, Temperatures(2.0, {"count_shape": 5.0}), {})
    assert not posthoc_temperatures(folder).answer_mask
    write_online_temperature(tmp_path, masked, {})
    assert online_temperatures(tmp_path).answer_mask
    data = json.loads((tmp_path / ONLINE_CALIBRATION).read_text())
    (tmp_path / ONLINE_CALIBRATION).write_text(json.dumps({**data, "answer_mask": "colour"}))
    with pytest.raises(CheckpointError, match="answer_mask must be 'level'"):
        online_temperatures(tmp_path)


def test_a_question_reads_as_its_templates_level() -> None:
    from agents.probing.temperature import question_level

    assert question_level("What is the color of the chair?") == "color"
    assert question_level("what is THE color of the chair") == "color"  # case and punctuation ignored
    assert question_level("what is the color of the") is None  # no template: the pooled temperature
    t = Temperatures(1.5, {"color": 4.0})
    assert t.of(question_level("What is the color of the chair?")) == 4.0 and t.of(question_level("hi")) == 1.5

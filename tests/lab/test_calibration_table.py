"""lab/experiments/calibration/table.py: each row says whether its temperatures are the ones now served."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.probing.temperature import Temperatures, write_online_temperature
from lab.experiments.calibration import table

LEVELS = ("color",)


def report(t: Temperatures) -> dict:
    figures = {"before": {"ece": 0.2, "n": 1000}, "after": {"ece": 0.04, "n": 1000}}
    probe = {**t.to_json(), "fit": {"n": 10, "nll_before": 1.0, "nll_after": 0.9, "before": figures["before"],
             "after": figures["after"]}, "check": {"episodes_per_level": 1000, "color": figures, "overall": figures,
             "pooled_t": {"color": figures["after"]}}}  # fmt: skip
    return {"config": {"levels": list(LEVELS)}, "probes": {"online": probe}, "seconds": 1.0}


@pytest.mark.parametrize(
    ("served", "verdict"),
    [
        (Temperatures(1.2, {"color": 1.5}), "| yes |"),
        (Temperatures(1.2, {"color": 9.0}, answer_mask=True), "superseded: refitted over each level's answers"),
        (Temperatures(1.3, {"color": 1.5}), "superseded: refitted since"),
        (None, "not in this checkout"),
    ],
)
def test_a_row_says_whether_its_temperatures_are_served(tmp_path: Path, monkeypatch, served, verdict) -> None:
    monkeypatch.setattr(table, "CHECKPOINTS", tmp_path)
    if served is not None:
        folder = tmp_path / "simcore_cpu_distinct"
        folder.mkdir()
        write_online_temperature(folder, served, {})
        assert json.loads((folder / "calibration.json").read_text())["temperature"] == served.default
    text = table.table({"simcore": report(Temperatures(1.2, {"color": 1.5}))})
    row = next(line for line in text.splitlines() if line.startswith("| simcore | online | 1.200"))
    assert verdict in row and "met (worst 0.040)" in row

"""agents.probing.calibrate (python -m agents.probe calibrate): fit, check and write each probe's temperature."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from agents.checkpoint import CheckpointError, load_checkpoint
from agents.probing import evaluate, posthoc
from agents.probing.calibrate import CALIBRATION_BLOCK, CHECK_BLOCK, CalibrateConfig, calibrate
from agents.probing.temperature import ONLINE_CALIBRATION, online_temperature, posthoc_temperature

pytestmark = pytest.mark.usefixtures("one_thread")
TINY = CalibrateConfig(episodes=3, check_episodes=2, levels=("color", "shape"), batch_size=3)


def test_calibrate_fits_checks_and_writes_both_probes_temperatures(run_dir: Path) -> None:
    folder = load_checkpoint(run_dir).folder
    report = calibrate(run_dir, TINY)
    assert set(report["probes"]) == {"online", "posthoc"}
    for r in report["probes"].values():
        assert r["fit"]["n"] == 6 and r["fit"]["blocks"] == [CALIBRATION_BLOCK, CALIBRATION_BLOCK + 1]
        assert r["fit"]["nll_after"] <= r["fit"]["nll_before"] + 1e-4  # the fit minimises the NLL of its pairs
        assert r["check"]["blocks"] == [CHECK_BLOCK, CHECK_BLOCK + 1]
        assert {"color", "shape", "overall"} <= set(r["check"]) and r["check"]["overall"]["after"]["n"] == 4
        assert r["temperatures"] == {}  # 3 pairs a level are too few for a level's own temperature
        assert r["check"]["color"]["temperature"] == r["temperature"] and "color" in r["check"]["pooled_t"]
        assert r["check"]["overall"]["temperature"] is None  # pooled over levels, each at its own T
    fitted = {name: r["temperature"] for name, r in report["probes"].items()}
    assert online_temperature(folder) == pytest.approx(fitted["online"], abs=1e-4)
    assert posthoc_temperature(folder / "posthoc") == pytest.approx(fitted["posthoc"], abs=1e-4)
    # agents.evaluate then reports each probe at its temperature, before and after, on its own rooms
    scored = evaluate.evaluate(run_dir, 2, seed=0, levels=("color",), probe="posthoc")
    assert scored["temperature"] == pytest.approx(posthoc_temperature(folder / "posthoc"), abs=1e-4)
    assert scored["color"]["calibration"]["temperature"] == scored["temperature"]
    again = calibrate(run_dir, replace(TINY, write=False, probes=("online",), check_episodes=0))
    assert set(again["probes"]) == {"online"} and "check" not in again["probes"]["online"]
    assert again["probes"]["online"]["temperature"] == report["probes"]["online"]["temperature"]  # same rooms
    assert "written_to" not in again["probes"]["online"]


def test_calibrate_refuses_a_probe_the_checkpoint_lacks(run_dir: Path) -> None:
    folder = load_checkpoint(run_dir).folder
    (folder / "posthoc" / "config.json").unlink()
    (folder / "posthoc" / "probe.safetensors").unlink()
    (folder / "posthoc").rmdir()
    with pytest.raises(CheckpointError, match="no trained posthoc probe"):
        calibrate(run_dir, replace(TINY, probes=("posthoc",)))
    with pytest.raises(ValueError, match="unknown probes"):
        CalibrateConfig(probes=("best",))


def test_the_command_line_writes_and_prints_the_report(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["calibrate", "--checkpoint", str(run_dir), "--episodes", "2", "--check-episodes", "0", "--json"]
    posthoc.main([*argv, "--levels", "color", "--batch-size", "2", "--probes", "online"])
    out = json.loads(capsys.readouterr().out)
    assert out["probes"]["online"]["fit"]["n"] == 2
    assert (load_checkpoint(run_dir).folder / ONLINE_CALIBRATION).is_file()
    with pytest.raises(SystemExit, match="error: .*episodes"):
        posthoc.main(["calibrate", "--checkpoint", str(run_dir), "--episodes", "0"])

"""agents.probing.stats: the paired bootstrap over rooms and the calibration error."""

from __future__ import annotations

import numpy as np
import pytest

from agents.probing.stats import calibration, paired_bootstrap


def test_paired_difference_is_the_difference_of_accuracies_and_its_interval_covers_it() -> None:
    rng = np.random.default_rng(0)
    rooms = np.repeat(np.arange(200), 5)
    a = rng.random(len(rooms)) < 0.6
    b = rng.random(len(rooms)) < 0.4
    out = paired_bootstrap(a, b, rooms, replicates=500, seed=1)
    assert out["diff"] == pytest.approx(a.mean() - b.mean(), abs=1e-4)
    lo, hi = out["ci95"]
    assert lo < out["diff"] < hi and lo > 0  # 20 points apart on 1,000 questions: the interval excludes 0
    assert out["n"] == 1000 and out["rooms"] == 200


def test_identical_readers_differ_by_exactly_zero() -> None:
    hits = [True, False, True, True]
    assert paired_bootstrap(hits, hits, [0, 0, 1, 2], replicates=50) == {
        "diff": 0.0,
        "ci95": [0.0, 0.0],
        "n": 4,
        "rooms": 3,
    }


def test_rooms_not_questions_are_resampled() -> None:
    """One room answers all its questions alike: its interval is as wide as one question per room gives."""
    rng = np.random.default_rng(2)
    room_hit = rng.random(40) < 0.5
    rooms = np.repeat(np.arange(40), 25)
    a = np.repeat(room_hit, 25)
    b = np.zeros_like(a)
    clustered = paired_bootstrap(a, b, rooms, replicates=1000, seed=0)
    naive = paired_bootstrap(a, b, np.arange(len(a)), replicates=1000, seed=0)
    width = clustered["ci95"][1] - clustered["ci95"][0]
    assert width > 3 * (naive["ci95"][1] - naive["ci95"][0])


def test_paired_bootstrap_refuses_mismatched_inputs_and_handles_none() -> None:
    with pytest.raises(ValueError, match="one room per question"):
        paired_bootstrap([True], [True, False], [0])
    assert paired_bootstrap([], [], [])["diff"] is None


def test_a_calibrated_probe_has_a_small_error_and_an_overconfident_one_a_large() -> None:
    rng = np.random.default_rng(3)
    conf = rng.uniform(0.1, 1.0, 20000)
    calibrated = rng.random(len(conf)) < conf
    good = calibration(conf, calibrated)
    assert good["ece"] < 0.02 and good["n"] == 20000
    assert sum(b["n"] for b in good["bins"]) == 20000
    for b in good["bins"]:
        assert abs(b["confidence"] - b["accuracy"]) < 0.05
    overconfident = calibration(np.full(1000, 0.99), rng.random(1000) < 0.24)
    assert overconfident["ece"] == pytest.approx(0.99 - 0.24, abs=0.05)
    assert len(overconfident["bins"]) == 1 and overconfident["bins"][0]["confidence"] == 0.99


def test_calibration_refuses_what_is_not_a_probability() -> None:
    with pytest.raises(ValueError, match="probabilities"):
        calibration([1.5], [True])
    with pytest.raises(ValueError, match="confidences"):
        calibration([0.5, 0.5], [True])
    assert calibration([], [])["ece"] is None
    assert calibration([1.0], [True])["bins"][0]["n"] == 1  # confidence 1 lands in the top bin

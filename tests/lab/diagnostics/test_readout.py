"""Linear readouts along the agent's pipeline: the AUC, the classifier, and a tiny end-to-end run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lab.diagnostics.readout import ReadoutConfig, fit_logistic, format_report, main, readout_auc, roc_auc

pytestmark = pytest.mark.usefixtures("one_thread")


def test_roc_auc_matches_pair_counting_with_ties():
    rng = np.random.default_rng(0)
    scores = rng.integers(0, 5, 200).astype(float)  # many ties
    labels = rng.random(200) < 0.4
    pos, neg = scores[labels], scores[~labels]
    expected = ((pos[:, None] > neg[None]).sum() + 0.5 * (pos[:, None] == neg[None]).sum()) / (len(pos) * len(neg))
    assert roc_auc(scores, labels) == pytest.approx(expected)
    assert roc_auc(np.array([1.0, 2.0]), np.array([True, True])) is None
    assert roc_auc(np.array([0.0, 1.0]), np.array([False, True])) == 1.0


def test_logistic_readout_finds_a_linear_fact_and_not_noise():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(600, 20))
    y = np.stack([(x[:, 3] > 0), rng.random(600) < 0.5], 1).astype(np.float32)  # column 1 is noise
    result = readout_auc((x[:400], y[:400]), (x[400:], y[400:]), l2=1e-3)
    assert result["per_target"][0] > 0.95
    assert abs(result["per_target"][1] - 0.5) < 0.12
    w, b, mean, std = fit_logistic(x[:400], y[:400], 1e-3)
    assert w.shape == (20, 2) and np.argmax(np.abs(w[:, 0])) == 3


def test_top1_names_the_one_target_in_view_and_noise_stays_at_chance():
    rng = np.random.default_rng(2)
    labels = rng.integers(0, 4, 800)  # one of four targets per row; a fifth column never positive
    y = np.eye(5, dtype=np.float32)[labels]
    x = rng.normal(size=(800, 8))
    x[:, :4] += 3.0 * y[:, :4]  # features 0-3 say which target it is
    sharp = readout_auc((x[:500], y[:500]), (x[500:], y[500:]), 1e-3, identify=True)["top1"]
    assert sharp["n"] == 300 and sharp["chance"] == 0.25 and sharp["accuracy"] > 0.9
    noise = readout_auc((x[:500, 4:], y[:500]), (x[500:, 4:], y[500:]), 1e-3, identify=True)["top1"]
    assert abs(noise["accuracy"] - 0.25) < 0.1
    two = y.copy()
    two[500:510, 3] = 1.0  # rows with two positives are not scored
    doubled = int((labels[500:510] != 3).sum())
    assert readout_auc((x[:500], two[:500]), (x[500:], two[500:]), 1e-3, identify=True)["top1"]["n"] == 300 - doubled


def test_score_where_restricts_the_auc_to_chosen_rows():
    x = np.array([[0.0], [1.0], [2.0], [3.0]] * 50)
    y = np.array([[0], [1], [0], [1]] * 50, dtype=np.float32)
    where = np.array([[True], [True], [False], [False]] * 50)
    full = readout_auc((x, y), (x, y), 1e-3)
    part = readout_auc((x, y), (x, y), 1e-3, score_where=where)
    assert part["test_n"] == 100 and part["auc"] == 1.0 and full["auc"] < 1.0


@pytest.mark.parametrize("bad", [dict(episodes=3), dict(frame_stride=0), dict(l2=-1.0), dict(lags=(0, -2))])
def test_bad_config_is_a_clear_error(bad):
    with pytest.raises(ValueError, match="ReadoutConfig"):
        ReadoutConfig(**bad)


def test_untrained_agent_run_reports_every_readout(capsys, tmp_path):
    args = ["--untrained", "lstm", "--episodes", "6", "--batch", "3", "--frame-stride", "10", "--lags", "0,40"]
    main([*args, "--json"])
    result = json.loads(capsys.readouterr().out)
    assert list(result["lags"]) == ["0", "40"]
    assert result["lags"]["0"]["state"]["test_n"] == 2 * 10
    assert result["lags"]["40"]["embedding"]["test_n"] == 2 * 6  # frames 40, 50, ..., 90 have a frame 40 back
    assert set(result["readouts"]) == {"perception", "current", "memory", "room", "seen_so_far", "seen_so_far_z"}
    assert result["readouts"]["seen_so_far"]["test_n"] < 2 * 10 * 10  # only entries out of view at t
    assert result["readouts"]["perception"]["test_n"] == 2 * 10  # 2 test rooms, 100 steps, every 10th frame
    assert result["readouts"]["memory"]["test_n"] == 2
    for r in result["readouts"].values():
        assert r["auc"] is None or 0.0 <= r["auc"] <= 1.0
    path = tmp_path / "r.json"
    path.write_text(json.dumps(result))
    main(["--from", str(path)])
    assert "perception" in capsys.readouterr().out and "untrained" in format_report(result)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A tiny lstm run saved at its initial weights: its untrained reader is its own network."""
    from agents.training.train import build_run, save
    from tests.agents.helpers import small_config

    out = tmp_path_factory.mktemp("readout") / "run"
    save(build_run(small_config("lstm", out), resume=False))
    return str(out)


def test_the_untrained_reader_of_an_untrained_run_reads_as_the_agent(capsys, tiny_run):
    """The reader consumes the agent's frames, actions and rewards and its rows are recorded: on a run saved at
    its initial weights it is the same network, so every readout must come out identical (rows dropped or shifted
    as episodes end would change them); shape targets range over the shape catalogue."""
    from env.shapes import SHAPES

    args = ["--checkpoint", tiny_run, "--episodes", "6", "--batch", "3", "--frame-stride", "10", "--lags", "0,20"]
    results = []
    for extra in ([], ["--reader", "untrained"]):
        main([*args, "--target", "shape", *extra, "--json"])
        results.append(json.loads(capsys.readouterr().out))
    own, read = results
    assert read["agent"]["reader"] == "untrained" and "reader" not in own["agent"]
    assert read["readouts"] == own["readouts"] and read["lags"] == own["lags"]
    assert len(own["readouts"]["perception"]["per_target"]) == len(SHAPES)
    assert own["readouts"]["room"]["auc"] is not None
    assert set(own["readouts"]["current"]["top1"]) == {"accuracy", "n", "chance"}
    assert "shapes in view" in format_report(read) and "untrained reading its episodes" in format_report(read)


def test_a_reader_needs_a_checkpoint_and_an_unknown_target_is_refused(capsys, tiny_run):
    with pytest.raises(SystemExit):
        main(["--untrained", "lstm", "--reader", "untrained", "--episodes", "6"])
    assert "give --checkpoint" in capsys.readouterr().err
    with pytest.raises(ValueError, match="target"):
        ReadoutConfig(target="size")  # type: ignore[arg-type]

"""lab.diagnostics.prediction: SimCore's predictions checked against the state they are conditioned on."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.checkpoint import HEAD_FILE, CheckpointError, load_checkpoint
from agents.config import preset
from agents.training.export import export
from env.config import PRESETS as ENV_PRESETS
from lab.diagnostics import prediction
from lab.diagnostics.episodes import collect_episodes
from tests.helpers import saved_run

pytestmark = pytest.mark.usefixtures("one_thread")

ROOM = replace(ENV_PRESETS["cpu10"], episode_steps=12)


def _saved_run(tmp_path: Path, agent: str = "simcore") -> Path:
    return saved_run(tmp_path, ROOM, agent)


def test_the_report_compares_prior_posterior_and_baselines_per_offset(tmp_path: Path) -> None:
    run = _saved_run(tmp_path)
    result = prediction.run(str(run), prediction.PredictionConfig(episodes=4, batch=4, samples=2))
    overall = result["overall"]
    assert overall["n"] == sum(r["n"] for r in result["per_offset"].values()) > 0
    assert set(result["per_offset"]) <= {str(k) for k in range(1, 5)}  # the cpu preset's overshoot is 4
    for name in prediction.ERRORS:
        assert 0.0 < overall[name] < 1.0, name
    lo, hi = overall["state_gain_ci95"]
    assert lo <= overall["state_gain"] <= hi
    assert result["geco"]["kappa"] == preset("cpu").simcore.kappa
    assert "state gain" in prediction.format_report(result)


def test_the_baselines_read_the_right_frames(tmp_path: Path) -> None:
    """In episodes whose frames never change, copying frame t predicts frame t + k exactly."""
    policy, head, _ = prediction.load_simcore(str(_saved_run(tmp_path)))
    episodes = collect_episodes(ROOM, [1, 2, 3], explorer_seed=0)
    episodes.frames[:] = episodes.frames[:, :1]  # each episode shows its first frame throughout
    torch.manual_seed(7)
    expected = torch.rand(3)
    torch.manual_seed(7)
    table = prediction.measure(policy.model, head, episodes, prediction.PredictionConfig(episodes=3, batch=3))
    assert torch.equal(torch.rand(3), expected)  # the caller's RNG is left where it was
    assert table["offset"].size > 0 and np.all(table["copy"] == 0.0)
    assert np.all(table["mean_frame"] > 0.0)  # the rooms differ, so their average fits none exactly
    assert set(np.unique(table["episode"])) <= {0, 1, 2}


def test_an_export_keeps_the_head_so_the_served_agent_can_be_checked(tmp_path: Path) -> None:
    run = _saved_run(tmp_path / "run")
    exported = export(run, tmp_path / "export")
    assert (exported / HEAD_FILE).is_file() and "head.safetensors" in (exported / "README.md").read_text()
    _, from_run, _ = prediction.load_simcore(str(run))
    _, from_export, ckpt = prediction.load_simcore(str(exported))
    assert ckpt.exported
    for (name, a), (_, b) in zip(from_run.state_dict().items(), from_export.state_dict().items(), strict=True):
        assert torch.equal(a, b), name  # GECO's statistics included
    lstm = export(_saved_run(tmp_path / "lstm", agent="lstm"), tmp_path / "lstm_export")
    assert not (lstm / HEAD_FILE).exists() and load_checkpoint(lstm).head_state is None


def test_it_refuses_what_it_cannot_check(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="lstm agent has no SimCore model"):
        prediction.load_simcore(str(_saved_run(tmp_path / "lstm", agent="lstm")))
    exported = export(_saved_run(tmp_path / "simcore"), tmp_path / "export")
    (exported / HEAD_FILE).unlink()  # an export written before heads were exported
    with pytest.raises(CheckpointError, match="keeps no SimCore head"):
        prediction.load_simcore(str(exported))
    with pytest.raises(ValueError, match="batch must be >= 2"):
        prediction.PredictionConfig(batch=1)
    with pytest.raises(SystemExit, match="error: .*no such checkpoint"):
        prediction.main(["--checkpoint", str(tmp_path / "nothing")])


def test_remembered_pixels_are_objects_seen_before_the_start_and_out_of_view_at_it() -> None:
    """Hand-built segmentation: object 0 in view at steps 0-1 and back at 4; object 1 in view throughout."""
    slots = np.full((1, 6, 10, 10), -1, np.int8)
    slots[0, :2, :, :6] = 0  # 60 px of object 0 at steps 0 and 1
    slots[0, 4, :, :6] = 0  # and again at step 4
    slots[0, :, :, 8:] = 1  # 20 px of object 1 at every step: below SEEN_PIXELS (50), never in view
    base = collect_episodes(replace(ROOM, episode_steps=6), [1], explorer_seed=0, object_maps=True)
    episodes = replace(base, object_slots=slots, frames=base.frames[:, :6, :10, :10])
    start = torch.tensor([[1], [3], [3]])  # object 0 in view at 1; out of view at 3 after being seen at 0-1
    target = torch.tensor([[4], [4], [5]])  # it shows at 4, not at 5
    mask = prediction.remembered_mask(episodes, np.array([0]), start, target)
    assert mask.shape == (3, 1, 10, 10)
    assert mask[0].sum() == 0  # in view at the start: not a memory
    assert mask[1].sum() == 60 and torch.all(mask[1, 0, :, :6] == 1)  # seen before, out of view, back in the target
    assert mask[2].sum() == 0  # not in the target frame
    assert torch.all(mask[1, 0, :, 6:] == 0)  # object 1 was never in view: not remembered


def test_the_mean_of_the_draws_is_compared_with_the_point_predictions(tmp_path: Path) -> None:
    run = _saved_run(tmp_path)
    result = prediction.run(str(run), prediction.PredictionConfig(episodes=4, batch=4, samples=3))
    overall = result["overall"]
    # The mean of several draws is closer to the target than the draws are on average (Jensen), never farther.
    assert overall["prior_mean"] <= overall["prior"] + 1e-9
    assert overall["prior_mean_other_room"] <= overall["prior_other_room"] + 1e-9
    for part in prediction.PARTS:
        assert overall[f"prior_{part}"] >= 0.0 and overall[f"prior_other_room_{part}"] >= 0.0
    assert 0.0 <= overall["remembered_share"] <= overall["object_share"] <= 1.0
    gain, (lo, hi) = overall["object_state_gain"], overall["object_state_gain_ci95"]
    assert lo <= gain <= hi

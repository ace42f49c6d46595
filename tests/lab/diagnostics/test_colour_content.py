"""The colour-content head: histograms from pixels, the Hellinger loss, and an offline run trained by it."""

from __future__ import annotations

import pytest
import torch

from agents.predictive.simulation import SimulationConfig
from lab.diagnostics import supervised
from lab.diagnostics.colour_content import ColourContentConfig, ColourContentLoss, colour_histogram, hellinger

pytestmark = pytest.mark.usefixtures("one_thread")


def test_histograms_sum_to_one_and_weigh_colours_by_their_chroma() -> None:
    frames = torch.rand(3, 3, 5, 4)
    h = colour_histogram(frames, 4)
    assert h.shape == (3, 65) and torch.allclose(h.sum(1), torch.ones(3)) and (h >= 0).all()
    red = torch.zeros(1, 3, 2, 2)
    red[:, 0] = 1.0  # (1, 0, 0), chroma 1: all in the cell r = 3, g = 0, b = 0
    h = colour_histogram(red, 4)
    assert h[0, :64].view(4, 4, 4)[3, 0, 0] == pytest.approx(1.0) and h[0, 64] == pytest.approx(0.0)
    grey = torch.full((1, 3, 2, 2), 0.5)  # chroma 0: all grey, whatever its brightness
    assert colour_histogram(grey, 4)[0, 64] == pytest.approx(1.0)
    mixed = torch.full((1, 3, 1, 2), 0.5)
    mixed[0, :, 0, 0] = torch.tensor([1.0, 0.0, 0.0])  # one red pixel, one grey: half each
    h = colour_histogram(mixed, 4)
    assert h[0, :64].view(4, 4, 4)[3, 0, 0] == pytest.approx(0.5) and h[0, 64] == pytest.approx(0.5)


def test_hellinger_is_zero_for_the_target_and_grows_with_the_mismatch() -> None:
    p = torch.tensor([[0.96, 0.04, 0.0], [0.96, 0.04, 0.0]])
    exact = hellinger(p[:1], p[:1].clamp(min=1e-8).log())
    wrong = hellinger(p[:1], torch.tensor([[0.0, -9.0, 5.0]]))
    assert float(exact) == pytest.approx(0.0, abs=1e-6) and float(wrong) > 0.5
    # a 4% cell missed costs (sqrt 0.04)^2 = 0.04 plus what the 96% cell's excess costs
    missed = hellinger(p[:1], torch.log(torch.tensor([[1.0, 1e-9, 1e-9]])))
    assert float(missed) == pytest.approx(0.04, abs=0.01)


def test_the_head_has_a_gradient_from_simulated_states() -> None:
    torch.manual_seed(0)
    head = ColourContentLoss(SimulationConfig(num_actions=4, hidden=8, overshoot=2), ColourContentConfig(pool=1))
    steps, batch = 6, 2
    h = torch.randn(steps, 2, batch, 8)
    states = (h, torch.randn_like(h))
    actions = torch.randint(4, (steps, batch))
    notdone = torch.ones(steps, batch, dtype=torch.bool)
    notdone[0] = False
    rgb = torch.randint(0, 256, (steps, batch, 4, 4, 3), dtype=torch.uint8)
    rgb[:, :, 0, 0] = torch.tensor([255, 0, 0], dtype=torch.uint8)  # a red pixel in every frame's corner
    loss, info = head.predict(states, actions, notdone, rgb)
    # the targets are the histograms of the frames as the network sees them (channels kept apart, not scrambled)
    sim = head.simulation(states, actions, notdone)
    frames = rgb[sim.target_time, torch.arange(batch)].permute(0, 1, 4, 2, 3).reshape(-1, 3, 4, 4).float() / 255
    target = head.histograms(rgb, sim.target_time)
    assert torch.allclose(target, colour_histogram(frames, 4))
    assert (target[:, :64].view(-1, 4, 4, 4)[:, 3, 0, 0] >= 1 / 16 - 1e-6).all()
    assert loss.requires_grad and set(info) == {"colour_hellinger", "colour_copy_hellinger"}
    loss.backward()
    assert head.head[0].weight.grad is not None and head.head[0].weight.grad.abs().sum() > 0


def test_an_offline_run_by_the_colour_loss_moves_the_network(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dataclasses import replace

    import safetensors.torch

    tiny = replace(supervised.ENV_PRESETS["distinct_small"], episode_steps=8)
    monkeypatch.setitem(supervised.ENV_PRESETS, "tiny", tiny)
    cfg = supervised.SupervisedConfig(
        env_preset="tiny", train_episodes=8, test_episodes=4, updates=2, rooms_per_update=4, pairs_per_level=4,
        eval_every=2, curve_rooms=4, objective="colour", probe_after=True, simcore_updates=2, overshoot=3,
    )  # fmt: skip
    assert supervised.build_head(cfg, supervised.ENV_PRESETS["tiny"]).simulation.cfg.overshoot == 3
    initial, _ = supervised.build_model(cfg)
    result = supervised.run(cfg, tmp_path)
    trained = safetensors.torch.load_file(tmp_path / "model.safetensors")
    assert any(not torch.equal(trained[k], v) for k, v in initial.state_dict().items())
    rows = [line for line in (tmp_path / "metrics.jsonl").read_text().splitlines() if '"phase": "colour"' in line]
    assert len(rows) == 2 and all('"colour_hellinger"' in r for r in rows)
    assert "by_recency" in result["overall"]["seen"] and "prediction" not in result
    with pytest.raises(ValueError, match="only apply to objective simcore"):
        supervised.SupervisedConfig(objective="colour", lambda_max=10.0)

"""Issue 31's SimCore knobs: spatial conditioning, the oracle's object map, the head's own Adam group."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from agents.auxiliary import SimCoreAuxLoss, make_auxiliary_losses
from agents.config import PRESETS, AuxiliaryConfig
from agents.nets import make_agent
from agents.predictive.simcore import ConvDraw, SimCore, object_map
from agents.predictive.simulation import SimulationConfig
from agents.training.learner import parameter_groups
from tests.agents.helpers import tiny_simcore_config

pytestmark = pytest.mark.usefixtures("one_thread")

HIDDEN = 16


def test_the_defaults_build_todays_convdraw_weight_for_weight() -> None:
    torch.manual_seed(0)
    today = ConvDraw(tiny_simcore_config(HIDDEN))
    torch.manual_seed(0)
    spatial = ConvDraw(tiny_simcore_config(HIDDEN, spatial_condition=True))
    assert set(spatial.state_dict()) - set(today.state_dict()) == {"spatial.weight", "spatial.bias"}
    for name, value in today.state_dict().items():  # the new map is created last: the others are unchanged
        assert torch.equal(spatial.state_dict()[name], value), name
    assert today.spatial is None and today.oracle is None


def test_spatial_conditioning_differs_between_grid_cells_and_learns() -> None:
    torch.manual_seed(0)
    cfg = tiny_simcore_config(HIDDEN, spatial_condition=True)
    draw = ConvDraw(cfg)
    states = torch.randn(4, HIDDEN)
    enc, dec, prior = draw._split_condition(states)
    assert prior.shape == (4, 2 * cfg.latent_channels, cfg.latent_height, cfg.latent_width)
    assert not torch.allclose(prior[..., 0, 0], prior[..., 1, 1])  # cells get their own conditioning
    flat = ConvDraw(tiny_simcore_config(HIDDEN))._split_condition(states)[2]
    assert flat.shape[-2:] == (1, 1)  # broadcast: one conditioning for every cell
    out = draw(states, torch.rand(4, 3, 6, 8))
    (out.kl.mean() + out.err.mean()).backward()
    assert draw.spatial.weight.grad is not None and draw.spatial.weight.grad.abs().sum() > 0


def test_the_oracle_conditions_on_the_targets_object_map() -> None:
    torch.manual_seed(0)
    cfg = tiny_simcore_config(HIDDEN, oracle_condition=True)
    head = SimCore(cfg)
    states, frames = torch.randn(2, 3, HIDDEN), torch.rand(2, 3, 3, 12, 16)
    mask = torch.zeros(2, 3, 12, 16, dtype=torch.bool)
    mask[..., 2:6, 4:8] = True
    with pytest.raises(ValueError, match="object masks"):
        head(states, frames)
    torch.manual_seed(1)
    a = head(states, frames, object_mask=mask)
    torch.manual_seed(1)
    b = head(states, frames, object_mask=torch.zeros_like(mask))
    assert a.kl != b.kl  # the map changes the conditioning
    targets, share = torch.rand(1, 3, 6, 8), torch.zeros(1, 1, 6, 8)
    share[..., 1, 2] = 0.5
    m = object_map(targets, share)
    assert m.shape == (1, 4, 6, 8) and torch.equal(m[:, 3:], share)
    assert torch.equal(m[:, :3], targets * share) and m[:, :3, 0, 0].abs().sum() == 0
    with pytest.raises(ValueError, match="object maps"):
        head.draw.sample(states.reshape(-1, HIDDEN))


def test_simcore_can_learn_in_an_adam_group_of_its_own() -> None:
    cfg = replace(PRESETS["cpu_distinct"], agent="simcore")
    model = make_agent("lstm", cfg.net, 36, 48)
    today = parameter_groups(model, make_auxiliary_losses(cfg, model))
    assert [g["name"] for g in today] == ["agent", "observers"]  # today: the head in the agent's group, its clip
    own = replace(cfg, auxiliary=replace(cfg.auxiliary, simcore_learning_rate=1e-3))
    losses = make_auxiliary_losses(own, model)
    groups = parameter_groups(model, losses)
    assert [g["name"] for g in groups] == ["agent", "observers", "simcore"] and groups[2]["lr"] == 1e-3
    head = [m for m in losses if isinstance(m, SimCoreAuxLoss)][0]
    assert {id(p) for p in groups[2]["params"]} == {id(p) for p in head.parameters()}
    assert not {id(p) for p in groups[0]["params"]} & {id(p) for p in head.parameters()}
    with pytest.raises(ValueError, match="simcore_learning_rate"):
        AuxiliaryConfig(simcore_learning_rate=0.0)
    assert SimCoreAuxLoss(SimulationConfig(hidden=HIDDEN), tiny_simcore_config(HIDDEN)).learning_rate is None


def test_the_memory_preset_is_cpu_distinct_with_a_long_memory_core() -> None:
    cfg = replace(PRESETS["cpu_distinct_memory"], agent="simcore")
    model = make_agent("simcore", cfg.net, 36, 48)
    for layer in range(cfg.net.lstm_layers):
        lstm = model.core.lstm
        forget = getattr(lstm, f"bias_ih_l{layer}").chunk(4)[1] + getattr(lstm, f"bias_hh_l{layer}").chunk(4)[1]
        assert torch.allclose(forget, torch.full_like(forget, 3.0))  # sigmoid(3) = 0.95 of the cell kept a step
    base = PRESETS["cpu_distinct"]
    assert base.net.core_forget_bias == 1.0  # the old preset is kept
    # One change: everything but the forget-gate bias is cpu_distinct's.
    assert replace(cfg.net, core_forget_bias=1.0) == base.net and replace(cfg, net=base.net, agent=base.agent) == base


def test_the_objects_preset_weighs_coloured_pixels_and_looks_16_steps_ahead() -> None:
    base = PRESETS["cpu_distinct_memory"]
    for agent in ("simcore", "cpca"):
        cfg = replace(PRESETS["cpu_distinct_objects"], agent=agent)
        model = make_agent(agent, cfg.net, 36, 48)
        head = make_auxiliary_losses(cfg, model)[0]
        assert head.simulation.cfg.overshoot == 16  # the paper's horizon, for both predictive agents
        if agent == "simcore":
            assert isinstance(head, SimCoreAuxLoss) and head.simcore.cfg.chroma_weight == 10.0
    cfg = PRESETS["cpu_distinct_objects"]
    # Two changes from the memory preset, which is kept: the overshoot and the chroma weight.
    assert base.simcore.chroma_weight == 0.0 and base.simulation.overshoot == 4
    assert replace(cfg, simulation=base.simulation, simcore=base.simcore) == base


def test_the_objects_preset_simcore_head_runs_on_an_rl_unroll() -> None:
    cfg = replace(PRESETS["cpu_distinct_objects"], agent="simcore")
    model = make_agent("simcore", cfg.net, 36, 48)
    head = make_auxiliary_losses(cfg, model)[0]
    unweighted = SimCoreAuxLoss(cfg.simulation, replace(cfg.simcore, chroma_weight=0.0))
    unweighted.load_state_dict(head.state_dict())
    steps, batch, hidden = 20, 2, cfg.net.lstm_size
    torch.manual_seed(0)
    h = torch.randn(steps, cfg.net.lstm_layers, batch, hidden)
    states = (h, torch.randn_like(h))
    actions = torch.randint(cfg.simulation.num_actions, (steps, batch))
    notdone = torch.ones(steps, batch, dtype=torch.bool)
    notdone[0] = False
    rgb = torch.full((steps, batch, 36, 48, 3), 110, dtype=torch.uint8)
    rgb[:, :, 10:20, 10:20] = torch.tensor([230, 20, 20], dtype=torch.uint8)  # a red object in every frame
    torch.manual_seed(1)
    loss, out = head.predict(states, actions, notdone, rgb)
    torch.manual_seed(1)
    _, plain = unweighted.predict(states, actions, notdone, rgb)
    assert torch.isfinite(loss) and loss.requires_grad
    assert not torch.allclose(out.err, plain.err)  # the red pixels weigh in

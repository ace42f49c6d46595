"""The predictive heads: simulation overshoots and their masks, CPC|A, ConvDRAW and GECO."""

from __future__ import annotations

import math
from dataclasses import asdict

import pytest
import torch
import torch.nn.functional as F

from agents.predictive.cpca import CpcA, CpcConfig, CpcDiscriminator, cpca_loss, sample_negatives
from agents.predictive.simcore import (
    ConvDraw,
    SimCore,
    SimCoreConfig,
    downsample_frames,
    gaussian_kl,
    geco_loss,
    initial_geco_state,
)
from agents.predictive.simulation import (
    SimulationConfig,
    SimulationNetwork,
    gather_time,
    sample_overshoots,
    target_mask,
)
from tests.agents.helpers import tiny_simcore_config

pytestmark = pytest.mark.usefixtures("one_thread")


LAYERS, HIDDEN, ACTIONS = 2, 16, 26


def agent_unroll(steps: int, batch: int, seed: int = 0, grad: bool = False):
    """Random per-step agent state ``(h, c)`` ``[T, layers, B, hidden]`` and actions ``[T, B]``."""
    g = torch.Generator().manual_seed(seed)
    h = torch.randn(steps, LAYERS, batch, HIDDEN, generator=g, requires_grad=grad)
    c = torch.randn(steps, LAYERS, batch, HIDDEN, generator=g, requires_grad=grad)
    return (h, c), torch.randint(ACTIONS, (steps, batch), generator=g)


def sim_config(**overrides) -> SimulationConfig:
    return SimulationConfig(**{**dict(layers=LAYERS, hidden=HIDDEN, overshoot=4), **overrides})


# --- simulation -----------------------------------------------------------------------------------------------


def test_overshoot_indices_are_in_range_and_distinct():
    cfg = sim_config(overshoot=5, simulations_per_trajectory=6, evaluations_per_overshoot=2)
    start, offset = sample_overshoots(10, 7, cfg, torch.Generator().manual_seed(0))
    assert start.shape == (6, 7) and offset.shape == (2, 6, 7)
    assert start.min() >= 0 and start.max() <= 8 and offset.min() >= 1 and offset.max() <= 5
    for b in range(7):
        assert len(set(start[:, b].tolist())) == 6
    assert (offset[0] != offset[1]).all()
    with pytest.raises(ValueError):
        sample_overshoots(1, 2, cfg)
    with pytest.raises(ValueError):
        SimulationConfig(overshoot=1, evaluations_per_overshoot=2)


def test_target_mask_on_a_hand_made_episode_boundary():
    # Trajectory 0: a new episode begins at step 3; trajectory 1: one episode throughout.
    notdone = torch.tensor([[1, 1], [1, 1], [1, 1], [0, 1], [1, 1], [1, 1]])
    start = torch.tensor([[1, 1], [2, 2], [3, 3], [4, 4]])  # [S=4, B=2]
    offset = torch.tensor([[[1, 1], [1, 1], [2, 2], [1, 1]], [[2, 2], [3, 3], [1, 1], [2, 2]]])  # [E=2, S, B]
    valid = target_mask(notdone, start, offset)
    expected = torch.tensor(
        [
            # t+k:  2 / 3 / 5 / 5
            [[True, True], [False, True], [True, True], [True, True]],
            # t+k:  3 / 5 / 4 / 6 (past the unroll)
            [[False, True], [False, True], [True, True], [False, False]],
        ]
    )
    assert torch.equal(valid, expected)
    # Against the definition, on random boundaries.
    g = torch.Generator().manual_seed(3)
    notdone = torch.rand(12, 5, generator=g) > 0.2  # bool, as AgentCore takes it
    start, offset = sample_overshoots(12, 5, sim_config(overshoot=6, simulations_per_trajectory=8), g)
    valid = target_mask(notdone, start, offset)
    for e, s, b in torch.cartesian_prod(torch.arange(2), torch.arange(8), torch.arange(5)).tolist():
        t, k = start[s, b].item(), offset[e, s, b].item()
        assert valid[e, s, b].item() == (t + k < 12 and bool(notdone[t + 1 : t + k + 1, b].all()))


def test_simulation_states_match_an_explicit_unroll():
    cfg = sim_config(overshoot=4)
    net = SimulationNetwork(cfg)
    (h, c), actions = agent_unroll(9, 3)
    notdone = torch.ones(9, 3)
    out = net((h, c), actions, notdone, torch.Generator().manual_seed(0))
    m = cfg.predictions_per_trajectory
    assert out.states.shape == (m, 3, HIDDEN) and out.valid.shape == (m, 3)
    assert torch.equal(out.target_time, (out.start + out.offset).clamp(max=8))
    assert torch.equal(out.valid, out.start + out.offset <= 8)
    with torch.no_grad():
        for i in range(m):
            for b in range(3):
                t, k = out.start[i, b].item(), out.offset[i, b].item()
                if t + k > 8:
                    continue
                inputs = F.one_hot(actions[t : t + k, b], ACTIONS).float()[:, None]  # [k, 1, A]
                ref, _ = net.lstm(inputs, (h[t, :, b : b + 1].contiguous(), c[t, :, b : b + 1].contiguous()))
                torch.testing.assert_close(out.states[i, b], ref[-1, 0])


def test_simulation_gradient_reaches_the_agent_state():
    net = SimulationNetwork(sim_config())
    (h, c), actions = agent_unroll(8, 2, grad=True)
    out = net((h, c), actions, torch.ones(8, 2))
    out.states.sum().backward()
    assert torch.count_nonzero(h.grad) > 0 and torch.count_nonzero(c.grad) > 0


def test_gather_time():
    x = torch.arange(12).view(4, 3)  # x[t, b] = 3 t + b
    time = torch.tensor([[0, 3, 1], [2, 2, 0]])
    assert torch.equal(gather_time(x, time), 3 * time + torch.arange(3))


# --- CPC|A ----------------------------------------------------------------------------------------------------


def test_cpca_loss_value_on_a_hand_made_case():
    positive = torch.tensor([[2.0, -1.0]])  # [M=1, B=2]
    negative = torch.tensor([[[-3.0, 1.0]], [[1.0, 0.5]]])  # [N=2, M, B]
    valid = torch.tensor([[True, False]])
    loss, accuracy = cpca_loss(positive, negative, valid)
    sp = lambda x: math.log1p(math.exp(x))  # noqa: E731
    assert loss.item() == pytest.approx(sp(-2.0) + 0.5 * (sp(-3.0) + sp(1.0)))
    assert accuracy.item() == pytest.approx(0.5 * 1 + 0.5 * 0.5)
    loss, accuracy = cpca_loss(positive, negative, torch.zeros(1, 2, dtype=torch.bool))
    assert loss.item() == 0.0 and accuracy.item() == 0.0


def test_cpca_loss_value_and_gradient_against_binary_cross_entropy():
    g = torch.Generator().manual_seed(0)
    positive = torch.randn(3, 4, generator=g, dtype=torch.float64).requires_grad_()  # [M, B]
    negative = torch.randn(5, 3, 4, generator=g, dtype=torch.float64).requires_grad_()  # [N, M, B]
    valid = torch.rand(3, 4, generator=g) > 0.3
    loss, _ = cpca_loss(positive, negative, valid)
    # Per valid prediction: the positive pair labelled 1, plus the mean over its negatives labelled 0.
    bce = F.binary_cross_entropy_with_logits
    per_prediction = bce(positive, torch.ones_like(positive), reduction="none") + bce(
        negative, torch.zeros_like(negative), reduction="none"
    ).mean(0)
    torch.testing.assert_close(loss, per_prediction[valid].mean())
    loss.backward()
    share = valid.double() / valid.sum()  # each valid prediction's weight in the mean
    # d/dl softplus(-l) = -sigmoid(-l) for the positive; d/dl softplus(l) = sigmoid(l), over N, for a negative.
    torch.testing.assert_close(positive.grad, -torch.sigmoid(-positive.detach()) * share)
    torch.testing.assert_close(negative.grad, torch.sigmoid(negative.detach()) * share / 5)


@pytest.mark.parametrize("source", ["batch", "other_trajectories", "same_trajectory"])
def test_negatives_are_never_the_positive(source: str):
    cfg = CpcConfig(num_negatives=50, negatives=source)
    target = torch.tensor([[0, 5, 9], [3, 3, 3]])  # [M=2, B=3]
    time, column = sample_negatives(target, 10, cfg, torch.Generator().manual_seed(0))
    assert time.shape == column.shape == (50, 2, 3)
    assert time.min() >= 0 and time.max() <= 9 and column.min() >= 0 and column.max() <= 2
    same = column == torch.arange(3)
    assert not (same & (time == target)).any()
    if source == "other_trajectories":
        assert not same.any()
    if source == "same_trajectory":
        assert same.all()
    if source == "batch":
        assert same.any() and (~same).any()


def test_discriminator_is_an_mlp_on_the_concatenation():
    cfg = CpcConfig(state_dim=5, embedding_dim=3, hidden=7)
    disc = CpcDiscriminator(cfg)
    s, z = torch.randn(4, 5), torch.randn(4, 3)
    weight = torch.cat([disc.state_in.weight, disc.embedding_in.weight], 1)
    hidden = F.relu(F.linear(torch.cat([s, z], 1), weight, disc.state_in.bias))
    torch.testing.assert_close(disc(s, z), disc.out(hidden).squeeze(-1))


def test_cpca_gradient_reaches_simulation_and_embeddings():
    torch.manual_seed(0)
    net = SimulationNetwork(sim_config())
    head = CpcA(CpcConfig(state_dim=HIDDEN, embedding_dim=6, hidden=12))
    (h, c), actions = agent_unroll(10, 3, grad=True)
    z = torch.randn(10, 3, 6, requires_grad=True)
    sim = net((h, c), actions, torch.ones(10, 3))
    loss, accuracy = head(sim, z)
    assert loss.item() > 0 and 0 <= accuracy.item() <= 1
    loss.backward()
    assert torch.count_nonzero(h.grad) > 0 and torch.count_nonzero(z.grad) > 0
    assert all(torch.count_nonzero(p.grad) > 0 for p in net.parameters())


# --- ConvDRAW and GECO ----------------------------------------------------------------------------------------


def test_config_derives_resolutions_and_checks_divisibility():
    cfg = SimCoreConfig(frame_height=36, frame_width=48, target_downsample=2, latent_downsample=3)
    assert (cfg.target_height, cfg.target_width, cfg.latent_height, cfg.latent_width) == (18, 24, 6, 8)
    assert cfg.target_values == 3 * 18 * 24 and cfg.draw_steps == 8 and cfg.kappa == 0.0015
    assert SimCoreConfig(**asdict(cfg)) == cfg
    with pytest.raises(ValueError, match="divisible"):
        SimCoreConfig(frame_height=36, frame_width=48, target_downsample=2, latent_downsample=4)


def test_gaussian_kl_matches_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mu_q, mu_p = torch.randn(10, generator=g), torch.randn(10, generator=g)
    std_q, std_p = torch.rand(10, generator=g) + 0.1, torch.rand(10, generator=g) + 0.1
    expected = torch.distributions.kl_divergence(
        torch.distributions.Normal(mu_q, std_q), torch.distributions.Normal(mu_p, std_p)
    )
    torch.testing.assert_close(gaussian_kl(mu_q, std_q, mu_p, std_p), expected)


def test_gaussian_kl_gradient_matches_its_derivatives():
    g = torch.Generator().manual_seed(1)
    mu_q, mu_p = (torch.randn(10, generator=g, dtype=torch.float64).requires_grad_() for _ in range(2))
    std_q, std_p = ((torch.rand(10, generator=g, dtype=torch.float64) + 0.1).requires_grad_() for _ in range(2))
    gaussian_kl(mu_q, std_q, mu_p, std_p).sum().backward()
    d, sq, sp = (mu_q - mu_p).detach(), std_q.detach(), std_p.detach()
    # KL = log sp - log sq + (sq^2 + d^2) / (2 sp^2) - 1/2, d = mu_q - mu_p
    torch.testing.assert_close(mu_q.grad, d / sp**2)
    torch.testing.assert_close(mu_p.grad, -d / sp**2)
    torch.testing.assert_close(std_q.grad, -1 / sq + sq / sp**2)
    torch.testing.assert_close(std_p.grad, 1 / sp - (sq**2 + d**2) / sp**3)


def test_downsample_frames_averages_blocks():
    frames = torch.arange(16.0).view(1, 1, 1, 4, 4).expand(2, 3, 3, 4, 4)
    pooled = downsample_frames(frames, 2)
    assert pooled.shape == (2, 3, 3, 2, 2)
    torch.testing.assert_close(pooled[0, 0, 0], torch.tensor([[2.5, 4.5], [10.5, 12.5]]))


def test_convdraw_shapes_and_kl():
    cfg = tiny_simcore_config()
    draw = ConvDraw(cfg)
    states, targets = torch.randn(5, HIDDEN), torch.rand(5, 3, 6, 8)
    out = draw(states, targets)
    assert out.mean.shape == (5, 3, 6, 8) and out.kl.shape == out.err.shape == (5,)
    assert (out.kl >= 0).all() and (out.mean >= 0).all() and (out.mean <= 1).all()
    torch.testing.assert_close(out.err, (out.mean - targets).pow(2).mean((1, 2, 3)))
    assert draw.sample(states).shape == (5, 3, 6, 8)


def record_draw_gaussians(draw: ConvDraw) -> dict[str, list[torch.Tensor]]:
    """Forward hooks that keep what the prior, posterior and conditioning layers produce, step by step."""
    seen: dict[str, list[torch.Tensor]] = {"prior": [], "posterior": [], "condition": []}
    for name in seen:
        getattr(draw, name).register_forward_hook(lambda module, args, out, name=name: seen[name].append(out))
    return seen


def mean_and_log_sigma(params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A layer's ``[N, 2Z, h, w]`` as a Gaussian's mean and log scale (scale ``softplus(raw) + 1e-4``)."""
    mu, raw = params.chunk(2, dim=1)
    return mu, torch.log(F.softplus(raw) + 1e-4)


def test_convdraw_kl_is_the_closed_form_gaussian_kl_summed_over_draw_steps():
    torch.manual_seed(0)
    cfg = tiny_simcore_config(draw_steps=3)
    draw = ConvDraw(cfg).double()
    seen = record_draw_gaussians(draw)
    g = torch.Generator().manual_seed(1)
    states = torch.randn(4, HIDDEN, generator=g, dtype=torch.float64)
    targets = torch.rand(4, 3, 6, 8, generator=g, dtype=torch.float64)
    out = draw(states, targets)
    assert len(seen["prior"]) == len(seen["posterior"]) == cfg.draw_steps and len(seen["condition"]) == 1
    prior_condition = seen["condition"][0][:, 8 * cfg.hidden_channels :, None, None]  # the prior's, broadcast
    direct = torch.zeros(4, dtype=torch.float64)
    for prior, posterior in zip(seen["prior"], seen["posterior"], strict=True):
        mu_p, log_sigma_p = mean_and_log_sigma(prior + prior_condition)
        mu_q, log_sigma_q = mean_and_log_sigma(posterior)
        # KL(N(mu_q, sigma_q^2) || N(mu_p, sigma_p^2)) per latent, summed over channels and grid positions.
        kl = (
            log_sigma_p
            - log_sigma_q
            + ((2 * log_sigma_q).exp() + (mu_q - mu_p) ** 2) / (2 * (2 * log_sigma_p).exp())
            - 0.5
        )
        direct = direct + kl.sum((1, 2, 3))
    assert (direct > 0).all()
    torch.testing.assert_close(out.kl, direct)
    weights = torch.rand(4, generator=g, dtype=torch.float64)  # a weighted sum, so that each prediction counts
    parameters = list(draw.parameters())
    model_grads = torch.autograd.grad((weights * out.kl).sum(), parameters, retain_graph=True, allow_unused=True)
    direct_grads = torch.autograd.grad((weights * direct).sum(), parameters, allow_unused=True)
    for (name, _), got, want in zip(draw.named_parameters(), model_grads, direct_grads, strict=True):
        if want is None:  # the write layer makes only the canvas
            assert got is None, name
        else:
            torch.testing.assert_close(got, want, msg=name)


def test_convdraw_fits_a_fixed_batch():
    torch.manual_seed(0)
    cfg = tiny_simcore_config()
    draw = ConvDraw(cfg)
    g = torch.Generator().manual_seed(1)
    states, targets = torch.randn(8, HIDDEN, generator=g), torch.rand(8, 3, 6, 8, generator=g).round()
    opt = torch.optim.Adam(draw.parameters(), lr=5e-3)

    def objective() -> torch.Tensor:
        out = draw(states, targets)
        return (out.kl / cfg.target_values + 50.0 * out.err).mean()  # a fixed-multiplier Lagrangian

    torch.manual_seed(2)
    with torch.no_grad():
        before = objective().item()
    for _ in range(100):
        loss = objective()
        opt.zero_grad()
        loss.backward()
        opt.step()
    torch.manual_seed(2)
    with torch.no_grad():
        after = objective().item()
    assert after < 0.7 * before


def test_geco_value_and_gradient():
    state = initial_geco_state(2.0)
    err = torch.tensor(0.01, requires_grad=True)
    kl = torch.tensor(0.3, requires_grad=True)
    loss, multiplier, state = geco_loss(kl, err, state, kappa=0.0015, step_size=5.0)
    assert multiplier.item() == pytest.approx(2.0) and state.constraint_ma.item() == pytest.approx(0.0085)
    assert loss.item() == pytest.approx(0.3 + 2.0 * 0.0085)
    loss.backward()
    assert err.grad.item() == pytest.approx(2.0) and kl.grad.item() == pytest.approx(1.0)
    assert state.log_multiplier.exp().item() == pytest.approx(2.0 * math.exp(5.0 * 0.0085))
    # The second batch's loss uses the moving average, not the batch's own constraint.
    loss, _, state = geco_loss(torch.tensor(0.0), torch.tensor(0.0015), state, kappa=0.0015, decay=0.9)
    assert state.constraint_ma.item() == pytest.approx(0.9 * 0.0085)
    assert loss.item() == pytest.approx(2.0 * math.exp(5.0 * 0.0085) * 0.9 * 0.0085)


def test_geco_multiplier_rises_while_violated_and_falls_once_satisfied():
    state = initial_geco_state(1.0)
    multipliers = []
    for err in [0.02] * 100 + [0.0] * 600:
        _, multiplier, state = geco_loss(torch.tensor(0.0), torch.tensor(err), state, kappa=0.0015, decay=0.99)
        multipliers.append(multiplier.item())
    # The moving average lags: it crosses zero about 260 updates after the errors drop.
    rising, falling = torch.tensor(multipliers[:101]), torch.tensor(multipliers[-300:])
    assert (rising.diff() > 0).all() and (falling.diff() < 0).all()
    assert multipliers[-1] < max(multipliers)


def test_simcore_masks_predictions_and_updates_geco_only_in_training():
    torch.manual_seed(0)
    cfg = tiny_simcore_config()
    head = SimCore(cfg)
    states = torch.randn(3, 2, HIDDEN, requires_grad=True)  # [M, B, H]
    frames = torch.rand(3, 2, 3, 12, 16)
    valid = torch.tensor([[True, False], [True, True], [False, True]])
    out = head(states, frames, valid)
    assert out.loss.dim() == 0 and out.kl.item() >= 0 and 0 <= out.err.item() <= 1
    assert head.geco_updates.item() == 1 and head.geco_constraint_ma.item() == pytest.approx(out.err.item() - 0.0015)
    out.loss.backward()
    assert torch.count_nonzero(states.grad[valid].abs().sum(-1)) == 4
    assert torch.count_nonzero(states.grad[~valid]) == 0
    head.eval()
    head(states, frames, valid)
    assert head.geco_updates.item() == 1
    head.train()
    head(states, frames, torch.zeros(3, 2, dtype=torch.bool))
    assert head.geco_updates.item() == 1
    assert set(dict(head.named_buffers())) == {"geco_constraint_ma", "geco_log_multiplier", "geco_updates"}


def test_simcore_loss_is_geco_on_the_masked_means_value_and_gradient():
    cfg = tiny_simcore_config(lambda_init=2.0, geco_step_size=5.0)
    torch.manual_seed(0)
    head = SimCore(cfg).double()
    g = torch.Generator().manual_seed(1)
    valid = torch.tensor([[True, False], [True, True], [False, True]])  # [M, B]
    flat_valid = valid.reshape(-1)
    constraint_ma, multiplier = None, cfg.lambda_init
    for batch in range(2):
        states = torch.randn(3, 2, HIDDEN, generator=g, dtype=torch.float64).requires_grad_()  # [M, B, H]
        frames = torch.rand(3, 2, 3, 12, 16, generator=g, dtype=torch.float64)
        torch.manual_seed(10 + batch)
        out = head(states, frames, valid)
        # Directly: the same ConvDRAW pass (same noise) on frames pooled by hand, then the masked means.
        targets = frames.reshape(6, 3, 6, 2, 8, 2).mean((3, 5))  # 2x2 blocks
        torch.manual_seed(10 + batch)
        draw = head.draw(states.reshape(6, HIDDEN), targets)
        kl, err = draw.kl[flat_valid].mean(), draw.err[flat_valid].mean()
        constraint = err - cfg.kappa
        if constraint_ma is None:
            constraint_ma = constraint.detach()
        else:
            constraint_ma = cfg.geco_decay * constraint_ma + (1 - cfg.geco_decay) * constraint.detach()
        # GECO's Lagrangian per modelled value: its value uses the moving average, its gradient the batch's own.
        value = kl / cfg.target_values + multiplier * constraint_ma
        surrogate = kl / cfg.target_values + multiplier * err
        torch.testing.assert_close(out.loss, value)
        torch.testing.assert_close(out.kl, kl.detach())
        torch.testing.assert_close(out.err, err.detach())
        torch.testing.assert_close(out.multiplier.item(), multiplier)
        torch.testing.assert_close(out.constraint_ma, constraint_ma)
        (got,) = torch.autograd.grad(out.loss, states)
        (want,) = torch.autograd.grad(surrogate, states)
        torch.testing.assert_close(got, want)
        assert torch.count_nonzero(got[~valid]) == 0
        multiplier = multiplier * math.exp(cfg.geco_step_size * constraint_ma.item())

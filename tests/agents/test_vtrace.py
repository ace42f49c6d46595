"""V-trace against a slow loop in the paper's notation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from agents import vtrace


def reference_vtrace(
    log_rhos: np.ndarray,
    discounts: np.ndarray,
    rewards: np.ndarray,
    values: np.ndarray,
    bootstrap_value: np.ndarray,
    rho_bar: float | None,
    pg_rho_bar: float | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Espeholt et al. 2018, eq. 1, summed term by term (n = T - s: every step left in the unroll).

    v_s = V(x_s) + sum_{t=s}^{s+n-1} gamma^{t-s} (prod_{i=s}^{t-1} c_i) delta_t V,
    delta_t V = rho_t (r_t + gamma V(x_{t+1}) - V(x_t)),
    with per-step discounts: gamma^{t-s} -> prod_{i=s}^{t-1} gamma_i, gamma -> gamma_t in delta_t V.
    The policy-gradient advantage is rho^pg_s (r_s + gamma_s v_{s+1} - V(x_s)), v_T = V(x_T).
    """
    T, B = log_rhos.shape
    pi_over_mu = np.exp(log_rhos)
    rho = pi_over_mu if rho_bar is None else np.minimum(rho_bar, pi_over_mu)
    rho_pg = pi_over_mu if pg_rho_bar is None else np.minimum(pg_rho_bar, pi_over_mu)
    c = np.minimum(1.0, pi_over_mu)
    V = np.concatenate([values, bootstrap_value[None]], axis=0)  # V(x_0) .. V(x_T)
    vs = np.zeros((T + 1, B))
    vs[T] = V[T]
    advantages = np.zeros((T, B))
    for b in range(B):
        for s in range(T):
            v_s = V[s, b]
            for t in range(s, T):
                gamma_power = np.prod(discounts[s:t, b])  # empty product = 1
                c_product = np.prod(c[s:t, b])
                delta_t = rho[t, b] * (rewards[t, b] + discounts[t, b] * V[t + 1, b] - V[t, b])
                v_s += gamma_power * c_product * delta_t
            vs[s, b] = v_s
        for s in range(T):
            advantages[s, b] = rho_pg[s, b] * (rewards[s, b] + discounts[s, b] * vs[s + 1, b] - V[s, b])
    return vs[:T], advantages


def random_unroll(T: int, B: int, seed: int, dtype: torch.dtype = torch.float64) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return {
        "log_rhos": torch.randn(T, B, generator=gen, dtype=dtype),  # about a third of rho > 1: clipping is active
        "discounts": 0.99 * (torch.rand(T, B, generator=gen) > 0.2).to(dtype),  # some episode ends
        "rewards": torch.randn(T, B, generator=gen, dtype=dtype),
        "values": torch.randn(T, B, generator=gen, dtype=dtype),
        "bootstrap_value": torch.randn(B, generator=gen, dtype=dtype),
    }


@pytest.mark.parametrize("T", [1, 2, 7, 20])
@pytest.mark.parametrize("B", [1, 4])
@pytest.mark.parametrize(("rho_bar", "pg_rho_bar"), [(1.0, 1.0), (1.5, 0.7), (None, None)])
def test_vtrace_matches_paper_reference(T: int, B: int, rho_bar: float | None, pg_rho_bar: float | None) -> None:
    inputs = random_unroll(T, B, seed=100 * T + B)
    if T * B >= 8:
        rhos = inputs["log_rhos"].exp()
        assert (rhos > 1).any() and (rhos < 1).any()
    out = vtrace.from_importance_weights(**inputs, clip_rho_threshold=rho_bar, clip_pg_rho_threshold=pg_rho_bar)
    ref_vs, ref_adv = reference_vtrace(
        **{k: v.numpy() for k, v in inputs.items()}, rho_bar=rho_bar, pg_rho_bar=pg_rho_bar
    )
    assert out.vs.shape == (T, B) and out.pg_advantages.shape == (T, B)
    np.testing.assert_allclose(out.vs.numpy(), ref_vs, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(out.pg_advantages.numpy(), ref_adv, rtol=1e-10, atol=1e-10)


def test_vtrace_float32_matches_reference() -> None:
    inputs = random_unroll(10, 3, seed=7, dtype=torch.float32)
    out = vtrace.from_importance_weights(**inputs)
    ref_vs, ref_adv = reference_vtrace(
        **{k: v.double().numpy() for k, v in inputs.items()}, rho_bar=1.0, pg_rho_bar=1.0
    )
    assert out.vs.dtype == torch.float32
    np.testing.assert_allclose(out.vs.numpy(), ref_vs, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out.pg_advantages.numpy(), ref_adv, rtol=1e-5, atol=1e-5)


def test_vtrace_on_policy_is_n_step_return() -> None:
    """With pi = mu (all weights 1) v_s is the discounted return to the end of the unroll, bootstrapped."""
    T, B, gamma = 6, 2, 0.9
    inputs = random_unroll(T, B, seed=3)
    inputs["log_rhos"] = torch.zeros(T, B, dtype=torch.float64)
    inputs["discounts"] = torch.full((T, B), gamma, dtype=torch.float64)
    out = vtrace.from_importance_weights(**inputs)
    for s in range(T):
        ret = (
            sum(gamma ** (t - s) * inputs["rewards"][t] for t in range(s, T))
            + gamma ** (T - s) * inputs["bootstrap_value"]
        )
        torch.testing.assert_close(out.vs[s], ret)


def test_vtrace_has_no_gradient() -> None:
    inputs = {k: v.requires_grad_() for k, v in random_unroll(4, 2, seed=1).items()}
    out = vtrace.from_importance_weights(**inputs)
    assert not out.vs.requires_grad and not out.pg_advantages.requires_grad


def test_vtrace_rejects_mismatched_shapes() -> None:
    inputs = random_unroll(4, 2, seed=1)
    inputs["bootstrap_value"] = torch.zeros(3, dtype=torch.float64)
    with pytest.raises(ValueError, match="bootstrap_value"):
        vtrace.from_importance_weights(**inputs)


@pytest.mark.parametrize("B", [1, 3])
def test_from_logits_equals_from_importance_weights(B: int) -> None:
    torch.manual_seed(0)
    T, A = 5, 26
    behaviour_logits, target_logits = torch.randn(T, B, A), torch.randn(T, B, A, requires_grad=True)
    actions = torch.randint(A, (T, B))
    rest = {k: v.float() for k, v in random_unroll(T, B, seed=2).items() if k != "log_rhos"}
    out = vtrace.from_logits(behaviour_logits, target_logits, actions, **rest)
    target_lp = F.log_softmax(target_logits, -1).gather(-1, actions[..., None])[..., 0]
    behaviour_lp = F.log_softmax(behaviour_logits, -1).gather(-1, actions[..., None])[..., 0]
    torch.testing.assert_close(out.target_action_log_probs, target_lp)
    torch.testing.assert_close(out.behaviour_action_log_probs, behaviour_lp)
    torch.testing.assert_close(out.log_rhos, (target_lp - behaviour_lp).detach())
    direct = vtrace.from_importance_weights(out.log_rhos, **rest)
    torch.testing.assert_close(out.vs, direct.vs)
    torch.testing.assert_close(out.pg_advantages, direct.pg_advantages)
    assert out.target_action_log_probs.requires_grad and not out.log_rhos.requires_grad

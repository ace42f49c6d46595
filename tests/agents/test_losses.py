"""The IMPALA losses: each term's value and gradient against a direct computation, and their weighted total."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from agents import losses, vtrace

pytestmark = pytest.mark.usefixtures("one_thread")


def test_policy_gradient_loss_value_and_gradient() -> None:
    torch.manual_seed(0)
    T, B, A = 4, 3, 26
    logits = torch.randn(T, B, A, requires_grad=True)
    actions = torch.randint(A, (T, B))
    advantages = torch.randn(T, B, requires_grad=True)
    loss = losses.compute_policy_gradient_loss(logits, actions, advantages)
    log_pi_a = F.log_softmax(logits, -1).gather(-1, actions[..., None])[..., 0]
    torch.testing.assert_close(loss, -(log_pi_a * advantages).sum())
    loss.backward()
    analytic = (F.softmax(logits, -1) - F.one_hot(actions, A).float()) * advantages[..., None]
    torch.testing.assert_close(logits.grad, analytic.detach())
    assert advantages.grad is None  # the advantages are constants


def test_baseline_loss_value_and_gradient() -> None:
    torch.manual_seed(0)
    advantages = torch.randn(5, 2, requires_grad=True)
    loss = losses.compute_baseline_loss(advantages)
    torch.testing.assert_close(loss, 0.5 * (advantages.detach() ** 2).sum())  # a sum over T x B, not a mean
    loss.backward()
    torch.testing.assert_close(advantages.grad, advantages.detach())


def test_entropy_loss_value_and_gradient() -> None:
    T, B, A = 3, 2, 26
    uniform = torch.zeros(T, B, A, requires_grad=True)
    torch.testing.assert_close(losses.policy_entropy(uniform), torch.full((T, B), math.log(A)))
    loss = losses.compute_entropy_loss(uniform)
    torch.testing.assert_close(loss, torch.tensor(-T * B * math.log(A)))
    loss.backward()
    torch.testing.assert_close(uniform.grad, torch.zeros(T, B, A))  # maximal entropy: a stationary point

    torch.manual_seed(1)
    logits = torch.randn(T, B, A, requires_grad=True)
    losses.compute_entropy_loss(logits).backward()
    pi = F.softmax(logits, -1).detach()
    entropy = -(pi * pi.log()).sum(-1, keepdim=True)
    torch.testing.assert_close(logits.grad, pi * (pi.log() + entropy))


def test_impala_loss_combines_the_terms() -> None:
    torch.manual_seed(0)
    T, B, A = 6, 2, 26
    logits = torch.randn(T, B, A, requires_grad=True)
    values = torch.randn(T, B, requires_grad=True)
    bootstrap = torch.randn(B, requires_grad=True)
    behaviour_logits = torch.randn(T, B, A)
    actions = torch.randint(A, (T, B))
    rewards = torch.randn(T, B)
    discounts = 0.99 * (torch.rand(T, B) > 0.3).float()
    out = losses.impala_loss(logits, values, bootstrap, behaviour_logits, actions, rewards, discounts)
    ref = vtrace.from_logits(behaviour_logits, logits, actions, discounts, rewards, values, bootstrap)
    pg = losses.compute_policy_gradient_loss(logits, actions, ref.pg_advantages)
    baseline = losses.compute_baseline_loss(ref.vs - values)
    entropy = losses.compute_entropy_loss(logits)
    torch.testing.assert_close(out["pg_loss"], pg)
    torch.testing.assert_close(out["baseline_loss"], baseline)
    torch.testing.assert_close(out["entropy_loss"], entropy)
    torch.testing.assert_close(out["total_loss"], pg + 0.5 * baseline + 3e-4 * entropy)
    out["total_loss"].backward()
    # the targets are constants: the value gradient is the baseline term's alone
    torch.testing.assert_close(values.grad, -0.5 * (ref.vs - values).detach())
    assert bootstrap.grad is None

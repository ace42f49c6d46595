"""Action-conditional CPC, CPC|A (Guo et al. 2018; paper, Section 4 "Auxiliary Predictive Losses", Appendix "Agents").

An MLP discriminator scores a simulated state ``s_t^k`` against a frame embedding: the
true future embedding ``z_{t+k}`` should score 1, embeddings from elsewhere in the batch 0,
under a binary cross-entropy.  Gradients reach both the simulation (and through it the
agent core) and the frame encoder.

Negatives (the paper contradicts itself, and its appendix "Negative sampling strategies
for CPC|A" compares same-trajectory with any-trajectory negatives, neither beating the LSTM
agent at QA): the default, ``"batch"``, draws each negative uniformly from all ``T x B``
embeddings of the batch except the positive itself, as the Appendix "Agents" text says
("random time points in the same batch of trajectories"); ``"other_trajectories"`` is the
main text's "other episodes in the minibatch"; ``"same_trajectory"`` the appendix's other arm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from agents.predictive.simulation import SimulationOutput, gather_time

NegativeSource = Literal["batch", "other_trajectories", "same_trajectory"]


@dataclass(frozen=True)
class CpcConfig:
    """The CPC|A discriminator and its negatives.

    The hidden layer has 512 units as the Appendix text says ("one hidden layer of 512 units,
    ReLU activations and a linear output of size 1"), not the table's 64: the text describes
    the whole MLP and follows Guo et al.'s architecture, which the paper says it replicates.
    """

    state_dim: int = 256
    """Size of the simulated state ``s_t^k`` (the simulation LSTM's units)."""
    embedding_dim: int = 500
    """Size of the frame embedding ``z`` (the encoder's output)."""
    hidden: int = 512
    """Units of the discriminator's single ReLU hidden layer."""
    num_negatives: int = 4
    """Negative embeddings scored per positive (the paper gives no number; Sample Factory's CPC|A uses 20)."""
    negatives: NegativeSource = "batch"
    """Where negatives come from: any time and trajectory, other trajectories only, or the same trajectory."""

    def __post_init__(self) -> None:
        for name in ("state_dim", "embedding_dim", "hidden", "num_negatives"):
            if getattr(self, name) < 1:
                raise ValueError(f"CpcConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.negatives not in ("batch", "other_trajectories", "same_trajectory"):
            raise ValueError(f"unknown negative source {self.negatives!r}")


def sample_negatives(
    target_time: Tensor, steps: int, cfg: CpcConfig, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor]:
    """Time and trajectory indices of negatives, each ``[N, M, B]``, for positives at ``target_time`` ``[M, B]``.

    A negative never is the positive ``(t + k, b)`` itself.
    """
    m, batch = target_time.shape
    device = target_time.device
    shape = (cfg.num_negatives, m, batch)
    column = torch.arange(batch, device=device).expand(shape)
    if cfg.negatives == "same_trajectory":
        if steps < 2:
            raise ValueError("same-trajectory negatives need an unroll of at least 2 steps")
        draw = torch.randint(steps - 1, shape, generator=generator, device=device)
        return draw + (draw >= target_time), column
    if cfg.negatives == "other_trajectories":
        if batch < 2:
            raise ValueError("negatives from other trajectories need a batch of at least 2")
        shift = 1 + torch.randint(batch - 1, shape, generator=generator, device=device)
        return torch.randint(steps, shape, generator=generator, device=device), (column + shift) % batch
    if steps * batch < 2:
        raise ValueError("a batch of one frame has no negatives")
    positive = target_time * batch + column[0]  # [M, B] flat index t * B + b
    draw = torch.randint(steps * batch - 1, shape, generator=generator, device=device)
    flat = draw + (draw >= positive)
    return flat // batch, flat % batch


def cpca_loss(positive_logits: Tensor, negative_logits: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Binary cross-entropy of the discriminator and its balanced accuracy.

    ``positive_logits`` ``[M, B]``, ``negative_logits`` ``[N, M, B]``, ``valid`` ``[M, B]``.  Per
    valid prediction the loss is ``-log sigmoid(l+) - mean_n log(1 - sigmoid(l-_n))``, so positives
    and negatives weigh the same whatever N; both it and the accuracy (half the positives'
    accuracy, half the negatives') are means over valid predictions (0 when none is valid).
    """
    weight = valid.to(positive_logits.dtype)
    count = weight.sum().clamp(min=1.0)
    per_prediction = F.softplus(-positive_logits) + F.softplus(negative_logits).mean(0)  # [M, B]
    loss = (per_prediction * weight).sum() / count
    with torch.no_grad():
        correct = 0.5 * (positive_logits > 0).to(weight.dtype) + 0.5 * (negative_logits < 0).to(weight.dtype).mean(0)
        accuracy = (correct * weight).sum() / count
    return loss, accuracy


class CpcDiscriminator(nn.Module):
    """MLP on the concatenation ``[s_t^k, z]``: one ReLU hidden layer and a single logit.

    The first layer is stored as its two blocks, ``W [s; z] = W_s s + W_z z``, so that every frame
    embedding of a batch is projected once and shared by the positive and negative pairs it is in.
    """

    def __init__(self, cfg: CpcConfig) -> None:
        super().__init__()
        self.state_in = nn.Linear(cfg.state_dim, cfg.hidden)
        self.embedding_in = nn.Linear(cfg.embedding_dim, cfg.hidden, bias=False)
        self.out = nn.Linear(cfg.hidden, 1)

    def score(self, projected_states: Tensor, projected_embeddings: Tensor) -> Tensor:
        """Logits ``[...]`` from first-layer projections ``[..., hidden]`` of states and embeddings."""
        return self.out(F.relu(projected_states + projected_embeddings)).squeeze(-1)

    def forward(self, states: Tensor, embeddings: Tensor) -> Tensor:
        """Logits ``[...]`` for states ``[..., state_dim]`` and embeddings ``[..., embedding_dim]`` (broadcast)."""
        return self.score(self.state_in(states), self.embedding_in(embeddings))


class CpcA(nn.Module):
    """The CPC|A head: discriminator, negative sampling and loss over a simulation's predictions."""

    def __init__(self, cfg: CpcConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or CpcConfig()
        self.discriminator = CpcDiscriminator(self.cfg)

    def forward(
        self, sim: SimulationOutput, embeddings: Tensor, generator: torch.Generator | None = None
    ) -> tuple[Tensor, Tensor]:
        """Loss and accuracy for simulated states ``sim.states`` ``[M, B, H]`` and embeddings ``[T, B, E]``."""
        disc = self.discriminator
        projected = disc.embedding_in(embeddings)  # [T, B, hidden]
        states = disc.state_in(sim.states)  # [M, B, hidden]
        neg_time, neg_column = sample_negatives(sim.target_time, embeddings.shape[0], self.cfg, generator)
        positive_logits = disc.score(states, gather_time(projected, sim.target_time))  # [M, B]
        negative_logits = disc.score(states.unsqueeze(0), projected[neg_time, neg_column])  # [N, M, B]
        return cpca_loss(positive_logits, negative_logits, sim.valid)

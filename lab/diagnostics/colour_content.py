"""A predictive loss that does not have to place anything: the colours a future frame will hold.

Not in the paper; an offline diagnostic for issue 31.  SimCore's prior must put an object it remembers at the right
pixels of ``x_{t+k}`` to gain from remembering it, and in the offline runs it never does: with the remembered
objects' pixels weighted 31 times (``--remembered-weight 30``) the posterior models them (MSE 0.020) and the prior,
from this room's state, predicts them no better than from another room's (docs/results/simcore_memory).  This head
asks for *what* will be seen, not *where*: from the same simulation network's state ``s_t^k`` (the agent state at
``t`` unrolled on the actions ``a_t .. a_{t+k-1}``, :mod:`agents.predictive.simulation`), an MLP predicts the colour
histogram of ``x_{t+k}``.

The histogram is computed from the frame's pixels alone (no segmentation), weighted by chroma: each pixel's
chroma ``c = max(r, g, b) - min(r, g, b)`` is shared among the ``bins ** 3`` RGB cells (each value between the two
nearest of ``bins`` evenly spaced centres per channel, triangular weights), and its ``1 - c`` goes to one grey cell,
so the cells sum to 1 per frame.  The grey room (chroma ~0.035) fills the grey cell, ~95% of the mass; coloured
objects (chroma ~0.4) fill the others.  (Without the chroma weight the walls' shading spreads over ten cells and
the loss is about the agent's pose: copying frame t then scores worse than the mean histogram at 16 steps.)  On 64
held-out rooms the episode's own mean histogram scores 0.014 against the all-rooms mean's 0.021: knowing which
colours this room holds saves a third of the loss.  The loss is the squared Hellinger distance
``sum (sqrt p - sqrt q)^2`` between the target ``p`` and the predicted ``q = softmax(logits)``: the square root
raises a cell that holds 1% of the frame to 0.1, so an object's colour is not drowned by the grey.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from agents.nets import frames_to_float
from agents.predictive.simulation import SimulationConfig, SimulationNetwork, gather_time


@dataclass(frozen=True)
class ColourContentConfig:
    """The histogram and the MLP that predicts it."""

    bins: int = 4
    """Centres per colour channel (``bins ** 3`` colour cells and a grey one)."""
    hidden: int = 256
    """Units of the MLP's hidden layer."""
    pool: int = 2
    """Average-pooling factor applied to the target frames before their histogram (cost; 1: every pixel)."""

    def __post_init__(self) -> None:
        if self.bins < 2 or self.hidden < 1 or self.pool < 1:
            raise ValueError(f"ColourContentConfig needs bins >= 2, hidden >= 1, pool >= 1, got {self}")


def colour_histogram(frames: Tensor, bins: int) -> Tensor:
    """Chroma-weighted soft RGB histograms of ``frames`` ``[N, 3, H, W]`` in [0, 1] -> ``[N, bins ** 3 + 1]`` (the
    last cell: grey, each pixel's ``1 - chroma``), each summing to 1."""
    centres = torch.linspace(0.0, 1.0, bins, device=frames.device, dtype=frames.dtype)
    chroma = (frames.max(1).values - frames.min(1).values).flatten(1)  # [N, P]
    # [N, 3, P, bins]: each value's weight on each centre of its channel (two neighbours, summing to 1)
    weight = (1.0 - (frames.flatten(2).unsqueeze(-1) - centres).abs() * (bins - 1)).clamp(min=0.0)
    r, g, b = weight.unbind(1)  # [N, P, bins] each
    joint = torch.einsum("np,npi,npj,npk->nijk", chroma, r, g, b).flatten(1)  # summed over pixels
    grey = (1.0 - chroma).sum(1, keepdim=True)
    return torch.cat([joint, grey], 1) / chroma.shape[1]


def hellinger(target: Tensor, logits: Tensor) -> Tensor:
    """Squared Hellinger distance between histograms ``target`` and ``softmax(logits)``, per row ``[N]``."""
    eps = 1e-8
    return (target.clamp(min=0).add(eps).sqrt() - F.softmax(logits, -1).add(eps).sqrt()).pow(2).sum(-1)


class ColourContentLoss(nn.Module):
    """The simulation network and an MLP from ``s_t^k`` to the colour histogram of ``x_{t+k}``."""

    def __init__(self, simulation: SimulationConfig, cfg: ColourContentConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or ColourContentConfig()
        self.simulation = SimulationNetwork(simulation)
        cells = self.cfg.bins**3 + 1
        self.head = nn.Sequential(
            nn.Linear(simulation.hidden, self.cfg.hidden), nn.ReLU(), nn.Linear(self.cfg.hidden, cells)
        )

    def histograms(self, rgb: Tensor, time: Tensor) -> Tensor:
        """The colour histograms of the frames ``rgb`` ``[T, B, H, W, 3]`` uint8 at ``time`` ``[M, B]`` -> ``[M * B,
        bins ** 3 + 1]`` (no gradient: targets)."""
        with torch.no_grad():
            frames = frames_to_float(gather_time(rgb, time))  # [M * B, 3, H, W]
            if self.cfg.pool > 1:
                frames = F.avg_pool2d(frames, self.cfg.pool)
            return colour_histogram(frames, self.cfg.bins)

    def predict(self, states, actions: Tensor, notdone: Tensor, rgb: Tensor) -> tuple[Tensor, dict[str, float]]:
        """The agent's per-step ``states`` (as :class:`~agents.predictive.simulation.SimulationNetwork` takes them)
        simulated on ``actions``, and the frames ``rgb`` ``[T, B, H, W, 3]`` uint8 they reach: the mean squared
        Hellinger distance over valid predictions and what to log (it, and the same with the histogram of frame
        ``t`` as the prediction: what copying the present would score)."""
        sim = self.simulation(states, actions, notdone)
        target, present = self.histograms(rgb, sim.target_time), self.histograms(rgb, sim.start)
        logits = self.head(sim.states.reshape(target.shape[0], -1))
        valid = sim.valid.reshape(-1).to(logits.dtype)
        count = valid.sum().clamp(min=1.0)
        loss = (hellinger(target, logits) * valid).sum() / count
        copy = (hellinger(target, present.clamp(min=1e-8).log()) * valid).sum() / count
        return loss, {"colour_hellinger": float(loss.detach()), "colour_copy_hellinger": float(copy)}

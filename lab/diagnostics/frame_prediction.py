"""A deterministic frame decoder: pixel pressure on the network without SimCore's posterior (issue 31, shape).

Not in the paper; an offline diagnostic.  No objective tried offline or in RL lifts a linear read of the frame
embedding's shape above the untrained encoder's (docs/notes/2026-12-25-shape-lost-in-the-encoder.md), SimCore's
chroma-weighted likelihood included, at 24x18 and at 48x36.  SimCore's ConvDRAW has a posterior that sees its
target: whatever the state does not say about a silhouette, the posterior can carry for a few nats, so the state is
asked for little.  This head has no such bypass: a small transposed-conv decoder maps a vector to the whole frame,
and its squared error (coloured pixels counted ``1 + chroma_weight`` times, as SimCore's
:func:`~agents.predictive.simcore.chroma_weights`) goes back into the network.  Two sources:

- ``"simulation"``: the simulation network's ``s_t^k`` (the agent state at ``t`` unrolled on the actions ``a_t ..
  a_{t+k-1}``, :mod:`agents.predictive.simulation`) predicts ``x_{t+k}``: SimCore's question, answered by the mean;
- ``"embedding"``: the frame embedding ``z_t`` reconstructs ``x_t`` (an autoencoder): the most direct pixel
  pressure on the encoder.  If even this does not teach the encoder shape, no pixel loss of the frame will.

A deterministic decoder predicts the mean of what may come, so its far predictions are blurred; it asks the state
for what it can know, which is the point of the check.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from agents.nets import frames_to_float
from agents.predictive.simcore import CHROMA_THRESHOLD, chroma_weights
from agents.predictive.simulation import SimulationConfig, SimulationNetwork, gather_time

SOURCES = ("simulation", "embedding")


@dataclass(frozen=True)
class FramePredictionConfig:
    """What the decoder reads, the frames it draws and how their error is weighted."""

    source: str = "simulation"
    """``simulation``: ``s_t^k`` predicts ``x_{t+k}``; ``embedding``: ``z_t`` reconstructs ``x_t``."""
    chroma_weight: float = 10.0
    """Coloured pixels (chroma >= :data:`~agents.predictive.simcore.CHROMA_THRESHOLD`) count ``1 + chroma_weight``
    times a grey one's; 0: every pixel alike."""
    edge_weight: float = 0.0
    """Pixels on a silhouette's edge (coloured with a grey 8-neighbour, or grey with a coloured one: the chroma
    mask's dilation minus its erosion) count ``edge_weight`` more, on top of ``chroma_weight``: a silhouette is a
    few pixels of a blob's error, and its edge is where two shapes of one colour differ."""
    channels: int = 64
    """Channels of the decoder's coarsest grid (a quarter of the frame's height and width)."""
    frame_height: int = 36
    frame_width: int = 48

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"FramePredictionConfig.source must be one of {SOURCES}, got {self.source!r}")
        if not self.chroma_weight >= 0:
            raise ValueError(f"FramePredictionConfig.chroma_weight must be >= 0, got {self.chroma_weight}")
        if not self.edge_weight >= 0:
            raise ValueError(f"FramePredictionConfig.edge_weight must be >= 0, got {self.edge_weight}")
        if self.channels < 1:
            raise ValueError(f"FramePredictionConfig.channels must be >= 1, got {self.channels}")
        if self.frame_height % 4 or self.frame_width % 4:
            raise ValueError(f"the decoder upsamples x4: frame {self.frame_width}x{self.frame_height} must divide by 4")


class FrameDecoder(nn.Module):
    """A vector ``[N, D]`` -> a frame ``[N, 3, H, W]`` in (0, 1): a linear map to a grid a quarter of the frame's
    size, then two stride-2 transposed convolutions."""

    def __init__(self, in_dim: int, cfg: FramePredictionConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.grid = (cfg.channels, cfg.frame_height // 4, cfg.frame_width // 4)
        c = cfg.channels
        self.project = nn.Linear(in_dim, c * self.grid[1] * self.grid[2])
        self.up = nn.Sequential(
            nn.ReLU(),
            nn.ConvTranspose2d(c, c // 2 or 1, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(c // 2 or 1, 3, 4, stride=2, padding=1),
        )

    def forward(self, x: Tensor) -> Tensor:
        return torch.sigmoid(self.up(self.project(x).view(-1, *self.grid)))


def silhouette_edges(frames: Tensor) -> Tensor:
    """``[N, H, W]`` bool: pixels of ``frames`` ``[N, 3, H, W]`` on the edge of the chroma mask (coloured pixels,
    :data:`~agents.predictive.simcore.CHROMA_THRESHOLD`): its 3x3 dilation minus its 3x3 erosion."""
    chroma = frames.max(1).values - frames.min(1).values
    mask = (chroma >= CHROMA_THRESHOLD).to(frames.dtype).unsqueeze(1)
    dilated = F.max_pool2d(mask, 3, stride=1, padding=1)
    eroded = -F.max_pool2d(-mask, 3, stride=1, padding=1)
    return (dilated - eroded).squeeze(1) > 0


def pixel_weights(target: Tensor, chroma_weight: float, edge_weight: float = 0.0) -> Tensor:
    """``[N, H, W]``: the :func:`chroma_weights` of ``target`` ``[N, 3, H, W]``, plus ``edge_weight`` on its
    :func:`silhouette_edges`."""
    weight = chroma_weights(target, chroma_weight)
    if edge_weight:
        weight = weight + edge_weight * silhouette_edges(target).to(weight.dtype)
    return weight


def _weighted_mean(prediction: Tensor, target: Tensor, weight: Tensor) -> Tensor:
    err = (prediction - target).pow(2).sum(1)  # [N, H, W]
    return (err * weight).flatten(1).sum(1) / weight.flatten(1).sum(1)


def weighted_error(prediction: Tensor, target: Tensor, chroma_weight: float, edge_weight: float = 0.0) -> Tensor:
    """Per-frame weighted mean squared error ``[N]`` of ``prediction`` against ``target`` (both ``[N, 3, H, W]``):
    each pixel's error summed over channels, times its :func:`pixel_weights`, averaged over pixels with the
    weights' mean (so a frame with more coloured pixels does not count for more)."""
    return _weighted_mean(prediction, target, pixel_weights(target, chroma_weight, edge_weight))


class FramePredictionLoss(nn.Module):
    """The simulation network (``source="simulation"``) and a :class:`FrameDecoder` trained on the frames."""

    def __init__(
        self, simulation: SimulationConfig, cfg: FramePredictionConfig | None = None, embedding_dim: int = 256
    ) -> None:
        super().__init__()
        self.cfg = cfg or FramePredictionConfig()
        if self.cfg.source == "simulation":
            self.simulation: SimulationNetwork | None = SimulationNetwork(simulation)
            in_dim = simulation.hidden
        else:
            self.simulation = None
            in_dim = embedding_dim
        self.decoder = FrameDecoder(in_dim, self.cfg)
        self.predictions = simulation.predictions_per_trajectory  # the embedding source draws as many frames

    def _targets(self, rgb: Tensor, time: Tensor) -> Tensor:
        frames = frames_to_float(gather_time(rgb, time))  # [M * B, 3, H, W]
        if frames.shape[-2:] != (self.cfg.frame_height, self.cfg.frame_width):
            raise ValueError(
                f"the decoder draws {self.cfg.frame_width}x{self.cfg.frame_height} frames, the episodes hold "
                f"{frames.shape[-1]}x{frames.shape[-2]}"
            )
        return frames

    def predict(
        self, states, actions: Tensor, notdone: Tensor, rgb: Tensor, embeddings: Tensor
    ) -> tuple[Tensor, dict[str, float]]:
        """The agent's per-step ``states``, the ``actions`` ``[T, B]``, ``notdone`` ``[T, B]``, frames ``rgb``
        ``[T, B, H, W, 3]`` uint8 and embeddings ``[T, B, E]`` of an unroll: the mean weighted error over valid
        predictions and what to log (it, and with frame ``t`` itself as the prediction: copying the present)."""
        if self.simulation is not None:
            sim = self.simulation(states, actions, notdone)
            source, start, time = sim.states.reshape(-1, sim.states.shape[-1]), sim.start, sim.target_time
            valid = sim.valid.reshape(-1).to(source.dtype)
        else:
            t, b = embeddings.shape[:2]
            time = torch.rand(t, b).argsort(0)[: min(t, self.predictions)]  # [M, B]: distinct steps per episode
            start = time
            source = gather_time(embeddings, time).reshape(-1, embeddings.shape[-1])
            valid = torch.ones(source.shape[0], dtype=source.dtype)
        with torch.no_grad():
            target = self._targets(rgb, time)
            weight = pixel_weights(target, self.cfg.chroma_weight, self.cfg.edge_weight)
        count = valid.sum().clamp(min=1.0)
        loss = (_weighted_mean(self.decoder(source), target, weight) * valid).sum() / count
        copy = 0.0  # the embedding source draws x_t from z_t: frame t is its target
        if self.simulation is not None:
            with torch.no_grad():
                copy = float((_weighted_mean(self._targets(rgb, start), target, weight) * valid).sum() / count)
        return loss, {"frame_error": float(loss.detach()), "frame_copy_error": copy}

"""The perception stage of the supervised ceiling: the agent's encoder taught to name what is in view.

End to end, the QA loss teaches the encoder colour but not shape within a CPU-hour: an update unrolls 16 rooms
of 50 frames for about 27 shape answers (a room has ~1.7 objects whose colour names them), and a linear read of
the frame embedding stays at its initial shape accuracy (0.35) while the perception diagnostic's direct labels
reach 0.8 in 500 updates of 128 frames (docs/notes/2026-12-16-supervised-shape-review.md).  This stage gives the
supervised tool that encoder: the colour and shape of the most visible object in each frame of its own training
episodes (labels from the segmentation render: privileged, never an input), two linear heads on the embedding the
core reads (after its LayerNorm), Adam on the sum of the two cross-entropies.  :mod:`lab.diagnostics.perception`
measures the same on posed frames of fresh rooms; this one reuses the frames already in memory.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.nets import LSTMAgent, encoder_parameters  # re-exported: the lab tools import it from here
from env.catalog import COLORS
from env.config import EnvConfig
from env.questions.seen import SEEN_PIXELS
from lab.diagnostics.episodes import Episodes


def largest_object_labels(
    episodes: Episodes, env_cfg: EnvConfig, min_pixels: int = SEEN_PIXELS
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The frames whose most visible object has ``min_pixels`` visible pixels: ``(episode, step, colour id,
    shape id)`` of each (ids index :data:`env.catalog.COLORS` and ``env_cfg.shape_kinds``)."""
    if episodes.pixels is None:
        raise ValueError("the episodes carry no visible pixels: collect them with visibility=True")
    largest = episodes.pixels.argmax(-1)  # [N, T]
    episode, step = np.nonzero(episodes.pixels.max(-1) >= min_pixels)
    shapes = {s: i for i, s in enumerate(env_cfg.shape_kinds)}
    named = [episodes.objects[e][largest[e, t]] for e, t in zip(episode, step, strict=True)]
    colour = np.array([COLORS.index(o.color) for o in named], np.int64)
    shape = np.array([shapes[o.shape] for o in named], np.int64)
    return episode, step, colour, shape


def _frames(episodes: Episodes, episode: np.ndarray, step: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(episodes.frames[episode, step])  # [n, H, W, 3] uint8


def _embed(agent: LSTMAgent, frames: torch.Tensor) -> torch.Tensor:
    z = agent.frame_features(frames)  # [n, E]
    return z if agent.embedding_norm is None else agent.embedding_norm(z)


@torch.no_grad()
def _accuracy(agent: LSTMAgent, heads: nn.Linear, episodes: Episodes, labels: tuple[np.ndarray, ...]) -> dict:
    episode, step, colour, shape = labels
    hits_c, hits_s = [], []
    for chunk in np.array_split(np.arange(len(episode)), max(1, len(episode) // 512)):
        logits = heads(_embed(agent, _frames(episodes, episode[chunk], step[chunk])))
        hits_c.append(logits[:, : len(COLORS)].argmax(-1).numpy() == colour[chunk])
        hits_s.append(logits[:, len(COLORS) :].argmax(-1).numpy() == shape[chunk])
    return {"color": float(np.concatenate(hits_c).mean()), "shape": float(np.concatenate(hits_s).mean())}


def pretrain_encoder(
    agent: LSTMAgent,
    env_cfg: EnvConfig,
    train: Episodes,
    test: Episodes,
    updates: int,
    *,
    learning_rate: float = 1e-3,
    batch_size: int = 128,
    seed: int = 0,
    test_frames: int = 4096,
    joint: bool = False,
) -> dict[str, Any]:
    """Train ``agent``'s encoder (and its embedding LayerNorm) for ``updates`` Adam steps on the most visible
    object's colour and shape in ``train``'s frames; returns the heads' accuracy on (at most ``test_frames``)
    frames of ``test`` and the frame counts.  The heads are dropped.

    ``joint`` adds a third linear head on the (colour, shape) pair, one class per combination: the embedding must
    then hold features of the conjunction ("a red football"), not only a colour part and a shape part side by side.
    A core that sums what it sees into its cell keeps which colour went with which shape only from such features."""
    labels = largest_object_labels(train, env_cfg)
    held_out = tuple(a[:test_frames] for a in largest_object_labels(test, env_cfg))
    if len(labels[0]) == 0:
        raise ValueError("no training frame shows an object: collect more or longer episodes")
    generator = torch.Generator().manual_seed(seed)
    n_shapes = len(env_cfg.shape_kinds)
    heads = nn.Linear(agent.cfg.embedding_size, len(COLORS) + n_shapes)
    pair_head = nn.Linear(agent.cfg.embedding_size, len(COLORS) * n_shapes) if joint else None
    with torch.no_grad():  # a seeded initialisation that leaves torch's global stream alone
        bound = 1 / agent.cfg.embedding_size**0.5
        for head in (heads, pair_head):
            if head is not None:
                head.weight.uniform_(-bound, bound, generator=generator)
                head.bias.zero_()
    extra = [] if pair_head is None else list(pair_head.parameters())
    opt = torch.optim.Adam(encoder_parameters(agent) + list(heads.parameters()) + extra, lr=learning_rate)
    rng = np.random.default_rng([seed, 7])
    for _ in range(updates):
        pick = rng.choice(len(labels[0]), batch_size)
        z = _embed(agent, _frames(train, labels[0][pick], labels[1][pick]))
        logits = heads(z)
        colour, shape = (torch.from_numpy(a[pick]) for a in labels[2:])
        loss = F.cross_entropy(logits[:, : len(COLORS)], colour) + F.cross_entropy(logits[:, len(COLORS) :], shape)
        if pair_head is not None:
            loss = loss + F.cross_entropy(pair_head(z), colour * n_shapes + shape)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return {
        "updates": updates,
        "train_frames": len(labels[0]),
        "test_frames": len(held_out[0]),
        "held_out": _accuracy(agent, heads, test, held_out),
        "final_loss": float(loss.detach()) if updates else None,
    }

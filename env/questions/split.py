"""The compositional split of ``shape`` questions (paper, Section 5.2 "Compositional Generalization").

The 500 <colour, shape> pairs are partitioned into disjoint train and test sets.
Rule: shuffle the shapes and the colours with ``seed``; the shape at shuffled
position ``p`` is held out with the ``holdout`` colours at shuffled positions
``p, p + 1, ..., p + holdout - 1`` (mod 10).  So every shape is held out with
exactly ``holdout`` colours and seen in training with the other ``10 - holdout``,
and every colour is held out with exactly ``5 * holdout`` shapes (50 shapes fall
in 10 residue classes of 5) and seen in training with the rest.  The default
``holdout = 2`` holds out 100 pairs (20 %).

The split filters ``shape`` questions only, as in the paper: a training QA pair
"What shape is the <colour> object? <shape>" never names a test pair.  A probe for
this experiment is trained on ``shape`` questions alone, since other levels
("What is the color of the <shape>?") would show the held-out combinations.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from env.catalog import COLORS
from env.shapes import PAPER_ORDER as SHAPES

SPLITS: tuple[str, ...] = ("all", "train", "test")

Pair = tuple[str, str]


@dataclass(frozen=True)
class CompositionalSplit:
    """Disjoint train and test sets of <colour, shape> pairs."""

    train: frozenset[Pair]
    """Pairs whose ``shape`` questions the probe is trained on."""
    test: frozenset[Pair]
    """Held-out pairs, asked only at test time."""

    def allowed(self, split: str) -> frozenset[Pair] | None:
        """The pairs a ``shape`` question may name under ``split`` (``None``: every pair)."""
        if split == "all":
            return None
        if split == "train":
            return self.train
        if split == "test":
            return self.test
        raise ValueError(f"unknown split {split!r}; choose one of {SPLITS}")


@lru_cache(maxsize=16)
def compositional_split(seed: int = 0, holdout: int = 2) -> CompositionalSplit:
    """The seeded split described in the module docstring."""
    if not 1 <= holdout < len(COLORS):
        raise ValueError(f"holdout must be in 1..{len(COLORS) - 1}, got {holdout}")
    rng = np.random.default_rng(seed)
    shapes = [SHAPES[i] for i in rng.permutation(len(SHAPES))]
    colors = [COLORS[i] for i in rng.permutation(len(COLORS))]
    test = frozenset((colors[(p + m) % len(colors)], shape) for p, shape in enumerate(shapes) for m in range(holdout))
    every = frozenset((c, s) for c in COLORS for s in SHAPES)
    return CompositionalSplit(train=every - test, test=test)

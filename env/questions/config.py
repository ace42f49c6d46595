"""Typed configuration of the question suite (paper, Section 3 "Question-Answering Tasks", Table 1).

"Near" is a gap between footprint circles (``ObjectSpec.radius``), not a centre
distance, so that a bed and a small cushion side by side are near whatever their
sizes.  Both distances scale with the room's object extent ``object_scale`` (the
largest extent of a large object; :meth:`QuestionConfig.for_env`): near is a gap of
at most 1.5 extents (0.9 m with the ``paper`` preset's 0.6 m objects, which give the
defaults) and every other object of the asked kind must be at least 2.5 extents
away (1.5 m), so that no answer hinges on a few centimetres.  The room keeps at
least 0.5 m between objects for the agent to pass, so "near" leaves about half an
object extent on top of that passage; in ``paper`` rooms about 60 % of the objects
have a neighbour that near, in ``cpu`` rooms about 80 %.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from env.config import PRESETS, EnvConfig, canonical_shapes
from env.shapes import PAPER_ORDER as SHAPES

NEAR_EXTENTS = 1.5
FAR_EXTENTS = 2.5

#: Fewest objects per level's episodes (the paper: "between 2 and 20 objects, depending on the task").
#: Counting levels need more objects, or a count of 3 is too rare for the placement hook to find.
DEFAULT_MIN_OBJECTS: dict[str, int] = {
    "color": 2,
    "shape": 2,
    "count_shape": 12,
    "count_color": 6,
    "existence_shape": 2,
    "compare_n_color": 2,
    "compare_n_shape": 2,
    "near_color": 2,
    "near_shape": 2,
}


@dataclass(frozen=True)
class QuestionConfig:
    """What makes a question valid, and how episodes and the compositional split are drawn."""

    near_distance: float = round(NEAR_EXTENTS * PRESETS["paper"].room.object_scale, 6)
    """Largest gap between two objects' footprint circles for them to be "near", metres (1.5 extents)."""
    far_distance: float = round(FAR_EXTENTS * PRESETS["paper"].room.object_scale, 6)
    """Smallest gap to the anchor of every other object of the asked kind, metres (no answer hinges on cm)."""
    count_values: tuple[int, ...] = (0, 1, 2, 3)
    """Answers of the counting levels; a count outside them is not asked (4 values: Table 1's 200 and 40)."""
    min_objects: dict[str, int] = field(default_factory=lambda: dict(DEFAULT_MIN_OBJECTS))
    """Fewest objects in an episode of each level, raised into (and capped by) the room's own range."""
    split_seed: int = 0
    """Seed of the compositional split of <colour, shape> pairs (paper, Section 5.2)."""
    split_holdout: int = 2
    """Colours per shape whose <colour, shape> pair is held out for the compositional test."""
    shapes: tuple[str, ...] | None = None
    """Shapes the questions range over: the room's ``EnvConfig.shapes`` (``None``: the whole catalogue)."""

    def __post_init__(self) -> None:
        if not 0 <= self.near_distance < self.far_distance:
            raise ValueError(f"need 0 <= near_distance < far_distance, got {self.near_distance}, {self.far_distance}")
        if len(set(self.count_values)) != len(self.count_values) or min(self.count_values, default=-1) < 0:
            raise ValueError(f"count_values must be distinct non-negative integers, got {self.count_values}")
        unknown = sorted(set(self.min_objects) - set(DEFAULT_MIN_OBJECTS))
        if unknown:
            raise ValueError(f"unknown levels in min_objects: {unknown}; known: {list(DEFAULT_MIN_OBJECTS)}")
        if not 1 <= self.split_holdout < 10:
            raise ValueError(
                f"split_holdout must be in 1..9 (a shape keeps a training colour), got {self.split_holdout}"
            )

        if self.shapes is not None:
            object.__setattr__(self, "shapes", canonical_shapes(self.shapes, "QuestionConfig.shapes"))

    @property
    def shape_kinds(self) -> tuple[str, ...]:
        """The shapes questions range over (:attr:`shapes`, or the whole catalogue), in catalogue order."""
        return self.shapes if self.shapes is not None else tuple(SHAPES)

    @classmethod
    def for_env(cls, env_cfg: EnvConfig, **overrides: object) -> QuestionConfig:
        """The defaults with "near" and "far" scaled to the room's object extent (1.5 and 2.5 extents) and
        the room's shapes."""
        scale = env_cfg.room.object_scale
        near, far = round(NEAR_EXTENTS * scale, 6), round(FAR_EXTENTS * scale, 6)
        kwargs: dict[str, object] = {"near_distance": near, "far_distance": far, "shapes": env_cfg.shapes}
        kwargs.update(overrides)
        return replace(cls(), **kwargs)

    def object_range(self, level: str, env_cfg: EnvConfig) -> tuple[int, int]:
        """The (fewest, most) objects of an episode of ``level`` in rooms of ``env_cfg``."""
        hi = env_cfg.max_objects
        lo = min(max(env_cfg.min_objects, self.min_objects.get(level, 2)), hi)
        return lo, hi

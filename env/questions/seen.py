"""Which objects a question is about, and whether the agent saw them: the seen-object protocol.

A question can only be answered from what was in view.  ``question_objects`` names the objects a question
ranges over: the one object of an attribute question (``color``: the object of that shape; ``shape``: of that
colour), the anchor and every object of the asked kind for ``near`` questions, and every object of the room for
the room-wide levels (counting, existence, comparison: to know a count, every object must have been seen).
A question is *seen* when each of them had at least :data:`SEEN_PIXELS` visible pixels in some frame up to
the step it is asked at.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from env.scene import ObjectSpec

SEEN_PIXELS = 50  # an object counts as seen once this many of its pixels were visible in one frame
ATTRIBUTE_LEVELS = ("color", "shape")
NEAR_LEVELS = ("near_color", "near_shape")


def question_objects(level: str, slots: Sequence[str], objects: Sequence[ObjectSpec]) -> list[int]:
    """Indices into ``objects`` of the objects a question of ``level`` with ``slots`` ranges over."""
    if level == "color":
        return [i for i, o in enumerate(objects) if o.shape == slots[0]]
    if level == "shape":
        return [i for i, o in enumerate(objects) if o.color == slots[0]]
    if level in NEAR_LEVELS:
        kind, anchor = slots
        of_kind = (lambda o: o.shape == kind) if level == "near_color" else (lambda o: o.color == kind)
        return [i for i, o in enumerate(objects) if o.shape == anchor or of_kind(o)]
    return list(range(len(objects)))


def question_seen(
    level: str,
    slots: Sequence[str],
    objects: Sequence[ObjectSpec],
    best_pixels: np.ndarray | Sequence[int],
    threshold: int = SEEN_PIXELS,
) -> bool:
    """Whether every object the question ranges over had ``threshold`` visible pixels in some frame.

    ``best_pixels[i]`` is object i's largest visible-pixel count over the frames up to the question's step.
    """
    best = np.asarray(best_pixels)
    return all(int(best[i]) >= threshold for i in question_objects(level, slots, objects))

"""Every valid question-answer pair of a room (paper, Table 1: "QA pairs for all unambiguous
<shape, color> combinations"; Appendix "Object creation and placement").

A question is valid only where it has exactly one correct answer, CLEVR's
``filter_unique`` idea applied to each template:

- ``color`` / ``shape``: exactly one object of the named shape / colour.
- ``count_*``: the count is one of ``QuestionConfig.count_values``.
- Counting, existence and comparison of shapes range over the room's shapes,
  ``QuestionConfig.shape_kinds`` (a room of ``cpu10`` is never asked about a sofa).
- ``existence_shape``: always.
- ``compare_n_*``: at least one of the two kinds is in the room (0 = 0 is vacuous).
- ``near_*``: the anchor shape is unique; exactly one object of the asked kind
  (shape for ``near_color``, colour for ``near_shape``; the anchor excluded) is
  within ``near_distance`` of it, and every other one is beyond ``far_distance``.
  Distances are gaps between footprint circles: ``|p_a - p_b| - r_a - r_b``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from itertools import permutations

from env.catalog import COLORS
from env.questions.config import QuestionConfig
from env.questions.split import compositional_split
from env.questions.templates import LEVELS, NO, YES, Question, render
from env.questions.vocab import normalise
from env.scene import ObjectSpec
from env.shapes import PAPER_ORDER as SHAPES

Objects = Sequence[ObjectSpec]
AllowedPairs = frozenset[tuple[str, str]] | None


def footprint_gap(a: ObjectSpec, b: ObjectSpec) -> float:
    """Distance between the edges of two footprint circles, metres (negative if they overlap)."""
    dx, dy = a.position[0] - b.position[0], a.position[1] - b.position[1]
    return math.hypot(dx, dy) - (a.radius + b.radius)


def _question(level: str, slots: tuple[str, ...], answer: str) -> Question:
    return Question(level=level, text=render(level, slots), answer=answer, slots=slots)


def _attribute(objects: Objects, level: str, allowed: AllowedPairs) -> Iterator[Question]:
    by_shape = level == "color"
    counts = Counter(o.shape if by_shape else o.color for o in objects)
    for o in objects:
        key, answer = (o.shape, o.color) if by_shape else (o.color, o.shape)
        if counts[key] != 1:
            continue
        if not by_shape and allowed is not None and (o.color, o.shape) not in allowed:
            continue
        yield _question(level, (key,), answer)


def _count(objects: Objects, level: str, qcfg: QuestionConfig) -> Iterator[Question]:
    kinds = qcfg.shape_kinds if level == "count_shape" else COLORS
    counts = Counter(o.shape if level == "count_shape" else o.color for o in objects)
    for kind in kinds:
        if counts[kind] in qcfg.count_values:
            yield _question(level, (kind,), str(counts[kind]))


def _existence(objects: Objects, qcfg: QuestionConfig) -> Iterator[Question]:
    present = {o.shape for o in objects}
    for shape in qcfg.shape_kinds:
        yield _question("existence_shape", (shape,), YES if shape in present else NO)


def _compare(objects: Objects, level: str, qcfg: QuestionConfig) -> Iterator[Question]:
    by_shape = level == "compare_n_shape"
    counts = Counter(o.shape if by_shape else o.color for o in objects)
    for a, b in permutations(qcfg.shape_kinds if by_shape else COLORS, 2):
        if counts[a] or counts[b]:
            yield _question(level, (a, b), YES if counts[a] == counts[b] else NO)


def _near_referent(anchor: ObjectSpec, candidates: list[ObjectSpec], qcfg: QuestionConfig) -> ObjectSpec | None:
    """The one candidate near the anchor, if exactly one is and all others are far."""
    gaps = [footprint_gap(anchor, o) for o in candidates]
    near = [o for o, g in zip(candidates, gaps, strict=True) if g <= qcfg.near_distance]
    if len(near) != 1 or sum(g < qcfg.far_distance for g in gaps) != 1:
        return None
    return near[0]


def _near(objects: Objects, level: str, qcfg: QuestionConfig) -> Iterator[Question]:
    shape_counts = Counter(o.shape for o in objects)
    anchors = [o for o in objects if shape_counts[o.shape] == 1]
    by_shape = level == "near_color"  # near_color asks about a shape, near_shape about a colour
    for anchor in sorted(anchors, key=lambda o: SHAPES.index(o.shape)):
        others = [o for o in objects if o is not anchor]
        kinds = sorted({o.shape if by_shape else o.color for o in others}, key=(SHAPES if by_shape else COLORS).index)
        for kind in kinds:
            candidates = [o for o in others if (o.shape if by_shape else o.color) == kind]
            referent = _near_referent(anchor, candidates, qcfg)
            if referent is not None:
                answer = referent.color if by_shape else referent.shape
                yield _question(level, (kind, anchor.shape), answer)


def enumerate_level(
    objects: Objects, level: str, qcfg: QuestionConfig | None = None, allowed_pairs: AllowedPairs = None
) -> Iterator[Question]:
    """Every valid question of ``level`` in the room, in a fixed order.

    ``allowed_pairs`` (a compositional split's pairs) filters ``shape`` questions only.
    """
    qcfg = qcfg or QuestionConfig()
    generators: dict[str, Callable[[], Iterator[Question]]] = {
        "color": lambda: _attribute(objects, "color", None),
        "shape": lambda: _attribute(objects, "shape", allowed_pairs),
        "count_shape": lambda: _count(objects, "count_shape", qcfg),
        "count_color": lambda: _count(objects, "count_color", qcfg),
        "existence_shape": lambda: _existence(objects, qcfg),
        "compare_n_color": lambda: _compare(objects, "compare_n_color", qcfg),
        "compare_n_shape": lambda: _compare(objects, "compare_n_shape", qcfg),
        "near_color": lambda: _near(objects, "near_color", qcfg),
        "near_shape": lambda: _near(objects, "near_shape", qcfg),
    }
    if level not in generators:
        raise ValueError(f"unknown level {level!r}; known levels: {', '.join(LEVELS)}")
    return generators[level]()


def enumerate_questions(
    objects: Objects, qcfg: QuestionConfig | None = None, split: str = "all", levels: Sequence[str] = LEVELS
) -> list[Question]:
    """Every valid question-answer pair of every level in the room (the many-questions-per-room mode)."""
    qcfg = qcfg or QuestionConfig()
    allowed = compositional_split(qcfg.split_seed, qcfg.split_holdout).allowed(split)
    return [q for level in levels for q in enumerate_level(objects, level, qcfg, allowed)]


def match_question(
    text: str, objects: Objects, qcfg: QuestionConfig | None = None, split: str = "all"
) -> Question | None:
    """The valid question of the room that reads as ``text`` (case and punctuation ignored), if any.

    For a person typing a question: ``None`` means it is no template question, or it is
    ambiguous or outside the answer range in this room.
    """
    wanted = normalise(text)
    for question in enumerate_questions(objects, qcfg, split):
        if normalise(question.text) == wanted:
            return question
    return None

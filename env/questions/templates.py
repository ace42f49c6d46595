"""The paper's 9 question templates and their English (paper, Table 1 "QA task templates").

A template has slots (shape or colour names) and an answer set.  Its *template
space* is every filling of the slots times every answer, which gives Table 1's
sizes exactly: e.g. ``near_shape`` has 10 colours x 50 anchor shapes x 50 answer
shapes = 25000 pairs.  Some of those pairs can never be valid in a room (the
object "near the chair" is never itself a chair, since the anchor must be
unique): :func:`reachable_answers` says which answers a question can have.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from itertools import permutations

from env.catalog import COLORS
from env.shapes import PAPER_ORDER as SHAPES

#: Level codenames in the order of the paper's Table 1.
LEVELS: tuple[str, ...] = (
    "color",
    "shape",
    "count_shape",
    "count_color",
    "existence_shape",
    "compare_n_color",
    "compare_n_shape",
    "near_color",
    "near_shape",
)

#: Number of question-answer pairs per template in the paper's Table 1.
PAPER_TEMPLATE_SPACE: dict[str, int] = {
    "color": 500,
    "shape": 500,
    "count_shape": 200,
    "count_color": 40,
    "existence_shape": 100,
    "compare_n_color": 180,
    "compare_n_shape": 4900,
    "near_color": 24500,
    "near_shape": 25000,
}

YES, NO = "yes", "no"

#: Nouns whose plural is irregular (or already plural).
_IRREGULAR_PLURALS: dict[str, str] = {"scissors": "scissors"}


@dataclass(frozen=True)
class Question:
    """One question about a room, with its single correct answer."""

    level: str
    """The template's codename, one of :data:`LEVELS`."""
    text: str
    """The question in English, e.g. "What is the color of the rubber duck near the bed?"."""
    answer: str
    """The answer: a colour, a shape name, a count ("0".."3") or "yes"/"no"."""
    slots: tuple[str, ...]
    """The template's fillers in the order they appear in the text, e.g. ("rubber duck", "bed")."""


def plural(noun: str) -> str:
    """English plural of a (possibly multi-word) shape name: the last word is inflected."""
    head, _, last = noun.rpartition(" ")
    if last in _IRREGULAR_PLURALS:
        last = _IRREGULAR_PLURALS[last]
    elif last.endswith(("s", "x", "z", "ch", "sh")):
        last += "es"
    elif last.endswith("y") and last[-2:-1] not in "aeiou":
        last = last[:-1] + "ies"
    else:
        last += "s"
    return f"{head} {last}" if head else last


def article(noun: str) -> str:
    """The indefinite article before ``noun`` ("an arm chair", "a tv")."""
    return "an" if noun[0] in "aeiou" else "a"


def render(level: str, slots: tuple[str, ...]) -> str:
    """The English question of ``level`` with ``slots`` filled in."""
    if level == "color":
        text = f"what is the color of the {slots[0]}"
    elif level == "shape":
        text = f"what shape is the {slots[0]} object"
    elif level == "count_shape":
        text = f"how many {plural(slots[0])} are there"
    elif level == "count_color":
        text = f"how many {slots[0]} objects are there"
    elif level == "existence_shape":
        text = f"is there {article(slots[0])} {slots[0]}"
    elif level == "compare_n_color":
        text = f"are there the same number of {slots[0]} objects as {slots[1]} objects"
    elif level == "compare_n_shape":
        text = f"are there the same number of {plural(slots[0])} as {plural(slots[1])}"
    elif level == "near_color":
        text = f"what is the color of the {slots[0]} near the {slots[1]}"
    elif level == "near_shape":
        text = f"what is the {slots[0]} object near the {slots[1]}"
    else:
        raise ValueError(f"unknown level {level!r}; known levels: {', '.join(LEVELS)}")
    return text[0].upper() + text[1:] + "?"


def question_slots(level: str, shapes: Sequence[str] | None = None) -> Iterator[tuple[str, ...]]:
    """Every filling of the template's slots, in a fixed order (shapes and colours in catalogue order).

    ``shapes`` restricts the shape slots to a room's shapes (``QuestionConfig.shape_kinds``; ``None``: all).
    """
    kinds = list(SHAPES) if shapes is None else list(shapes)
    if level in ("color", "count_shape", "existence_shape"):
        yield from ((s,) for s in kinds)
    elif level in ("shape", "count_color"):
        yield from ((c,) for c in COLORS)
    elif level == "compare_n_color":
        yield from permutations(COLORS, 2)
    elif level in ("compare_n_shape", "near_color"):
        yield from permutations(kinds, 2)
    elif level == "near_shape":
        yield from ((c, s) for c in COLORS for s in kinds)
    else:
        raise ValueError(f"unknown level {level!r}; known levels: {', '.join(LEVELS)}")


def answer_set(
    level: str, count_values: tuple[int, ...] = (0, 1, 2, 3), shapes: Sequence[str] | None = None
) -> tuple[str, ...]:
    """Every answer the template can have (its share of the answer vocabulary; ``shapes`` as in
    :func:`question_slots`)."""
    if level in ("color", "near_color"):
        return tuple(COLORS)
    if level in ("shape", "near_shape"):
        return tuple(SHAPES) if shapes is None else tuple(shapes)
    if level in ("count_shape", "count_color"):
        return tuple(str(n) for n in count_values)
    if level in ("existence_shape", "compare_n_color", "compare_n_shape"):
        return (YES, NO)
    raise ValueError(f"unknown level {level!r}; known levels: {', '.join(LEVELS)}")


def template_space(
    level: str, count_values: tuple[int, ...] = (0, 1, 2, 3), shapes: Sequence[str] | None = None
) -> int:
    """Question fillings x answers: the "# QA pairs" column of the paper's Table 1 (with all shapes)."""
    return sum(1 for _ in question_slots(level, shapes)) * len(answer_set(level, count_values, shapes))


def reachable_answers(
    level: str,
    slots: tuple[str, ...],
    allowed_pairs: frozenset[tuple[str, str]] | None = None,
    count_values: tuple[int, ...] = (0, 1, 2, 3),
    shapes: Sequence[str] | None = None,
) -> tuple[str, ...]:
    """The answers a question can have in some room (of ``shapes``, as in :func:`question_slots`).

    ``near_shape``'s answer is never the anchor's shape (the anchor is unique), and a
    ``shape`` question under a compositional split only has answers whose
    <colour, shape> pair is in ``allowed_pairs``.
    """
    answers = answer_set(level, count_values, shapes)
    if level == "near_shape":
        return tuple(a for a in answers if a != slots[1])
    if level == "shape" and allowed_pairs is not None:
        return tuple(a for a in answers if (slots[0], a) in allowed_pairs)
    return answers


def answerable_slots(
    level: str,
    allowed_pairs: frozenset[tuple[str, str]] | None = None,
    count_values: tuple[int, ...] = (0, 1, 2, 3),
    shapes: Sequence[str] | None = None,
) -> dict[tuple[str, ...], tuple[str, ...]]:
    """The fillings of :func:`question_slots` that have a reachable answer, each with those answers.

    A question with none (a colour none of whose held-out pairs has a shape of the room) is never asked: the
    episode sampler and the question-only ceiling both range over these.
    """
    reachable = {
        q: reachable_answers(level, q, allowed_pairs, count_values, shapes) for q in question_slots(level, shapes)
    }
    return {q: answers for q, answers in reachable.items() if answers}

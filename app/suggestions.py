"""Questions from the room at hand: what this room answers, and why a question gets no answer here.

* :func:`room_suggestions`: a few valid questions of every level the room has (each with exactly one
  correct answer here, :func:`env.questions.generate.enumerate_level`), for the page's clickable chips.
* :func:`no_answer_reason`: why a question (a :class:`~app.questions.TypedQuestion`, read once where it
  entered) has no ground truth in this room, in words a person can act on ("there is no rubber duck in
  this room"), or None where it has one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.questions import TypedQuestion, parse_question, room_question
from env.questions.config import QuestionConfig
from env.questions.generate import enumerate_level, footprint_gap
from env.questions.templates import LEVELS, Question, plural
from env.scene import ObjectSpec

__all__ = ["SUGGESTION_ORDER", "no_answer_reason", "parse_question", "room_suggestions"]

#: The order levels are offered in: about single objects first, then counts, comparisons and relations.
SUGGESTION_ORDER = (
    "color",
    "shape",
    "existence_shape",
    "count_color",
    "count_shape",
    "near_color",
    "near_shape",
    "compare_n_color",
    "compare_n_shape",
)
assert sorted(SUGGESTION_ORDER) == sorted(LEVELS)


def room_suggestions(
    objects: Sequence[ObjectSpec], qcfg: QuestionConfig, seed: int = 0, per_level: int = 1
) -> list[Question]:
    """Up to ``per_level`` valid questions of each level this room has, drawn with ``seed`` (so one per episode).

    Existence questions are offered as one "yes" and one "no" where the room has both, so the chips do not
    all ask about what is there.
    """
    rng = np.random.default_rng(seed)
    out: list[Question] = []
    for level in SUGGESTION_ORDER:
        valid = list(enumerate_level(objects, level, qcfg))
        if not valid:
            continue
        if level == "existence_shape":
            groups = [[q for q in valid if q.answer == answer] for answer in ("yes", "no")]
            picked = [group[int(rng.integers(len(group)))] for group in groups if group]
        else:
            picked = [valid[int(i)] for i in rng.choice(len(valid), size=min(per_level, len(valid)), replace=False)]
        out.extend(picked)  # existence: a yes and a no, whatever per_level
    return out


def _counted(n: int, noun: str, nouns: str) -> str:
    return f"no {noun}" if n == 0 else f"one {noun}" if n == 1 else f"{n} {nouns}"


def _unique_problem(objects: Sequence[ObjectSpec], attribute: str, value: str, named: str) -> str | None:
    """Why ``named`` (the <shape> or the <colour> object) picks no single object here, None if it picks one."""
    n = sum(getattr(o, attribute) == value for o in objects)
    if n == 1:
        return None
    noun = value if attribute == "shape" else f"{value} object"
    nouns = plural(value) if attribute == "shape" else f"{value} objects"
    if n == 0:
        return f"there is no {noun} in this room"
    return f"there are {n} {nouns} in this room, so '{named}' picks out none of them"


def _outside_room(shape: str, qcfg: QuestionConfig) -> str | None:
    if shape in qcfg.shape_kinds:
        return None
    return f"this agent's rooms never hold a {shape} (they are furnished from {len(qcfg.shape_kinds)} other shapes)"


def no_answer_reason(question: TypedQuestion | str, objects: Sequence[ObjectSpec], qcfg: QuestionConfig) -> str | None:
    """Why ``question`` has no correct answer in this room; None when it has one.

    A :class:`~app.questions.TypedQuestion` is taken as read where it entered; plain text (a script's, a
    test's) is read as its template here.
    """
    if isinstance(question, TypedQuestion):
        level, slots = question.level, question.slots
    else:
        level, slots = parse_question(question) or (None, ())
    if level is None:
        return "it is not one of the nine question templates, so this room gives it no answer"
    if room_question(level, slots, objects, qcfg) is not None:
        return None
    if level == "color":
        problem = _unique_problem(objects, "shape", slots[0], f"the {slots[0]}")
        outside = _outside_room(slots[0], qcfg)
        return f"{problem}; {outside}" if outside and problem else problem
    if level == "shape":
        return _unique_problem(objects, "color", slots[0], f"the {slots[0]} object")
    if level == "count_shape":
        return _outside_room(slots[0], qcfg) or f"there are more than {max(qcfg.count_values)} {plural(slots[0])}"
    if level == "count_color":
        return f"there are more than {max(qcfg.count_values)} {slots[0]} objects"
    if level == "existence_shape":
        return _outside_room(slots[0], qcfg)
    if level in ("compare_n_color", "compare_n_shape"):
        if level == "compare_n_shape":
            outside = _outside_room(slots[0], qcfg) or _outside_room(slots[1], qcfg)
            if outside:
                return outside
            return f"there is neither a {slots[0]} nor a {slots[1]} in this room"
        return f"there is neither a {slots[0]} nor a {slots[1]} object in this room"
    kind, anchor = slots  # near_color: kind is a shape; near_shape: a colour
    problem = _unique_problem(objects, "shape", anchor, f"the {anchor}")
    if problem:
        return problem
    by_shape = level == "near_color"
    named = kind if by_shape else f"{kind} object"
    anchor_obj = next(o for o in objects if o.shape == anchor)
    others = [o for o in objects if o is not anchor_obj and (o.shape if by_shape else o.color) == kind]
    if not others:
        return f"there is no {named} besides the {anchor} in this room"
    gaps = sorted(footprint_gap(anchor_obj, o) for o in others)
    if gaps[0] > qcfg.near_distance:
        return f"no {named} is near the {anchor} (within {qcfg.near_distance:.2f} m)"
    return (
        f"more than one {named} is close to the {anchor}: 'near' needs one within {qcfg.near_distance:.2f} m "
        f"and every other beyond {qcfg.far_distance:.2f} m"
    )

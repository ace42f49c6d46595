"""The seen-object protocol (env.questions.seen): which objects a question ranges over, and whether they were seen."""

from __future__ import annotations

import numpy as np

from env.questions.seen import SEEN_PIXELS, question_objects, question_seen
from env.scene import ObjectSpec


def o(shape: str, color: str) -> ObjectSpec:
    return ObjectSpec(shape, color, "medium", (1.0, 1.0), 0.0, 0.2)


ROOM = [o("chair", "red"), o("bed", "blue"), o("chair", "blue"), o("table lamp", "green")]


def test_attribute_questions_range_over_their_one_object() -> None:
    assert question_objects("color", ("bed",), ROOM) == [1]
    assert question_objects("shape", ("green",), ROOM) == [3]


def test_near_questions_range_over_the_anchor_and_every_object_of_the_kind() -> None:
    assert question_objects("near_color", ("chair", "bed"), ROOM) == [0, 1, 2]  # colour of the chair near the bed
    assert question_objects("near_shape", ("green", "bed"), ROOM) == [1, 3]


def test_room_wide_questions_range_over_every_object() -> None:
    for level in ("count_shape", "count_color", "existence_shape", "compare_n_color", "compare_n_shape"):
        assert question_objects(level, ("chair",) * 2, ROOM) == [0, 1, 2, 3]


def test_seen_needs_every_object_above_the_threshold() -> None:
    best = np.array([SEEN_PIXELS, 0, SEEN_PIXELS - 1, 500])
    assert question_seen("color", ("chair",), ROOM[:1], best[:1])
    assert question_seen("shape", ("green",), ROOM, best)
    assert not question_seen("color", ("bed",), ROOM, best)
    assert not question_seen("count_shape", ("chair",), ROOM, best)
    assert question_seen("count_shape", ("chair",), ROOM, np.full(4, SEEN_PIXELS))

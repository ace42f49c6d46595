"""The by_recency split: steps since a question's objects were last in view (agents.probing.recency)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.probing.posthoc import build_questions
from agents.probing.recency import NOT_SEEN, by_recency, question_recency, recency_bin_masks, steps_since_in_view
from env.config import PRESETS as ENV_PRESETS
from env.questions import LEVELS, QuestionConfig
from env.scene import ObjectSpec


def test_steps_since_in_view_counts_back_from_the_asked_step() -> None:
    # 6 frames, 3 object slots: object 0 in view at frames 1 and 4, object 1 at frame 0 only (49 px later: not
    # in view), object 2 never.
    pixels = np.zeros((6, 3), np.int32)
    pixels[[1, 4], 0] = 50
    pixels[0, 1], pixels[3, 1] = 120, 49
    assert steps_since_in_view(pixels, 5).tolist() == [1, 5, NOT_SEEN]
    assert steps_since_in_view(pixels, 4).tolist() == [0, 4, NOT_SEEN]
    assert steps_since_in_view(pixels, 2).tolist() == [1, 2, NOT_SEEN]
    assert steps_since_in_view(pixels, 0).tolist() == [NOT_SEEN, 0, NOT_SEEN]  # frames after the step do not count
    batched = steps_since_in_view(np.stack([pixels, pixels[::-1]]), 5)
    assert batched.tolist() == [[1, 5, NOT_SEEN], [1, 0, NOT_SEEN]]  # reversed: frames 4 and 1, and 5
    with pytest.raises(ValueError, match="outside"):
        steps_since_in_view(pixels, 6)


def test_a_question_is_as_recent_as_its_longest_unseen_object() -> None:
    since = np.array([1, 7, NOT_SEEN])
    assert question_recency(since, [0]) == 1
    assert question_recency(since, [0, 1]) == 7
    assert question_recency(since, [0, 2]) == NOT_SEEN  # one object never in view: not seen
    assert question_recency(since, []) == NOT_SEEN


def test_bins_split_the_answers_and_five_plus_joins_the_last_two() -> None:
    recency = [0, 0, 1, 4, 5, 9, 10, 30, NOT_SEEN]
    hits = [True, False, True, True, False, True, True, True, True]
    masks = recency_bin_masks(recency)
    assert set(masks) == {"0", "1-4", "5-9", "10+", "5+"}
    out = by_recency(hits, recency)
    assert {k: v["n"] for k, v in out.items()} == {"0": 2, "1-4": 2, "5-9": 2, "10+": 2, "5+": 4}
    assert out["0"]["accuracy"] == 0.5 and out["5+"]["accuracy"] == 0.75 and out["1-4"]["accuracy"] == 1.0
    lo, hi = out["5+"]["ci95"]
    assert 0 <= lo < 0.75 < hi <= 1
    assert by_recency([], [])["5+"] == {"accuracy": None, "ci95": by_recency([], [])["5+"]["ci95"], "n": 0}
    with pytest.raises(ValueError, match="recencies"):
        by_recency([True], [])


def test_built_questions_carry_their_recency_and_it_agrees_with_seen() -> None:
    room = ENV_PRESETS["distinct_small"]
    qcfg = QuestionConfig.for_env(room)
    objects = [
        ObjectSpec("football", "red", "medium", (0.0, 0.0), 0.0, 0.3),
        ObjectSpec("plate", "blue", "medium", (1.0, 0.0), 0.0, 0.3),
    ]
    steps = 12
    pixels = np.zeros((1, steps, room.max_objects), np.int32)
    pixels[0, 2, 0] = 80  # the red football was in view at frame 2, 9 steps before the last
    pixels[0, 11, 1] = 60  # the blue plate is in view in the last frame
    seen_step = np.full((1, room.max_objects), steps)
    seen_step[0, :2] = [2, 11]
    kwargs = {"seen_step": seen_step, "never": steps}
    qset = build_questions([objects], qcfg, LEVELS, np.random.default_rng(0), pixels=pixels, **kwargs)
    assert qset.recency is not None and set(qset.recency) == set(qset.answers)
    for lv in qset.answers:
        recency = qset.recency[lv].tolist()
        assert len(recency) == len(qset.answers[lv])
        assert [r != NOT_SEEN for r in recency] == (qset.seen_by[lv] < steps).tolist()  # both objects were seen
        for text, r in zip(qset.texts[lv], recency, strict=True):
            if lv == "color":  # about the object of the named shape
                assert r == (9 if "football" in text else 0)
            elif lv == "shape":  # about the object of the named colour
                assert r == (9 if "red" in text else 0)
            elif lv not in ("near_color", "near_shape"):  # room-wide: waits for its least recent object
                assert r == 9
    # without pixels, no recency, and the questions are the same
    plain = build_questions([objects], qcfg, LEVELS, np.random.default_rng(0), **kwargs)
    assert plain.recency is None and plain.texts == qset.texts
    # asked at frame 5: the plate was not yet in view, the football 3 steps before
    early = build_questions([objects], qcfg, LEVELS, np.random.default_rng(0), pixels=pixels, ask_step=5, **kwargs)
    for text, r in zip(early.texts["color"], early.recency["color"].tolist(), strict=True):
        assert r == (3 if "football" in text else NOT_SEEN)

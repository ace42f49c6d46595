"""Tests of the question suite (env/questions): every answer checked by an independent evaluator.

The evaluator below reads the English question back (regular expressions, its own
loose inverse of the plural) and answers it with plain loops over the objects.  It
returns ``None`` where the question presumes something the room does not give it
(no unique referent, a count out of range, a vacuous comparison), so comparing it
with the generator over every template question checks answers, unambiguity and
completeness at once.
"""

from __future__ import annotations

import json
import math
import re
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from env.catalog import COLORS, SIZES
from env.config import preset
from env.questions import (
    LEVELS,
    MAX_QUESTION_TOKENS,
    PAPER_TEMPLATE_SPACE,
    QuestionConfig,
    QuestionTextError,
    compositional_split,
    enumerate_questions,
    match_question,
    plan_episode,
    question_only_ceiling,
    render,
    sample_episode,
    sample_question,
    template_space,
    vocabulary,
)
from env.questions.balance import (
    SKEWED_LEVELS,
    answer_entropy,
    balanced_subset,
    enumeration_answer_probs,
)
from env.questions.cli import parse_args, run
from env.questions.templates import question_slots, reachable_answers
from env.questions.wrapper import QuestionWrapper
from env.scene import ObjectSpec
from env.shapes import PAPER_ORDER as SHAPES

QCFG = QuestionConfig(near_distance=0.7, far_distance=1.4)
FAST = settings(max_examples=40, deadline=None)


# ----------------------------------------------------------------------------- independent evaluator
def _shape_of(phrase: str) -> str:
    """The one shape whose name or a plural of it is ``phrase``."""
    found = [s for s in SHAPES if phrase in (s, s + "s", s + "es", s[:-1] + "ies")]
    assert len(found) == 1, f"{phrase!r} names {found}"
    return found[0]


def _gap(a: ObjectSpec, b: ObjectSpec) -> float:
    return math.dist(a.position, b.position) - (a.radius + b.radius)


def _near_one(anchor_shape: str, objects: list[ObjectSpec], is_kind) -> ObjectSpec | None:
    anchors = [o for o in objects if o.shape == anchor_shape]
    if len(anchors) != 1:
        return None
    kind = [o for o in objects if is_kind(o) and o is not anchors[0]]
    near = [o for o in kind if _gap(o, anchors[0]) <= QCFG.near_distance]
    middling = [o for o in kind if QCFG.near_distance < _gap(o, anchors[0]) < QCFG.far_distance]
    return near[0] if len(near) == 1 and not middling else None


def evaluate(text: str, objects: list[ObjectSpec]) -> str | None:
    """The answer to ``text`` about ``objects``, or ``None`` where the question is not well posed."""

    def count(pred) -> int:
        return sum(1 for o in objects if pred(o))

    def one(pred) -> ObjectSpec | None:
        found = [o for o in objects if pred(o)]
        return found[0] if len(found) == 1 else None

    if m := re.fullmatch(r"What is the color of the (.+) near the (.+)\?", text):
        s1, s2 = _shape_of(m[1]), _shape_of(m[2])
        o = _near_one(s2, objects, lambda o: o.shape == s1)
        return o.color if o else None
    if m := re.fullmatch(r"What is the (\w+) object near the (.+)\?", text):
        o = _near_one(_shape_of(m[2]), objects, lambda o: o.color == m[1])
        return o.shape if o else None
    if m := re.fullmatch(r"What is the color of the (.+)\?", text):
        o = one(lambda o: o.shape == _shape_of(m[1]))
        return o.color if o else None
    if m := re.fullmatch(r"What shape is the (\w+) object\?", text):
        o = one(lambda o: o.color == m[1])
        return o.shape if o else None
    if m := re.fullmatch(r"How many (\w+) objects are there\?", text):
        n = count(lambda o: o.color == m[1])
        return str(n) if n <= 3 else None
    if m := re.fullmatch(r"How many (.+) are there\?", text):
        n = count(lambda o: o.shape == _shape_of(m[1]))
        return str(n) if n <= 3 else None
    if m := re.fullmatch(r"Is there (a|an) (.+)\?", text):
        assert (m[1] == "an") == (m[2][0] in "aeiou"), text
        return "yes" if count(lambda o: o.shape == _shape_of(m[2])) else "no"
    if m := re.fullmatch(r"Are there the same number of (\w+) objects as (\w+) objects\?", text):
        a, b = count(lambda o: o.color == m[1]), count(lambda o: o.color == m[2])
        return None if a == b == 0 else ("yes" if a == b else "no")
    if m := re.fullmatch(r"Are there the same number of (.+) as (.+)\?", text):
        a, b = count(lambda o: o.shape == _shape_of(m[1])), count(lambda o: o.shape == _shape_of(m[2]))
        return None if a == b == 0 else ("yes" if a == b else "no")
    raise AssertionError(f"no template reads {text!r}")


# ----------------------------------------------------------------------------- rooms
@st.composite
def rooms(draw, max_objects: int = 9) -> list[ObjectSpec]:
    """Small rooms over few shapes and colours, so duplicates, near pairs and boundaries are common."""
    shapes = draw(st.lists(st.sampled_from(SHAPES), min_size=1, max_size=5, unique=True))
    colors = draw(st.lists(st.sampled_from(COLORS), min_size=1, max_size=4, unique=True))
    n = draw(st.integers(0, max_objects))
    grid = st.integers(0, 40).map(lambda i: i * 0.1)  # a 10 cm grid hits the near/far boundaries exactly
    return [
        ObjectSpec(
            shape=draw(st.sampled_from(shapes)),
            color=draw(st.sampled_from(colors)),
            size=draw(st.sampled_from(SIZES)),
            position=(draw(grid), draw(grid)),
            yaw=0.0,
            radius=draw(st.sampled_from([0.1, 0.2, 0.3])),
        )
        for _ in range(n)
    ]


def fake_room(rng: np.random.Generator, env_cfg, constraint, num_objects) -> list[ObjectSpec]:
    """A stand-in for the room's sampler: uniform attributes and positions, redrawn until the constraint
    holds."""
    kinds = env_cfg.shape_kinds
    for _ in range(5000):
        n = num_objects if num_objects is not None else int(rng.integers(env_cfg.min_objects, env_cfg.max_objects + 1))
        objects = [
            ObjectSpec(
                kinds[rng.integers(len(kinds))],
                COLORS[rng.integers(10)],
                SIZES[rng.integers(3)],
                (float(rng.uniform(0, 5)), float(rng.uniform(0, 5))),
                0.0,
                float(rng.uniform(0.15, 0.35)),
            )
            for _ in range(n)
        ]
        if constraint is None or constraint(objects):
            return objects
    raise ValueError("fake_room: constraint never satisfied")


# ----------------------------------------------------------------------------- generation
@FAST
@given(rooms())
def test_every_generated_answer_matches_the_evaluator(objects):
    questions = enumerate_questions(objects, QCFG)
    for q in questions:
        assert evaluate(q.text, objects) == q.answer, q
    assert len({q.text for q in questions}) == len(questions), "a question asked twice"


@FAST
@given(rooms())
def test_every_well_posed_template_question_is_generated(objects):
    """Over every template question about the room's shapes (and two absent ones): the evaluator
    finds an answer exactly where the generator asks the question (nothing ambiguous, nothing missed)."""
    generated = {q.text: q.answer for q in enumerate_questions(objects, QCFG)}
    present = sorted({o.shape for o in objects}) + [s for s in SHAPES[:3] if s not in {o.shape for o in objects}][:2]
    for level in LEVELS:
        for slots in question_slots(level):
            if any(s in SHAPES and s not in present for s in slots):
                continue
            text = render(level, slots)
            assert evaluate(text, objects) == generated.get(text), (level, text)


def test_every_level_is_generated_in_a_crowded_room():
    rng = np.random.default_rng(3)
    objects = fake_room(rng, preset("paper"), None, 20)
    assert {q.level for q in enumerate_questions(objects)} == set(LEVELS)


def test_grammar():
    assert render("existence_shape", ("arm chair",)) == "Is there an arm chair?"
    assert render("existence_shape", ("tv",)) == "Is there a tv?"
    assert render("count_shape", ("rubber duck",)) == "How many rubber ducks are there?"
    assert render("count_shape", ("glass",)) == "How many glasses are there?"
    assert render("count_shape", ("scissors",)) == "How many scissors are there?"
    assert render("count_shape", ("teddy",)) == "How many teddies are there?"
    assert render("count_color", ("red",)) == "How many red objects are there?"
    assert render("compare_n_shape", ("bus", "tv cabinet")) == "Are there the same number of buses as tv cabinets?"
    assert render("compare_n_color", ("red", "blue")) == "Are there the same number of red objects as blue objects?"
    assert render("near_color", ("cushion", "bed")) == "What is the color of the cushion near the bed?"
    assert render("near_shape", ("red", "tape dispenser")) == "What is the red object near the tape dispenser?"
    assert render("shape", ("aquamarine",)) == "What shape is the aquamarine object?"
    assert render("color", ("potted plant",)) == "What is the color of the potted plant?"


def test_near_is_a_gap_between_footprints_with_a_far_margin():
    bed = ObjectSpec("bed", "red", "large", (0.0, 0.0), 0.0, 0.5)
    near = ObjectSpec("cushion", "blue", "small", (1.5, 0.0), 0.0, 0.2)  # gap 0.8 <= near_distance 0.9
    far = ObjectSpec("cushion", "green", "small", (3.2, 0.0), 0.0, 0.2)  # gap 2.5
    middling = ObjectSpec("cushion", "green", "small", (2.1, 0.0), 0.0, 0.2)  # gap 1.4 < far_distance 1.5
    qcfg = QuestionConfig(near_distance=0.9, far_distance=1.5)
    text = "What is the color of the cushion near the bed?"
    assert match_question(text, [bed, near, far], qcfg).answer == "blue"
    assert match_question(text, [bed, near, middling], qcfg) is None
    assert match_question("what is the BLUE object near the bed", [bed, near, far], qcfg).answer == "cushion"
    assert match_question(text, [bed, bed, near], qcfg) is None  # the anchor must be unique


def test_template_spaces_are_the_papers():
    for level in LEVELS:
        assert template_space(level) == PAPER_TEMPLATE_SPACE[level], level
        pairs = sum(len(reachable_answers(level, s)) for s in question_slots(level))
        assert pairs <= PAPER_TEMPLATE_SPACE[level]
    assert sum(len(reachable_answers("near_shape", s)) for s in question_slots("near_shape")) == 24500


# ----------------------------------------------------------------------------- episodes and balance
@pytest.mark.parametrize("level", LEVELS)
def test_sample_episode_gives_a_valid_question_of_each_level(level):
    rng = np.random.default_rng(LEVELS.index(level))
    cfg = preset("paper")
    for _ in range(3):
        objects, q = sample_episode(rng, level, cfg, qcfg=QCFG, draw_room=fake_room)
        assert q.level == level and evaluate(q.text, objects) == q.answer


def test_room_sampler_with_constraint_hook():
    """The room's own sampler and its placement-constraint hook, for every level of the cpu preset."""
    rng = np.random.default_rng(0)
    cfg = preset("cpu")
    for level in LEVELS:
        objects, q = sample_episode(rng, level, cfg)
        assert q in enumerate_questions(objects, QuestionConfig.for_env(cfg), levels=[level])


def test_answer_first_levels_are_balanced():
    rng = np.random.default_rng(1)
    cfg = preset("paper")
    for level in ("existence_shape", "count_color"):
        answers = Counter(sample_episode(rng, level, cfg, qcfg=QCFG, draw_room=fake_room)[1].answer for _ in range(240))
        expected = 240 / len(answers)
        assert len(answers) == (2 if level == "existence_shape" else 4)
        assert all(abs(c - expected) < 4 * math.sqrt(expected) for c in answers.values()), answers


def test_unbalanced_question_is_skewed_and_plans_fix_the_answer():
    rng = np.random.default_rng(2)
    cfg = preset("paper")
    answers = Counter()
    for _ in range(100):
        q = sample_question(rng, fake_room(rng, cfg, None, 10), "existence_shape")
        answers[q.answer] += 1
    assert answers["no"] > 65
    plan = plan_episode(rng, "count_shape", cfg, qcfg=QCFG)
    assert plan.answer in ("0", "1", "2", "3") and 12 <= plan.num_objects <= 20


def test_question_only_ceilings():
    assert question_only_ceiling("color") == pytest.approx(0.1)
    assert question_only_ceiling("shape") == pytest.approx(0.02)
    assert question_only_ceiling("shape", "train") == pytest.approx(1 / 40)
    assert question_only_ceiling("shape", "test") == pytest.approx(1 / 10)
    assert question_only_ceiling("near_shape") == pytest.approx(1 / 49)
    for level in ("count_shape", "count_color"):
        assert question_only_ceiling(level) == pytest.approx(0.25)
    for level in ("existence_shape", "compare_n_color", "compare_n_shape"):
        assert question_only_ceiling(level) == pytest.approx(0.5)
        assert answer_entropy(level) == pytest.approx(1.0)


@pytest.mark.parametrize("level", SKEWED_LEVELS)
def test_enumeration_answer_probs_match_monte_carlo(level):
    """The closed-form answer distribution of the many-questions mode, against i.i.d. rooms (pooled)."""
    rng = np.random.default_rng(SKEWED_LEVELS.index(level))
    n, rooms_drawn = 12, 3000
    kinds = 50 if level.endswith("shape") else 10
    counts = np.stack([np.bincount(rng.integers(kinds, size=n), minlength=kinds) for _ in range(rooms_drawn)])
    if level.startswith("count"):
        observed = Counter(str(c) for c in counts.ravel() if c <= 3)
    elif level == "existence_shape":
        observed = Counter("yes" if c else "no" for c in counts.ravel())
    else:
        a, b = counts[:, :, None], counts[:, None, :]
        off = ~np.eye(kinds, dtype=bool)
        valid = ((a + b) > 0) & off
        observed = Counter(yes=int(((a == b) & valid).sum()), no=int(((a != b) & valid).sum()))
    total = sum(observed.values())
    for answer, p in enumeration_answer_probs(level, n).items():
        assert observed[answer] / total == pytest.approx(p, abs=0.01 + 0.1 * p), (answer, observed)


def test_balanced_subset_evens_out_answers():
    rng = np.random.default_rng(5)
    kept = Counter()
    for _ in range(400):
        objects = fake_room(rng, preset("paper"), None, 12)
        questions = enumerate_questions(objects, QCFG, levels=["existence_shape", "count_color"])
        kept.update((q.level, q.answer) for q in balanced_subset(rng, objects, questions))
    yes, no = kept[("existence_shape", "yes")], kept[("existence_shape", "no")]
    assert abs(yes - no) < 4 * math.sqrt(yes + no)
    counts = [kept[("count_color", a)] for a in "0123"]
    assert max(counts) - min(counts) < 5 * math.sqrt(max(counts)), counts


# ----------------------------------------------------------------------------- compositional split
def test_split_invariants():
    split = compositional_split(0, 2)
    every = {(c, s) for c in COLORS for s in SHAPES}
    assert split.train | split.test == every and not split.train & split.test
    assert {c for c, _ in split.train} == set(COLORS) and {s for _, s in split.train} == set(SHAPES)
    assert Counter(s for _, s in split.test) == dict.fromkeys(SHAPES, 2)
    assert Counter(c for c, _ in split.test) == dict.fromkeys(COLORS, 10)
    assert compositional_split(0, 2) == split and compositional_split(1, 2).test != split.test


@FAST
@given(rooms())
def test_no_test_pair_in_training_shape_questions(objects):
    split = compositional_split(QCFG.split_seed, QCFG.split_holdout)
    for name, pairs in (("train", split.train), ("test", split.test)):
        for q in enumerate_questions(objects, QCFG, split=name, levels=["shape"]):
            assert (q.slots[0], q.answer) in pairs


# ----------------------------------------------------------------------------- vocabulary
def test_vocabulary_round_trip_of_every_template_question():
    vocab = vocabulary()
    assert len(vocab) <= 1000 and vocab.entries[0] == "<pad>"
    for level in LEVELS:
        for slots in question_slots(level):
            text = render(level, slots)
            ids = vocab.encode(text)
            assert ids.shape == (MAX_QUESTION_TOKENS,) and ids.dtype == np.int64
            assert vocab.decode(ids) == text.lower().rstrip("?")
        for answer in reachable_answers(level, next(question_slots(level))):
            assert vocab.answer(vocab.answer_id(answer)) == answer


def test_tokenizer_errors_name_the_offending_words():
    vocab = vocabulary()
    with pytest.raises(QuestionTextError, match="colour.*did you mean 'color'") as err:
        vocab.encode("What colour is the sofa?")
    assert err.value.words == ("colour", "sofa") and isinstance(err.value, ValueError)
    with pytest.raises(QuestionTextError, match="empty"):
        vocab.encode("  ?! ")
    with pytest.raises(QuestionTextError, match="at most 15") as err:
        vocab.encode("is there a chair " * 4)
    assert err.value.words == ("chair",)
    with pytest.raises(QuestionTextError):
        vocab.answer_id("sofa")


# ----------------------------------------------------------------------------- command line
def test_cli_stats_and_sample(capsys):
    run(parse_args(["stats", "--json", "--rooms", "10"]), draw_room=fake_room)
    stats = json.loads(capsys.readouterr().out)
    assert list(stats) == list(LEVELS)
    for level, row in stats.items():
        assert row["template_space"] == PAPER_TEMPLATE_SPACE[level]
        assert {"questions_per_room", "answer_entropy", "question_only_ceiling"} <= set(row)
    run(parse_args(["sample", "--seed", "4", "--json"]), draw_room=fake_room)
    room = json.loads(capsys.readouterr().out)
    assert set(room) == {"objects", "questions"}
    assert all(set(o) == {"shape", "color", "size", "position"} for o in room["objects"])
    assert all(set(q) == {"level", "question", "answer"} for q in room["questions"])
    run(parse_args(["sample", "--seed", "4"]), draw_room=fake_room)
    assert "questions:" in capsys.readouterr().out


# ----------------------------------------------------------------------------- environment wrapper
class FakeRoomEnv(gym.Env):
    """The RoomEnv API the wrapper relies on: ``cfg``, dict observations with "rgb", info["objects"]."""

    def __init__(self) -> None:
        self.cfg = preset("cpu")
        self.observation_space = gym.spaces.Dict({"rgb": gym.spaces.Box(0, 255, (4, 4, 3), np.uint8)})
        self.action_space = gym.spaces.Discrete(2)
        self.objects: list[ObjectSpec] = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        self.objects = fake_room(self.np_random, self.cfg, options.get("constraint"), options.get("num_objects"))
        return {"rgb": np.zeros((4, 4, 3), np.uint8)}, {"objects": self.objects}

    def step(self, action):
        return {"rgb": np.zeros((4, 4, 3), np.uint8)}, 1.0, False, False, {"objects": self.objects}


def _check_wrapped(env: QuestionWrapper) -> None:
    vocab = vocabulary()
    obs, info = env.reset(seed=3, options={"level": "near_color"})
    assert env.observation_space.contains(obs) and obs["question"].shape == (MAX_QUESTION_TOKENS,)
    assert info["level"] == "near_color" and vocab.decode(obs["question"]) == info["question"].lower()[:-1]
    assert vocab.answer(info["answer_id"]) == info["answer"]
    assert evaluate(info["question"], info["objects"]) is not None
    obs2, reward, _, _, info2 = env.step(0)
    assert (obs2["question"] == obs["question"]).all() and info2["answer"] == info["answer"]
    assert isinstance(reward, float)
    first = env.reset(seed=11)[1]["question"]
    assert env.reset(seed=11)[1]["question"] == first


def test_question_wrapper_on_a_fake_room():
    _check_wrapped(QuestionWrapper(FakeRoomEnv(), qcfg=QCFG))


def test_extra_questions_are_valid_balanced_pairs_of_the_room():
    """The many-questions mode: K more questions per episode, each true of the room, fixed in the episode."""
    vocab = vocabulary(QCFG.count_values)
    env = QuestionWrapper(FakeRoomEnv(), qcfg=QCFG, extra_questions=5)
    levels = Counter()
    for seed in range(40):
        _, info = env.reset(seed=seed)
        tokens, answers = info["extra_question_tokens"], info["extra_answer_ids"]
        assert tokens.shape == (5, MAX_QUESTION_TOKENS) and tokens.dtype == np.int64 and answers.shape == (5,)
        for row, answer_id in zip(tokens, answers, strict=True):
            if answer_id < 0:  # a room without any balanced pair leaves its slots empty
                assert not row.any()
                continue
            matched = match_question(vocab.decode(row), info["objects"], QCFG)
            assert matched is not None and vocab.answer_id(matched.answer) == answer_id
            levels[matched.level] += 1
        step_info = env.step(0)[-1]
        assert (step_info["extra_question_tokens"] == tokens).all() and (step_info["extra_answer_ids"] == answers).all()
        assert env.reset(seed=seed)[1]["extra_question_tokens"].tolist() == tokens.tolist()  # seeded
    assert len(levels) >= 6  # drawn level-uniform, not in proportion to the numerous comparison pairs
    assert max(levels.values()) < 0.4 * sum(levels.values())
    plain = QuestionWrapper(FakeRoomEnv(), qcfg=QCFG).reset(seed=0)[1]
    assert "extra_question_tokens" not in plain and "extra_answer_ids" not in plain
    with pytest.raises(ValueError, match="extra_questions"):
        QuestionWrapper(FakeRoomEnv(), qcfg=QCFG, extra_questions=-1)


def test_question_wrapper_on_the_room():
    from env.room_env import RoomEnv

    env = RoomEnv(preset("cpu"))
    try:
        wrapped = QuestionWrapper(env, qcfg=QCFG)
        _check_wrapped(wrapped)
        assert wrapped.step(0)[0]["rgb"].shape == (36, 48, 3)
    finally:
        env.close()


def test_question_seen_follows_the_rooms_visible_pixels():
    """With a room that tracks visibility, ``question_seen`` is the seen-object protocol applied to the best
    visible pixels so far (recomputed here from the room's own counts), and once True it stays True."""
    from dataclasses import replace

    from env.questions.seen import question_seen
    from env.room_env import RoomEnv

    env = RoomEnv(replace(preset("distinct_small"), track_visibility=True))
    try:
        wrapped = QuestionWrapper(env, extra_questions=2)
        for seed in range(3):
            _, info = wrapped.reset(seed=seed)
            best = np.asarray(info["visible_pixels"][: info["num_objects"]])
            before = info["question_seen"]
            for _ in range(40):
                info = wrapped.step(int(wrapped.action_space.sample()))[-1]
                best = np.maximum(best, info["visible_pixels"][: info["num_objects"]])
                expected = question_seen(info["level"], info["slots"], info["objects"], best)
                assert info["question_seen"] is expected and info["extra_question_seen"].shape == (2,)
                assert not (before and not expected)  # monotone within the episode
                before = expected
        plain_room = RoomEnv(preset("distinct_small"))
        assert "question_seen" not in QuestionWrapper(plain_room).reset(seed=0)[1]  # no tracking: nothing said
        plain_room.close()
    finally:
        env.close()


def test_wrapper_replans_when_a_room_cannot_be_placed(monkeypatch):
    """A rare plan that exhausts the placement tries must not end a training run."""
    from env.config import preset
    from env.questions.wrapper import QuestionWrapper
    from env.room_env import RoomEnv
    from env.scene import PlacementError

    room = RoomEnv(preset("cpu"))
    wrapped = QuestionWrapper(room, levels=("count_shape",))
    real_reset, calls = room.reset, []

    def flaky_reset(**kwargs):
        calls.append(kwargs.get("seed"))
        if len(calls) == 1:
            raise PlacementError("no valid scene in 1000 tries (test)")
        return real_reset(**kwargs)

    monkeypatch.setattr(room, "reset", flaky_reset)
    obs, info = wrapped.reset(seed=3)
    assert wrapped.replans == 1 and calls == [3, None]
    assert info["level"] == "count_shape" and obs["question"].any()
    room.close()


# ----------------------------------------------------------------------------- a room drawn from fewer shapes
def test_shape_subset_config_is_validated_and_kept_in_catalogue_order():
    from env.config import CPU10_SHAPES, EnvConfig

    cfg = preset("cpu10")
    assert cfg.shapes == tuple(s for s in SHAPES if s in CPU10_SHAPES) and len(cfg.shape_kinds) == 10
    assert preset("cpu").shape_kinds == tuple(SHAPES)
    assert EnvConfig(shapes=("bed", "chair")).shapes == ("chair", "bed")  # catalogue order
    assert EnvConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="unknown shapes.*sofa"):
        EnvConfig(shapes=("chair", "sofa"))
    with pytest.raises(ValueError, match="at least 2 distinct"):
        EnvConfig(shapes=("chair",))
    with pytest.raises(ValueError, match="at least 2 distinct"):
        EnvConfig(shapes=("chair", "chair"))
    assert QuestionConfig.for_env(cfg).shape_kinds == cfg.shapes
    assert QuestionConfig.for_env(preset("cpu")).shapes is None


def test_scenes_of_a_shape_subset_use_only_its_shapes_and_the_full_list_changes_no_draw():
    from env.config import EnvConfig
    from env.scene import sample_scene

    sub = preset("cpu10")
    shapes = Counter(o.shape for seed in range(60) for o in sample_scene(np.random.default_rng(seed), sub).objects)
    assert set(shapes) == set(sub.shapes)  # all ten drawn, nothing else
    full = EnvConfig(**{**preset("cpu").to_dict(), "shapes": tuple(SHAPES)})
    for seed in range(5):
        a = sample_scene(np.random.default_rng(seed), preset("cpu"))
        assert a == sample_scene(np.random.default_rng(seed), full)


def test_questions_of_a_shape_subset_range_over_its_shapes_and_stay_balanced():
    cfg = preset("cpu10")
    qcfg = QuestionConfig.for_env(cfg, near_distance=0.7, far_distance=1.4)
    kinds = set(cfg.shapes)
    rng = np.random.default_rng(7)
    objects = fake_room(rng, cfg, None, 6)
    questions = enumerate_questions(objects, qcfg)
    for q in questions:
        assert evaluate(q.text, objects) == q.answer
        named = [s for s in q.slots if s in SHAPES] + ([q.answer] if q.answer in SHAPES else [])
        assert set(named) <= kinds, q
    assert sum(q.level == "existence_shape" for q in questions) == 10
    assert sum(q.level == "compare_n_shape" for q in questions) == len(
        [1 for a in kinds for b in kinds if a != b and ({a, b} & {o.shape for o in objects})]
    )
    assert question_only_ceiling("shape", qcfg=qcfg) == pytest.approx(0.1)
    assert question_only_ceiling("near_shape", qcfg=qcfg) == pytest.approx(1 / 9)
    assert template_space("color", shapes=cfg.shapes) == 100
    for level in ("existence_shape", "count_shape", "compare_n_shape"):
        probs = enumeration_answer_probs(level, 6, qcfg)
        assert probs == enumeration_answer_probs(level, 6, QuestionConfig(shapes=cfg.shapes))
    assert enumeration_answer_probs("existence_shape", 6, qcfg)["yes"] == pytest.approx(1 - 0.9**6)
    # Balanced episodes: shape answers uniform over the ten, every split's plan answerable.
    answers = Counter()
    for _ in range(300):
        _, q = sample_episode(rng, "shape", cfg, qcfg=qcfg, draw_room=fake_room)
        answers[q.answer] += 1
    assert set(answers) == kinds and max(answers.values()) < 3 * min(answers.values()), answers
    for split in ("train", "test"):
        for seed in range(30):
            _, q = sample_episode(np.random.default_rng(seed), "shape", cfg, split, qcfg, fake_room)
            assert q.answer in kinds
        probs = {q: sum(p for (qq, _), p in _dist("shape", split, qcfg).items() if qq == q) for q in _qs(split, qcfg)}
        assert sum(probs.values()) == pytest.approx(1.0)


def _dist(level, split, qcfg):
    from env.questions.balance import balanced_answer_distribution

    return balanced_answer_distribution(level, split, qcfg)


def _qs(split, qcfg):
    return {q for q, _ in _dist("shape", split, qcfg)}

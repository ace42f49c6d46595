"""The typed question (read once where it enters) and the one answer update of REST and the stream."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

import app.questions
import app.suggestions
from app.questions import QuestionRejected, TypedQuestion, check_question, parse_question, template_index
from app.schemas import AnswerUpdate
from app.suggestions import no_answer_reason
from env.config import preset
from env.questions.config import QuestionConfig
from env.questions.generate import match_question
from env.questions.templates import LEVELS, question_slots, render
from env.questions.vocab import vocabulary
from env.scene import ObjectSpec, sample_scene


@pytest.fixture(scope="module")
def vocab():
    return vocabulary()


def _room(*specs: tuple[str, str, float, float]) -> list[ObjectSpec]:
    return [ObjectSpec(shape=s, color=c, size="small", position=(x, y), yaw=0.0, radius=0.3) for s, c, x, y in specs]


# ---------------------------------------------------------------------- read once, where it enters
def test_check_question_gives_text_ids_level_and_slots(vocab):
    q = check_question("What is the COLOR of the rubber duck near the bed?", vocab)
    assert isinstance(q, TypedQuestion) and q.text == "What is the COLOR of the rubber duck near the bed?"
    assert q.ids == tuple(vocab.encode(q.text)) and q.level == "near_color" and q.slots == ("rubber duck", "bed")
    other = check_question("is there a chair near the bed", vocab)  # known words, no template
    assert other.level is None and other.slots == () and other.ids == tuple(vocab.encode(other.text))
    with pytest.raises(QuestionRejected, match="unknown words"):
        check_question("what is the colr of the chair", vocab)


def test_a_typed_question_is_immutable_hashable_and_checked(vocab):
    q = check_question("What shape is the red object?", vocab)
    assert hash(q) == hash(check_question("What shape is the red object?", vocab))
    with pytest.raises(AttributeError):
        q.level = "color"  # type: ignore[misc]
    with pytest.raises(ValueError, match="unknown level"):
        TypedQuestion("x", (1,), "colour", ("red",))
    with pytest.raises(ValueError, match="slots"):
        TypedQuestion("x", (1,), "color", ())
    with pytest.raises(ValueError, match="slots"):
        TypedQuestion("x", (1,), None, ("red",))


def test_ground_truth_and_reasons_come_from_the_typed_question_without_reading_the_text(vocab, monkeypatch):
    qcfg = QuestionConfig()
    room = _room(("bed", "blue", 0, 0), ("chair", "red", 2, 0), ("chair", "green", -2, 0))
    color_of_bed = check_question("What is the color of the bed?", vocab)
    color_of_chair = check_question("What is the color of the chair?", vocab)
    no_template = check_question("is there a chair near the bed", vocab)

    def no_reading(*_):
        raise AssertionError("the text was read again")

    monkeypatch.setattr(app.questions, "parse_question", no_reading)
    monkeypatch.setattr(app.suggestions, "parse_question", no_reading)
    assert color_of_bed.ground_truth(room, qcfg) == "blue" and no_answer_reason(color_of_bed, room, qcfg) is None
    assert color_of_chair.ground_truth(room, qcfg) is None
    assert "there are 2 chairs" in no_answer_reason(color_of_chair, room, qcfg)
    assert no_template.ground_truth(room, qcfg) is None
    assert "not one of the nine question templates" in no_answer_reason(no_template, room, qcfg)
    # The level and slots are the object's: one made by hand is taken at its word.
    liar = TypedQuestion("What is the color of the bed?", color_of_bed.ids, "color", ("chair",))
    assert liar.ground_truth(room, qcfg) is None


def test_every_template_reads_as_exactly_one_level_and_slots():
    index = template_index()
    assert len(index) == sum(len(list(question_slots(level))) for level in LEVELS)  # no two templates collide
    assert parse_question("how many RED objects are there") == ("count_color", ("red",))


def test_the_typed_ground_truth_is_match_questions_in_random_rooms(vocab):
    env_cfg = preset("cpu10_small")
    qcfg = QuestionConfig.for_env(env_cfg)
    rng = np.random.default_rng(1)
    texts = [render(lv, slots) for lv in LEVELS for slots in itertools.islice(question_slots(lv, qcfg.shape_kinds), 8)]
    questions = [check_question(t, vocab) for t in texts]
    for _ in range(4):
        objects = sample_scene(rng, env_cfg).objects
        for q in questions:
            match = match_question(q.text, objects, qcfg)
            assert q.ground_truth(objects, qcfg) == (None if match is None else match.answer), q.text


# ---------------------------------------------------------------------- one answer update, REST and stream
def test_rest_reads_the_question_once(c, monkeypatch):
    s = c.post("/api/sessions", json={"seed": 3}).json()
    objects = c.app.state.manager.get(s["id"]).snapshot().objects
    absent = next(x for x in ("rubber duck", "chair", "bed", "wardrobe") if x not in {o.shape for o in objects})
    calls = []
    real = app.questions.parse_question
    monkeypatch.setattr(app.questions, "parse_question", lambda text: calls.append(text) or real(text))
    monkeypatch.setattr(app.suggestions, "parse_question", lambda text: calls.append(text) or real(text))
    r = c.post(f"/api/sessions/{s['id']}/answer", json={"question": f"What is the color of the {absent}?"}).json()
    assert r["level"] == "color" and r["ground_truth"] is None and "there is no" in r["no_answer"]
    assert len(calls) == 1


def _next_answer(ws, question: str) -> dict:
    """The first stream update that answers ``question``."""
    for _ in range(20):
        m = ws.receive()
        update = json.loads(m["text"]) if m.get("text") else None
        if update and update["question"] == question and update["answers"]:
            return update
    raise AssertionError(f"no answers to {question!r} on the stream")


def test_rest_and_the_stream_send_the_same_answer_update(c):
    s = c.post("/api/sessions", json={"seed": 3, "level": "color"}).json()
    questions = ("What is the color of the bed?", s["suggested_question"], "is there a chair near the bed")
    rest = {q: c.post(f"/api/sessions/{s['id']}/answer", json={"question": q}).json() for q in questions}
    assert all(set(r) == set(AnswerUpdate.model_fields) and r["question"] == q for q, r in rest.items())
    assert rest[questions[2]]["level"] is None and rest[questions[2]]["no_answer"]
    with c.websocket_connect(f"/api/sessions/{s['id']}/stream") as ws:
        for q in questions:
            ws.send_text(json.dumps({"question": q}))
            update = _next_answer(ws, q)
            assert {k: update[k] for k in AnswerUpdate.model_fields} == rest[q], q  # paused: one step, one state
            assert "question_level" not in update and update["suggested_level"] == "color"


def test_an_answer_update_without_a_question_is_null_but_for_the_step():
    fields = {"question": None, "answers": None, "ground_truth": None, "level": None, "no_answer": None}
    update = AnswerUpdate(step=4, untrained=True, probe="online", **fields)
    assert update.step == 4 and update.model_dump()["answers"] is None
    with pytest.raises(ValueError, match="step"):
        AnswerUpdate(step="four", untrained=True, probe="online", **fields)
    with pytest.raises(ValueError, match="probe"):
        AnswerUpdate(step=4, untrained=True, **fields)

"""What the agent knows about each object of its room, as the probe reads it from the agent's state.

For every object: the probability the probe gives the right answer to "What is the color of the <shape>?"
and to "What shape is the <color> object?" -- each where that is a valid question of the room (the shape,
or the colour, unique: :func:`env.questions.generate.enumerate_level`), else None -- and whether the agent
has seen it (at least :data:`env.questions.seen.SEEN_PIXELS` of its pixels in one frame so far: the
seen-object protocol of the evaluation).  Both questions of every object go through the probe in one batch.
The page draws each object on the map with rings filled by these probabilities; the viser view draws the
same rings on the floor.  Each object also says the step it was last in view and the steps since (issue 33's
memory view: what the probe still reads of an object the agent saw a while ago).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from agents.nets import CoreState
from env.config import EnvConfig
from env.mapview import world_to_map
from env.questions.config import QuestionConfig
from env.questions.generate import enumerate_level
from env.questions.seen import SEEN_PIXELS
from env.questions.vocab import Vocabulary
from env.scene import ObjectSpec

FIELDS = ("color", "shape")
"""The two attribute questions asked about each object: its colour (named by its shape) and its shape."""


@dataclass(frozen=True)
class ObjectQuestions:
    """The attribute questions a room answers, per object, with their tokens (built once per episode)."""

    slots: tuple[tuple[int, str], ...]
    """(object index, field) of each question, in the order of ``ids``."""
    ids: np.ndarray
    """[Q, tokens] int64 question ids."""
    answers: np.ndarray
    """[Q] the right answer's index among the vocabulary's answers."""
    texts: tuple[str, ...]
    """The questions in English."""


def object_questions(objects: Sequence[ObjectSpec], qcfg: QuestionConfig, vocab: Vocabulary) -> ObjectQuestions:
    """Every valid ``color`` and ``shape`` question of the room, each tied to the object it is about."""
    slots, ids, answers, texts = [], [], [], []
    for field in FIELDS:
        for q in enumerate_level(objects, field, qcfg):
            key = q.slots[0]
            index = next(i for i, o in enumerate(objects) if (o.shape if field == "color" else o.color) == key)
            slots.append((index, field))
            ids.append(vocab.encode(q.text))
            answers.append(vocab.answers.index(q.answer))
            texts.append(q.text)
    shape = (len(ids), ids[0].shape[0] if ids else 0)
    return ObjectQuestions(
        tuple(slots), np.stack(ids) if ids else np.zeros(shape, np.int64), np.asarray(answers, int), tuple(texts)
    )


class Prober(Protocol):
    """Anything that gives each answer's probability for a batch of questions on one state (an InspectedAgent)."""

    def answer_probabilities(self, state: CoreState, question_ids: np.ndarray, probe: str = "online") -> Any: ...


def knowledge(
    agent: Prober,
    state: CoreState,
    questions: ObjectQuestions,
    objects: Sequence[ObjectSpec],
    best_pixels: np.ndarray,
    step: int,
    env_cfg: EnvConfig,
    positions: np.ndarray | None = None,
    probe: str = "online",
    seen_from: int | None = 0,
    last_seen: np.ndarray | None = None,
) -> dict[str, Any]:
    """``{"step", "seen_pixels", "objects": [{"index", "shape", "color", "seen", "pixels", "p_color", "p_shape",
    "map", "position"}]}``.

    ``map`` is the object's place on the top-down map as fractions (column, row) of its width and height
    (``positions``: the objects' current (x, y), since the agent can carry them; else where they were placed).
    ``seen_from`` is the step from which ``best_pixels`` were tracked (0: the whole episode).  ``last_seen`` (per
    object, the last step it was in view, -1 for none; :mod:`agents.probing.recency`'s definition) adds each
    object's ``last_seen`` and ``steps_since`` (``step - last_seen``), both None until it is in view.
    """
    p: dict[tuple[int, str], float] = {}
    if len(questions.ids):
        probs = agent.answer_probabilities(state, questions.ids, probe)  # [Q, answers]
        right = probs[np.arange(len(questions.ids)), questions.answers]
        p = {slot: round(float(v), 4) for slot, v in zip(questions.slots, right, strict=True)}
    xy = np.asarray([o.position for o in objects], float) if positions is None else np.asarray(positions)[:, :2]
    where = world_to_map(env_cfg, xy) / env_cfg.map_size if len(objects) else np.zeros((0, 2))
    out = []
    for i, o in enumerate(objects):
        pixels = int(best_pixels[i]) if i < len(best_pixels) else 0
        out.append(
            {
                "index": i,
                "shape": o.shape,
                "color": o.color,
                "seen": pixels >= SEEN_PIXELS,
                "pixels": pixels,
                "p_color": p.get((i, "color")),
                "p_shape": p.get((i, "shape")),
                "map": [round(float(where[i, 0]), 4), round(float(where[i, 1]), 4)],
                "position": [round(float(xy[i, 0]), 4), round(float(xy[i, 1]), 4)],
                **_recency(last_seen, i, step),
            }
        )
    return {"step": step, "seen_pixels": SEEN_PIXELS, "seen_from": seen_from, "objects": out}


def _recency(last_seen: np.ndarray | None, i: int, step: int) -> dict[str, int | None]:
    """Object ``i``'s last step in view and the steps since (None until it is in view, or where not tracked)."""
    if last_seen is None or i >= len(last_seen) or last_seen[i] < 0:
        return {"last_seen": None, "steps_since": None}
    return {"last_seen": int(last_seen[i]), "steps_since": step - int(last_seen[i])}

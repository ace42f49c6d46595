"""What the probe still reads of an object the agent saw a while ago: one question over the episode so far.

``GET /api/sessions/{id}/memory?question=...`` (issue 33, the memory view): for every kept step of the current
episode (:mod:`app.sessions.history`), the probability the session's probe gives the question's right answer on that
step's state, beside the steps since the question's objects were last in view then -- the recency of
:mod:`agents.probing.recency` (the largest over the objects the question ranges over; 0: all in view), from what
the session tracked in view (it tracks while someone wants the knowledge; the page asks from its first frame).  The
page plots one against the other, with the agent's held-out accuracy per recency bin (``by_recency``, from its
audit) behind, so a falling probability as an object leaves the view reads against what the agent keeps in general.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.agent import InspectedAgent
from app.questions import TypedQuestion
from app.sessions.history import KeptStep
from env.questions.seen import question_objects


def question_recency(last_seen: np.ndarray | None, about: Sequence[int], step: int) -> int | None:
    """Steps since the objects ``about`` were last in view at ``step`` (the one that left longest ago sets it); None
    where one was never in view, the question is about no object, or nothing was tracked."""
    if last_seen is None or not about or any(i >= len(last_seen) or last_seen[i] < 0 for i in about):
        return None
    return int(max(step - int(last_seen[i]) for i in about))


def memory(
    agent: InspectedAgent,
    kept: Sequence[KeptStep],
    question: TypedQuestion,
    ground_truth: str | None,
    probe: str,
) -> dict[str, Any]:
    """``{"level", "ground_truth", "objects", "points": [{"step", "p_right", "steps_since"}]}`` over ``kept`` (one
    episode's steps, oldest first); no points where the question has no right answer in the room."""
    objects = kept[0].snapshot.objects if kept else ()
    about = question_objects(question.level, question.slots, objects) if question.level else []
    points: list[dict[str, Any]] = []
    if ground_truth is not None and kept:
        probs = agent.probabilities_over_states([k.snapshot.state for k in kept], np.asarray(question.ids), probe)
        right = probs[:, agent.vocab.answers.index(ground_truth)].tolist()
        for k, p in zip(kept, right, strict=True):
            snap = k.snapshot
            points.append(
                {
                    "step": snap.step,
                    "p_right": round(p, 4),
                    "steps_since": question_recency(snap.last_seen, about, snap.step),
                }
            )
    return {"level": question.level, "ground_truth": ground_truth, "objects": list(about), "points": points}

"""One answer update: the probe's answers to a typed question on one step's state, and what is known of it.

``POST /api/sessions/{id}/answer`` replies with it and every stream update carries its fields
(:class:`app.schemas.AnswerUpdate`), so the page reads the same facts under the same names from both.
"""

from __future__ import annotations

from collections.abc import Sequence

from app.questions import TypedQuestion
from app.schemas import Answer, AnswerUpdate
from app.sessions import Session, Snapshot


def answer_update(
    session: Session,
    question: TypedQuestion | None,
    snap: Snapshot,
    top: Sequence[tuple[str, float]] | None = None,
) -> AnswerUpdate:
    """The probe's top 5 for ``question`` on ``snap``'s state (``top`` if already answered), its ground truth in
    the room, its template level and why it has no answer here; every question field null for no question."""
    untrained, probe = not session.agent.trained, session.probe
    if question is None:
        return AnswerUpdate(
            question=None, step=snap.step, answers=None, ground_truth=None, level=None, no_answer=None,
            untrained=untrained, probe=probe,
        )  # fmt: skip
    if top is None:
        top = session.answer(question.ids, snap)
    return AnswerUpdate(
        question=question.text,
        step=snap.step,
        answers=[Answer(answer=a, probability=p) for a, p in top],
        ground_truth=session.ground_truth(question, snap),
        level=question.level,
        no_answer=session.no_answer(question, snap),
        untrained=untrained,
        probe=probe,
    )

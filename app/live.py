"""The question a session follows and the timeline of its top answer.

A stream client's valid question becomes its session's followed question; after every step the
session thread asks the probe about it and appends ``(step, top answer, probability)`` to the
timeline, which starts afresh when the question or the episode changes (each fresh start has a
new ``generation``, so a stream client knows when to resend the timeline from its beginning).
The answers and the timeline travel in the session's :class:`~app.sessions.Snapshot`.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from agents.nets import CoreState
from app.questions import TypedQuestion


class Answerer(Protocol):
    def answer(
        self, state: CoreState, question_ids: np.ndarray, k: int = 5, probe: str = "online"
    ) -> list[tuple[str, float]]: ...


class TimelinePoint(NamedTuple):
    """The probe's most likely answer after one step."""

    step: int
    answer: str
    probability: float


@dataclass(frozen=True)
class LiveAnswers:
    """The followed question's top answers on a snapshot's state, and its timeline so far."""

    question: str
    """The question as the client typed it."""
    answers: tuple[tuple[str, float], ...]
    """The probe's top 5 (answer, probability), most likely first."""
    timeline: tuple[TimelinePoint, ...]
    """One point per step since the question was set or the episode began, oldest first."""
    generation: int
    """Counts the timeline's fresh starts: a change means the old points are gone."""


class QuestionTracker:
    """The followed question and its timeline: set from any thread, recorded by the session thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._question: TypedQuestion | None = None
        self._points: list[TimelinePoint] = []
        self._generation = 0

    @property
    def question(self) -> str | None:
        """The followed question's text, None when none is."""
        with self._lock:
            return None if self._question is None else self._question.text

    @property
    def followed(self) -> TypedQuestion | None:
        """The followed question, None when none is."""
        with self._lock:
            return self._question

    def set(self, question: TypedQuestion) -> bool:
        """Follow ``question``; True if that changed the question (a question is the same by its text)."""
        with self._lock:
            if self._question is not None and self._question.text == question.text:
                return False
            self._question = question
            self._restart()
            return True

    def clear(self, text: str | None = None) -> bool:
        """Stop following a question (only ``text``, if given); True if one was followed."""
        with self._lock:
            if self._question is None or (text is not None and self._question.text != text):
                return False
            self._question = None
            self._restart()
            return True

    def new_episode(self) -> None:
        """Start the timeline afresh (the question stays)."""
        with self._lock:
            self._restart()

    def _restart(self) -> None:
        self._points = []
        self._generation += 1

    def record(self, agent: Answerer, state: CoreState, step: int, probe: str = "online") -> LiveAnswers | None:
        """Answer the followed question on ``state`` with ``probe``, add the step's point; None if none is followed.

        Also None when the question changed while the probe ran: the session answers the new one next.
        """
        with self._lock:
            question, generation = self._question, self._generation
        if question is None:
            return None
        answers = agent.answer(state, np.asarray(question.ids), probe=probe)
        with self._lock:
            if generation != self._generation:
                return None
            if not self._points or step > self._points[-1].step:
                self._points.append(TimelinePoint(step, *answers[0]))
            return LiveAnswers(question.text, tuple(answers), tuple(self._points), generation)

"""Questions in a session's room: their ground truth and why one has none, and what the probe knows of each object.

* :class:`AnswerKey`: the correct answer of a :class:`~app.questions.TypedQuestion` in the episode's room
  (None where it has none) and the reason it has none, each computed once per episode and template question
  (the page asks after every step).
* :class:`KnowledgeTracker`: per episode, the most pixels of each object in view in one frame (the seen-object
  protocol), the last step each was in view (issue 33's memory view) and the probe's probabilities of the right
  colour and shape of each (:mod:`app.knowledge`).

The question the session follows after every step and its timeline are :class:`app.live.QuestionTracker`'s.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.nets import CoreState
from app.agent import InspectedAgent, ProbeKind
from app.knowledge import ObjectQuestions, knowledge, object_questions
from app.questions import TypedQuestion
from app.suggestions import no_answer_reason
from env.questions.seen import SEEN_PIXELS
from env.room_env import RoomEnv
from env.scene import ObjectSpec

CACHE_SIZE = 256
"""Questions remembered per cache before it starts afresh."""
_MISSING = object()


class AnswerKey:
    """The ground truth and the no-answer reason of questions in a room, cached per (episode, question)."""

    def __init__(self, agent: InspectedAgent) -> None:
        self.agent = agent
        self._truth: dict[tuple, str | None] = {}
        self._reason: dict[tuple, str | None] = {}

    def ground_truth(self, question: TypedQuestion, episode: int, objects: Sequence[ObjectSpec]) -> str | None:
        """The correct answer of a template question in this room, None if it is none or ambiguous here."""
        key = (episode, _kinds(objects), question.level, question.slots)
        truth = self._truth.get(key, _MISSING)
        if truth is _MISSING:
            truth = question.ground_truth(objects, self.agent.qcfg)
            self._remember(self._truth, key, truth)
        return truth

    def no_answer(self, question: TypedQuestion, episode: int, objects: Sequence[ObjectSpec]) -> str | None:
        """Why ``question`` has no correct answer in this room ("there is no rubber duck in this room"), None if
        it has one."""
        if self.ground_truth(question, episode, objects) is not None:
            return None
        key = (episode, _kinds(objects), question.level, question.slots)
        reason = self._reason.get(key, _MISSING)
        if reason is _MISSING:
            reason = no_answer_reason(question, objects, self.agent.qcfg)
            self._remember(self._reason, key, reason)
        return reason

    @staticmethod
    def _remember(cache: dict, key: tuple, value: str | None) -> None:
        if len(cache) > CACHE_SIZE:
            cache.clear()
        cache[key] = value


def _kinds(objects: Sequence[ObjectSpec]) -> tuple[tuple[str, str, str], ...]:
    """What the answers of a room depend on besides positions: its objects' shapes, colours and sizes (an edit of
    the room changes them mid-episode)."""
    return tuple((o.shape, o.color, o.size) for o in objects)


class KnowledgeTracker:
    """What the agent has had in view of each object this episode, and what the probe reads of each (one thread)."""

    def __init__(self, agent: InspectedAgent) -> None:
        self.agent = agent
        self.best = np.zeros(0, np.int64)
        """(n,) each object's most pixels in view in one frame so far this episode."""
        self.seen_from: int | None = None
        """The step from which ``best`` is tracked this episode (None: not yet)."""
        self.last_seen = np.zeros(0, np.int64)
        """(n,) the last step each object was in view (at least ``SEEN_PIXELS`` of it in the frame), -1: not yet."""
        self._objects: tuple[ObjectSpec, ...] = ()
        self._questions: ObjectQuestions | None = None

    def new_episode(self, objects: tuple[ObjectSpec, ...]) -> None:
        self._objects = objects
        self.best = np.zeros(len(objects), np.int64)
        self.last_seen = np.full(len(objects), -1, np.int64)
        self._questions, self.seen_from = None, None

    def objects_changed(self, objects: tuple[ObjectSpec, ...]) -> None:
        """The room's objects were edited mid-episode: ask about them as they are now (what was seen stays)."""
        self._objects, self._questions = objects, None

    def see(self, room: RoomEnv, step: int) -> None:
        """Fold this frame's visible pixels per object into the episode's best so far.

        A segmentation render per step (about a millisecond here): the session does it only while someone
        watches what the agent knows, so sessions nobody asks about (a benchmark's) do not pay for it;
        ``seen_from`` is the step it began at this episode (0 for the page, which asks from its first frame).
        """
        pixels = room.physics.visible_pixels(room.segmentation())[: len(self.best)]
        np.maximum(self.best, pixels, out=self.best)
        self.last_seen[: len(pixels)][pixels >= SEEN_PIXELS] = step
        if self.seen_from is None:
            self.seen_from = step

    def knowledge(self, room: RoomEnv, state: CoreState, step: int, probe: ProbeKind) -> dict:
        """What the probe knows of each object on ``state`` (:func:`app.knowledge.knowledge`)."""
        objects = self._objects
        if self._questions is None:
            self._questions = object_questions(objects, self.agent.qcfg, self.agent.vocab)
        poses = room.physics.object_poses()[: len(objects)]
        return knowledge(
            self.agent, state, self._questions, objects, self.best, step,
            self.agent.env_config, poses[:, :2], probe, self.seen_from, last_seen=self.last_seen,
        )  # fmt: skip

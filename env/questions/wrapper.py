"""The question as an observation and the answer alongside (paper, Appendix "Environment": "the
environment provides the ground-truth answer instead of the reward").

:class:`QuestionWrapper` wraps a :class:`env.room_env.RoomEnv`: at every reset it draws a
level, plans a balanced episode (:mod:`env.questions.sample`), passes the plan's
constraint and object count to the room's ``reset`` options, and picks the question
from the room it gets.  Observations gain ``"question"``: the question's token ids,
int64 of length :data:`~env.questions.vocab.MAX_QUESTION_TOKENS`, padded with 0.  The
question text, level, answer and answer id go in ``info`` at every step; the reward is
the room's exploration reward, untouched.

With ``extra_questions=K > 0`` each episode also carries ``K`` more questions of its room for the
probe's many-questions-per-episode mode: ``info["extra_question_tokens"]`` ``[K, 15]`` int64
and ``info["extra_answer_ids"]`` ``[K]`` int64, drawn at reset from the room's answer-balanced pairs
(:func:`env.questions.enumerate_questions`, :func:`env.questions.balanced_subset`), a level uniformly
among those the room has, then a pair uniformly within it; slots the room cannot fill (no balanced
pair at all) hold zeros and answer id -1.  The policy never sees them.

When the room tracks visibility (``EnvConfig.track_visibility``: ``info["visible_pixels"]``), ``info`` also
carries ``"question_seen"`` (bool) and, with extra questions, ``"extra_question_seen"`` ``[K]`` bool: whether
every object the question ranges over had :data:`~env.questions.seen.SEEN_PIXELS` visible pixels in some frame
of the episode so far (the seen-object protocol, :mod:`env.questions.seen`), so that a probe can be asked only
where there is something to know.

The answer is fixed at reset.  Counts, colours and existence cannot change during an
episode, but the agent can carry objects and so change what is near what; the probe
reads the answer of the room as it was drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from env.questions.balance import balanced_subset
from env.questions.config import QuestionConfig
from env.questions.generate import enumerate_questions
from env.questions.sample import episode_constraint, plan_episode, sample_question
from env.questions.seen import question_seen
from env.questions.templates import LEVELS, Question
from env.questions.vocab import MAX_QUESTION_TOKENS, vocabulary
from env.scene import PlacementError

_SEED_SALT = 0x51A  # the wrapper's stream differs from the room's when both are seeded alike
_PLAN_ATTEMPTS = 5  # plans tried per reset before a PlacementError is let through


class QuestionWrapper(gym.Wrapper):
    """Adds a question of one of ``levels`` to each episode of a room environment.

    ``reset`` takes one more option, ``level``, to ask a given level in that episode.
    With the room's ``objects`` or ``scene`` options the room is used as given, and the
    question is any valid one of the level (unbalanced).
    """

    def __init__(
        self,
        env: gym.Env,
        levels: Sequence[str] = LEVELS,
        split: str = "all",
        qcfg: QuestionConfig | None = None,
        extra_questions: int = 0,
    ) -> None:
        super().__init__(env)
        if extra_questions < 0:
            raise ValueError(f"extra_questions must be >= 0, got {extra_questions}")
        self.extra_questions = int(extra_questions)
        unknown = [level for level in levels if level not in LEVELS]
        if unknown or not levels:
            raise ValueError(f"unknown or no levels {unknown}; known levels: {', '.join(LEVELS)}")
        self.levels = tuple(levels)
        self.split = split
        self.env_cfg = env.unwrapped.cfg
        self.qcfg = qcfg or QuestionConfig.for_env(self.env_cfg)
        self.vocab = vocabulary(self.qcfg.count_values)
        spaces = dict(env.observation_space.spaces)
        spaces["question"] = gym.spaces.Box(0, len(self.vocab) - 1, (MAX_QUESTION_TOKENS,), np.int64)
        self.observation_space = gym.spaces.Dict(spaces)
        self.question: Question | None = None
        self._tokens = np.zeros(MAX_QUESTION_TOKENS, dtype=np.int64)
        self._extra_tokens = np.zeros((self.extra_questions, MAX_QUESTION_TOKENS), dtype=np.int64)
        self._extra_answers = np.full(self.extra_questions, -1, dtype=np.int64)
        self._extra: list[Question | None] = [None] * self.extra_questions
        self._objects: list[Any] = []
        self._best_pixels = np.zeros(0, dtype=np.int64)  # each object's most visible pixels in a frame so far
        self._rng = np.random.default_rng()
        self.replans = 0
        """Resets that needed a second plan because the first could not be placed (rare; for diagnostics)."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([seed, _SEED_SALT])
        options = dict(options or {})
        level = options.pop("level", None) or self.levels[int(self._rng.integers(len(self.levels)))]
        given_room = "objects" in options or "scene" in options
        for attempt in range(_PLAN_ATTEMPTS):
            plan = plan_episode(self._rng, level, self.env_cfg, self.split, self.qcfg)
            if not given_room:
                options.update(constraint=episode_constraint(plan), num_objects=plan.num_objects)
            try:
                # Only the first attempt reseeds the room; a retry continues its random stream.
                obs, info = self.env.reset(seed=seed if attempt == 0 else None, options=options)
                break
            except PlacementError:
                # A rare plan (a count of 3 in a small room) can exhaust the placement tries: draw
                # another plan of the same level rather than end a training run.
                if given_room or attempt == _PLAN_ATTEMPTS - 1:
                    raise
                self.replans += 1
        objects = info["objects"]
        self._objects = list(objects)
        self._best_pixels = np.zeros(len(objects), dtype=np.int64)
        self._track(info)
        question = sample_question(self._rng, objects, level if given_room else plan, self.split, self.qcfg)
        if question is None:
            raise ValueError(f"the given room has no valid {level!r} question")
        self.question = question
        self._tokens = self.vocab.encode(question.text)
        if self.extra_questions:
            self._draw_extra(objects)
        return self._observe(obs), self._info(info)

    def _draw_extra(self, objects: Sequence[Any]) -> None:
        """Fill the ``extra_questions`` slots from the room's balanced pairs, level-uniform (module docstring)."""
        pairs = balanced_subset(
            self._rng, objects, enumerate_questions(objects, self.qcfg, self.split, self.levels), self.qcfg
        )
        by_level: dict[str, list[Question]] = {}
        for q in pairs:
            by_level.setdefault(q.level, []).append(q)
        self._extra_tokens[:] = 0
        self._extra_answers[:] = -1
        self._extra = [None] * self.extra_questions
        if not by_level:
            return
        levels = sorted(by_level)
        for k in range(self.extra_questions):
            choices = by_level[levels[int(self._rng.integers(len(levels)))]]
            q = choices[int(self._rng.integers(len(choices)))]
            self._extra_tokens[k] = self.vocab.encode(q.text)
            self._extra_answers[k] = self.vocab.answer_id(q.answer)
            self._extra[k] = q

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._track(info)
        return self._observe(obs), reward, terminated, truncated, self._info(info)

    def _track(self, info: dict[str, Any]) -> None:
        """Fold this frame's visible pixels per object into the episode's best so far (rooms that track them)."""
        if "visible_pixels" in info:
            pixels = np.asarray(info["visible_pixels"], dtype=np.int64)[: len(self._best_pixels)]
            np.maximum(self._best_pixels, pixels, out=self._best_pixels)

    def _seen(self, q: Question) -> bool:
        return question_seen(q.level, q.slots, self._objects, self._best_pixels)

    def _observe(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {**obs, "question": self._tokens.copy()}

    def _info(self, info: dict[str, Any]) -> dict[str, Any]:
        q = self.question
        if q is None:
            raise RuntimeError("call reset() before step()")
        out = {
            **info,
            "level": q.level,
            "question": q.text,
            "answer": q.answer,
            "answer_id": self.vocab.answer_id(q.answer),
            "slots": q.slots,
        }
        if self.extra_questions:
            out["extra_question_tokens"] = self._extra_tokens.copy()
            out["extra_answer_ids"] = self._extra_answers.copy()
        if "visible_pixels" in info:
            out["question_seen"] = self._seen(q)
            if self.extra_questions:
                out["extra_question_seen"] = np.array([e is not None and self._seen(e) for e in self._extra])
        return out

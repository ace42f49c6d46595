"""One question per episode, answer-balanced (paper, Appendix "Object creation and placement").

An episode of one level is drawn in three steps: :func:`plan_episode` fixes the
number of objects and, where needed, the answer or the question's first slot;
:func:`episode_constraint` is the room's placement-constraint hook, true once the
room has a valid question matching the plan (the room is regenerated until it
holds, like the paper's "only one cushion is close to the bed"); and
:func:`sample_question` picks uniformly among the matching questions.

Balancing against question-only bias is by construction, so that for every
question string ``q`` the answer is uniform over the answers ``q`` can have:

- Counting, existence and comparison levels draw the answer first.  Rooms draw
  shapes and colours i.i.d. uniformly, so relabelling shapes (colours) leaves the
  room distribution unchanged: given the answer, every question string is equally
  likely, hence ``P(answer | q) = P(answer)``, uniform.
- ``shape`` draws the colour (the question) first and requires the one object of
  that colour to have a shape allowed by the split; by the same symmetry its shape
  is uniform over the allowed shapes.
- ``color``, ``near_color`` and ``near_shape`` need no plan: the answer's
  attribute plays no part in the question's validity, so it is uniform already.

:mod:`env.questions.balance` turns this into the analytic question-only ceiling.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from env.config import EnvConfig
from env.questions.config import QuestionConfig
from env.questions.generate import enumerate_level
from env.questions.split import compositional_split
from env.questions.templates import LEVELS, Question, answer_set, answerable_slots
from env.scene import ObjectSpec, sample_scene

Constraint = Callable[[list[ObjectSpec]], bool]
RoomSampler = Callable[[np.random.Generator, EnvConfig, Constraint | None, int | None], list[ObjectSpec]]

#: Levels whose answer is drawn before the room.
ANSWER_FIRST: frozenset[str] = frozenset(
    {"count_shape", "count_color", "existence_shape", "compare_n_color", "compare_n_shape"}
)
#: Levels whose question (first slot) is drawn before the room.
QUESTION_FIRST: frozenset[str] = frozenset({"shape"})


@dataclass(frozen=True)
class EpisodePlan:
    """What is fixed before an episode's room is drawn."""

    level: str
    """The level asked in this episode."""
    num_objects: int | None = None
    """Objects in the room (``None``: the room's own choice)."""
    answer: str | None = None
    """The answer the question must have (answer-first levels)."""
    subject: str | None = None
    """The question's first slot (question-first levels)."""
    split: str = "all"
    """Compositional split of ``shape`` questions: "all", "train" or "test"."""
    qcfg: QuestionConfig = field(default_factory=QuestionConfig)
    """What makes a question valid (near and far distances, count values, split seed)."""

    def matches(self, question: Question) -> bool:
        """Whether ``question`` fulfils the plan."""
        return (self.answer is None or question.answer == self.answer) and (
            self.subject is None or question.slots[0] == self.subject
        )


def plan_episode(
    rng: np.random.Generator,
    level: str,
    env_cfg: EnvConfig,
    split: str = "all",
    qcfg: QuestionConfig | None = None,
) -> EpisodePlan:
    """Draw the number of objects and, for balanced levels, the answer or the question's colour."""
    if level not in LEVELS:
        raise ValueError(f"unknown level {level!r}; known levels: {', '.join(LEVELS)}")
    qcfg = qcfg or QuestionConfig.for_env(env_cfg)
    allowed = compositional_split(qcfg.split_seed, qcfg.split_holdout).allowed(split)  # validates ``split``
    lo, hi = qcfg.object_range(level, env_cfg)
    num_objects = int(rng.integers(lo, hi + 1))
    answer = subject = None
    if level in ANSWER_FIRST:
        answers = answer_set(level, qcfg.count_values)
        answer = answers[int(rng.integers(len(answers)))]
    elif level in QUESTION_FIRST:
        # Colours whose ``shape`` question has an answer among the room's shapes under the split (all ten unless
        # a shape subset leaves a colour no held-out pair), in catalogue order.
        colors = [q[0] for q in answerable_slots(level, allowed, qcfg.count_values, qcfg.shape_kinds)]
        subject = colors[int(rng.integers(len(colors)))]
    return EpisodePlan(level, num_objects, answer, subject, split, qcfg)


def _candidates(objects: Sequence[ObjectSpec], plan: EpisodePlan) -> Iterator[Question]:
    qcfg = plan.qcfg
    allowed = compositional_split(qcfg.split_seed, qcfg.split_holdout).allowed(plan.split)
    return (q for q in enumerate_level(objects, plan.level, qcfg, allowed) if plan.matches(q))


def episode_constraint(plan: EpisodePlan) -> Constraint:
    """The placement-constraint hook: true when the room has a valid question fulfilling ``plan``."""

    def constraint(objects: list[ObjectSpec]) -> bool:
        return any(True for _ in _candidates(objects, plan))

    return constraint


def sample_question(
    rng: np.random.Generator,
    objects: Sequence[ObjectSpec],
    plan: EpisodePlan | str,
    split: str = "all",
    qcfg: QuestionConfig | None = None,
) -> Question | None:
    """A question uniformly among the room's valid ones that fulfil ``plan`` (``None`` if there is none).

    ``plan`` may be a bare level name: any valid question of that level (with ``split``
    and ``qcfg``), not balanced.
    """
    if isinstance(plan, str):
        plan = EpisodePlan(level=plan, split=split, qcfg=qcfg or QuestionConfig())
    candidates = list(_candidates(objects, plan))
    if not candidates:
        return None
    return candidates[int(rng.integers(len(candidates)))]


def scene_sampler(
    rng: np.random.Generator, env_cfg: EnvConfig, constraint: Constraint | None, num_objects: int | None
) -> list[ObjectSpec]:
    """The room's own scene sampler, :func:`env.scene.sample_scene`, as a list of objects."""
    return list(sample_scene(rng, env_cfg, constraint=constraint, num_objects=num_objects).objects)


def sample_episode(
    rng: np.random.Generator,
    level: str,
    env_cfg: EnvConfig,
    split: str = "all",
    qcfg: QuestionConfig | None = None,
    draw_room: RoomSampler = scene_sampler,
) -> tuple[list[ObjectSpec], Question]:
    """A room and one balanced question of ``level`` about it.

    Raises the room's ``PlacementError`` (a ``ValueError``) if no room fulfils the plan.
    """
    qcfg = qcfg or QuestionConfig.for_env(env_cfg)
    plan = plan_episode(rng, level, env_cfg, split, qcfg)
    objects = draw_room(rng, env_cfg, episode_constraint(plan), plan.num_objects)
    question = sample_question(rng, objects, plan)
    if question is None:
        raise RuntimeError(f"the room sampler returned a room that breaks the {level} constraint")
    return objects, question

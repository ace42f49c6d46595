"""Answer balance and the question-only ceiling (paper, Section 5.1, the "Question-only" baseline).

The ceiling of a model that sees only the question is ``sum_q P(q) max_a P(a | q)``
over the generator's distribution.

- The episode sampler (:mod:`env.questions.sample`) makes ``P(a | q)`` uniform over
  the answers ``q`` can have (:func:`env.questions.templates.reachable_answers`)
  and ``P(q)`` uniform, so its ceiling is exactly ``mean_q 1 / |A(q)|``
  (:func:`question_only_ceiling`).
- The many-questions mode (every valid pair of a room,
  :func:`env.questions.generate.enumerate_questions`)
  is skewed: most shapes are absent from a room, so "no" and "0" dominate.  In a
  room of ``n`` objects drawn i.i.d. uniformly, ``P(a | q, n)`` is the same for
  every question string of a level (the symmetry of relabelling shapes or colours)
  and has a closed form (:func:`enumeration_answer_probs`); :func:`balanced_subset`
  keeps each pair with probability ``min_a' P(a' | n) / P(a | n)``, which makes it
  uniform (CLEVR-style rejection, done analytically).  It assumes rooms drawn
  without a constraint.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Hashable, Iterable, Sequence

import numpy as np

from env.catalog import COLORS
from env.questions.config import QuestionConfig
from env.questions.split import compositional_split
from env.questions.templates import LEVELS, NO, YES, Question, answerable_slots
from env.scene import ObjectSpec

#: Levels whose answers are skewed in unconstrained rooms (the rest are uniform by symmetry).
SKEWED_LEVELS: tuple[str, ...] = (
    "count_shape",
    "count_color",
    "existence_shape",
    "compare_n_color",
    "compare_n_shape",
)


def balanced_answer_distribution(
    level: str, split: str = "all", qcfg: QuestionConfig | None = None
) -> dict[tuple[tuple[str, ...], str], float]:
    """The episode sampler's joint ``P(q, a)``: ``q`` uniform, ``a`` uniform over ``q``'s reachable ones."""
    qcfg = qcfg or QuestionConfig()
    allowed = compositional_split(qcfg.split_seed, qcfg.split_holdout).allowed(split) if level == "shape" else None
    reachable = answerable_slots(level, allowed, qcfg.count_values, qcfg.shape_kinds)
    joint: dict[tuple[tuple[str, ...], str], float] = {}
    for q, answers in reachable.items():
        for a in answers:
            joint[(q, a)] = 1.0 / (len(reachable) * len(answers))
    return joint


def question_only_ceiling(level: str, split: str = "all", qcfg: QuestionConfig | None = None) -> float:
    """``sum_q P(q) max_a P(a | q)`` of the episode sampler (exact)."""
    best: dict[tuple[str, ...], float] = {}
    for (q, _), p in balanced_answer_distribution(level, split, qcfg).items():
        best[q] = max(best.get(q, 0.0), p)
    return sum(best.values())


def majority_answer_hits(
    train_questions: Sequence[Hashable],
    train_answers: Sequence[Hashable],
    test_questions: Sequence[Hashable],
    test_answers: Sequence[Hashable],
) -> list[bool]:
    """The empirical question-only baseline: is each test pair's answer its question's majority answer in training?

    A question unseen in training gets the training set's majority answer (none when the training set is empty).
    This is what a question-only model fitted to a finite training set could reach, beside the analytic
    :func:`question_only_ceiling`.
    """
    by_question: dict[Hashable, Counter[Hashable]] = defaultdict(Counter)
    overall: Counter[Hashable] = Counter()
    for q, a in zip(train_questions, train_answers, strict=True):
        by_question[q][a] += 1
        overall[a] += 1
    fallback = overall.most_common(1)[0][0] if overall else None
    return [
        (by_question[q].most_common(1)[0][0] if q in by_question else fallback) == a
        for q, a in zip(test_questions, test_answers, strict=True)
    ]


def entropy_bits(counts: Iterable[float]) -> float:
    """Shannon entropy, bits, of unnormalised non-negative weights."""
    weights = np.array([c for c in counts if c > 0], dtype=float)
    if weights.size == 0:
        return 0.0
    p = weights / weights.sum()
    return float(-(p * np.log2(p)).sum())


def answer_entropy(level: str, split: str = "all", qcfg: QuestionConfig | None = None) -> float:
    """Entropy, bits, of the episode sampler's answer marginal ``P(a)`` (exact)."""
    marginal: Counter[str] = Counter()
    for (_, a), p in balanced_answer_distribution(level, split, qcfg).items():
        marginal[a] += p
    return entropy_bits(marginal.values())


def _pair_equal_prob(n: int, p: float, k: int) -> float:
    """P(two given kinds, each of probability ``p``, both occur exactly ``k`` times among ``n`` objects)."""
    if 2 * k > n:
        return 0.0
    return math.comb(n, k) * math.comb(n - k, k) * p ** (2 * k) * (1 - 2 * p) ** (n - 2 * k)


def enumeration_answer_probs(level: str, n_objects: int, qcfg: QuestionConfig | None = None) -> dict[str, float]:
    """``P(a | q valid)`` for any question string of a skewed level, ``n_objects`` i.i.d. uniform objects."""
    qcfg = qcfg or QuestionConfig()
    n = n_objects
    kinds = len(qcfg.shape_kinds) if level.endswith("shape") else len(COLORS)
    p = 1.0 / kinds
    if level in ("count_shape", "count_color"):
        raw = {str(k): math.comb(n, k) * p**k * (1 - p) ** (n - k) if k <= n else 0.0 for k in qcfg.count_values}
    elif level == "existence_shape":
        raw = {YES: 1 - (1 - p) ** n, NO: (1 - p) ** n}
    elif level in ("compare_n_color", "compare_n_shape"):
        equal = [_pair_equal_prob(n, p, k) for k in range(n // 2 + 1)]
        raw = {YES: sum(equal[1:]), NO: 1 - sum(equal)}
    else:
        raise ValueError(f"{level!r} is not one of the skewed levels {SKEWED_LEVELS}")
    total = sum(raw.values())
    return {a: v / total for a, v in raw.items()} if total > 0 else raw


def balanced_subset(
    rng: np.random.Generator,
    objects: Sequence[ObjectSpec],
    questions: Sequence[Question],
    qcfg: QuestionConfig | None = None,
) -> list[Question]:
    """The pairs of a room kept by answer-balancing rejection (see the module docstring).

    A skewed level keeps no pair from rooms too small for one of its answers (a count of 3
    among 2 objects), since keeping the others would skew it towards small counts.
    """
    qcfg = qcfg or QuestionConfig()
    accept: dict[str, dict[str, float]] = {}
    for level in SKEWED_LEVELS:
        probs = enumeration_answer_probs(level, len(objects), qcfg)
        floor = min(probs.values())
        accept[level] = {a: (floor / v if v > 0 else 0.0) for a, v in probs.items()}
    kept = []
    for q in questions:
        if q.level not in accept or rng.random() < accept[q.level][q.answer]:
            kept.append(q)
    return kept


def measured_stats(
    room_questions: Sequence[Sequence[Question]], split: str = "all", qcfg: QuestionConfig | None = None
) -> dict[str, dict[str, float]]:
    """Per level, over the enumerated questions of a sample of rooms: questions per room, and the answer
    entropy and question-only ceiling of the unbalanced many-questions mode.

    The unbalanced ceiling pools answers over question strings, exact by the symmetry in the module
    docstring; for the levels that are uniform by symmetry it equals the analytic one.
    """
    per_level: dict[str, Counter[str]] = {level: Counter() for level in LEVELS}
    for questions in room_questions:
        for q in questions:
            per_level[q.level][q.answer] += 1
    stats = {}
    for level in LEVELS:
        answers = per_level[level]
        total = sum(answers.values())
        if level in SKEWED_LEVELS:
            ceiling = max(answers.values()) / total if total else float("nan")
        else:
            ceiling = question_only_ceiling(level, split, qcfg)
        stats[level] = {
            "questions_per_room": total / max(len(room_questions), 1),
            "answer_entropy_unbalanced": entropy_bits(answers.values()),
            "question_only_ceiling_unbalanced": ceiling,
        }
    return stats

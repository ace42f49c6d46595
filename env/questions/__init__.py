"""The question suite of the paper's Table 1: templates, unambiguous generation, balancing,
vocabulary and the compositional split (paper, Sections 3 and 5.2)."""

from env.questions.balance import answer_entropy, balanced_subset, majority_answer_hits, question_only_ceiling
from env.questions.config import QuestionConfig
from env.questions.generate import enumerate_level, enumerate_questions, footprint_gap, match_question
from env.questions.sample import (
    EpisodePlan,
    episode_constraint,
    plan_episode,
    sample_episode,
    sample_question,
)
from env.questions.split import CompositionalSplit, compositional_split
from env.questions.templates import LEVELS, PAPER_TEMPLATE_SPACE, Question, render, template_space
from env.questions.vocab import MAX_QUESTION_TOKENS, QuestionTextError, Vocabulary, vocabulary

__all__ = [
    "LEVELS",
    "MAX_QUESTION_TOKENS",
    "PAPER_TEMPLATE_SPACE",
    "CompositionalSplit",
    "EpisodePlan",
    "Question",
    "QuestionConfig",
    "QuestionTextError",
    "Vocabulary",
    "answer_entropy",
    "balanced_subset",
    "compositional_split",
    "enumerate_level",
    "enumerate_questions",
    "episode_constraint",
    "footprint_gap",
    "majority_answer_hits",
    "match_question",
    "plan_episode",
    "question_only_ceiling",
    "render",
    "sample_episode",
    "sample_question",
    "template_space",
    "vocabulary",
]

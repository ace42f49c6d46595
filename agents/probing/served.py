"""The probabilities a probe's answers are served with: what the app's bars show, and what ``agents.evaluate`` and
``agents.probe calibrate`` score where a calibration masks (issue 33).

``softmax(answer logits / T)`` over the answer entries of the vocabulary, ``T`` the temperature of the question's
level (:class:`agents.probing.temperature.Temperatures`).  Where the temperatures say ``"answer_mask": "level"``, a
question of a level is answered over the answers its level can have in the agent's rooms only (the answers of the
episode sampler's balanced distribution of the level: 0 to 3 for a count, yes or no, the room's colours or shapes),
each level's temperature fitted on that softmax (:func:`fit_level_temperature`); a question of no template keeps
every answer.  The app (``app.agent.InspectedAgent.served_probabilities``), its audit and refit (``app.audit``,
``app.recalibrate``), the evaluation and the calibration all call :func:`served_probabilities`: one definition, so
an ECE measured by one tool is the ECE of the bars the page shows.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from agents.probing.temperature import Temperatures, fit_temperature
from env.config import EnvConfig
from env.questions.balance import balanced_answer_distribution
from env.questions.config import QuestionConfig
from env.questions.vocab import Vocabulary, vocabulary

MASKED_RANGE = (0.05, 1000.0)
"""Temperatures searched for a level over its own answers: one whose confidence carries no ranking fits a very
large T (an even spread over the level's answers)."""


class LevelAnswers:
    """The answers a question of each level can have in the rooms of one question config, as masks over the
    vocabulary's answer entries (``vocab.answers``' order)."""

    def __init__(self, vocab: Vocabulary, qcfg: QuestionConfig) -> None:
        self.vocab, self.qcfg = vocab, qcfg
        self.columns = torch.tensor([vocab.entries.index(a) for a in vocab.answers], dtype=torch.long)
        """The vocabulary entry id of each answer: ``logits[:, columns]`` are a probe's answer logits."""
        self._masks: dict[str, Tensor] = {}

    @classmethod
    def for_env(cls, env_cfg: EnvConfig) -> LevelAnswers:
        """The answers of a room config's questions (its :meth:`QuestionConfig.for_env` and vocabulary)."""
        qcfg = QuestionConfig.for_env(env_cfg)
        return cls(vocabulary(qcfg.count_values), qcfg)

    def allowed(self, level: str | None) -> Tensor:
        """``[answers]`` bool: the answers a question of ``level`` can have (every answer for no template)."""
        if level is None:
            return torch.ones(len(self.vocab.answers), dtype=torch.bool)
        if level not in self._masks:
            possible = {a for _, a in balanced_answer_distribution(level, "all", self.qcfg)}
            self._masks[level] = torch.tensor([a in possible for a in self.vocab.answers])
        return self._masks[level]

    def masked(self, logits: Tensor, levels: Sequence[str | None]) -> Tensor:
        """Answer logits ``[N, answers]`` with every answer row i's level cannot have at minus infinity."""
        allowed = torch.stack([self.allowed(level) for level in levels])  # [N, answers]
        return logits.masked_fill(~allowed, float("-inf"))

    def answer_logits(self, entry_logits: Tensor, entry_ids: Tensor) -> tuple[Tensor, Tensor]:
        """A probe's logits over the whole vocabulary ``[N, V]`` and right answers as entry ids ``[N]``, as answer
        logits ``[N, answers]`` and answer indices ``[N]`` (what :func:`served_probabilities` takes)."""
        index = torch.full((len(self.vocab.entries),), -1, dtype=torch.long)
        index[self.columns] = torch.arange(len(self.columns))
        truth = index[entry_ids.long()]
        if (truth < 0).any():
            raise ValueError("a right answer is no answer entry of the vocabulary")
        return entry_logits[:, self.columns], truth


def served_probabilities(
    logits: Tensor, levels: Sequence[str | None], temperatures: Temperatures, answers: LevelAnswers
) -> Tensor:
    """The served probabilities ``[N, answers]`` of answer logits ``[N, answers]`` of questions of ``levels``: the
    softmax of each row divided by its level's temperature, over the answers its level can have where
    ``temperatures.answer_mask`` says so, else over every answer."""
    if len(levels) != len(logits):
        raise ValueError(f"{len(logits)} rows of logits but {len(levels)} levels")
    temps = torch.tensor([[temperatures.of(level)] for level in levels], dtype=logits.dtype)
    if temperatures.answer_mask:
        logits = answers.masked(logits, levels)
    return torch.softmax(logits / temps, dim=-1)


def fit_level_temperature(logits: Tensor, truth: Tensor, level: str, answers: LevelAnswers) -> float:
    """The temperature of ``level`` over its own answers: the ``T`` in :data:`MASKED_RANGE` minimising the NLL of
    ``truth`` ``[N]`` (answer indices) under the masked softmax of answer logits ``[N, answers]``."""
    masked = answers.masked(logits.double(), [level] * len(logits)).clamp_min(-1e9)  # exp(-1e9 / T) is 0 anyway
    return fit_temperature(masked, truth, bounds=MASKED_RANGE)


def nll(probs: Tensor, truth: Tensor) -> float:
    """Mean negative log-likelihood of ``truth`` ``[N]`` under probabilities ``[N, K]``."""
    return float(-probs.double().gather(1, truth.long()[:, None]).clamp_min(1e-300).log().mean())

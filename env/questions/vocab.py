"""Words to ids for the QA probe (paper, Section 4 "QA network architecture" and Appendix "QA decoder").

One vocabulary covers question words and answers, so the probe's answer softmax
is over the same ids as its input embedding.  Questions are split into words
(lower case, punctuation dropped); multi-word shape names are several question
words ("rubber", "duck") but a single answer entry ("rubber duck").  Id 0 is
padding; questions are at most :data:`MAX_QUESTION_TOKENS` words.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from env.questions.templates import LEVELS, answer_set, question_slots, render

MAX_QUESTION_TOKENS = 15
MAX_VOCABULARY = 1000
PAD = "<pad>"

_WORD = re.compile(r"[a-z0-9]+")


class QuestionTextError(ValueError):
    """A question that cannot be tokenized; ``words`` are the offending words (none for an empty question)."""

    def __init__(self, message: str, words: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.words = words


def normalise(text: str) -> str:
    """Lower-case words separated by single spaces, punctuation dropped."""
    return " ".join(_WORD.findall(text.lower()))


@dataclass(frozen=True)
class Vocabulary:
    """Entries in id order; id 0 is padding."""

    entries: tuple[str, ...]
    """The vocabulary, ``entries[i]`` being the word or answer with id ``i``."""
    answers: tuple[str, ...]
    """The answer entries (colours, shape names, counts, yes/no), in id order."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "_ids", {e: i for i, e in enumerate(self.entries)})

    def __len__(self) -> int:
        return len(self.entries)

    def tokenize(self, text: str) -> list[str]:
        """The question's words; raises :class:`QuestionTextError` for empty, over-long or unknown words."""
        words = normalise(text).split()
        if not words:
            raise QuestionTextError("the question is empty: type a question such as 'What is the color of the chair?'")
        unknown = tuple(dict.fromkeys(w for w in words if w not in self._ids))
        if unknown:
            raise QuestionTextError(self._unknown_message(unknown), unknown)
        if len(words) > MAX_QUESTION_TOKENS:
            extra = tuple(words[MAX_QUESTION_TOKENS:])
            raise QuestionTextError(
                f"the question has {len(words)} words but at most {MAX_QUESTION_TOKENS} are allowed; "
                f"words past the limit: {' '.join(extra)}",
                extra,
            )
        return words

    def _unknown_message(self, unknown: tuple[str, ...]) -> str:
        known = [e for e in self.entries[1:] if " " not in e]
        hints = []
        for word in unknown:
            close = difflib.get_close_matches(word, known, n=1)
            hints.append(f"'{word}' (did you mean '{close[0]}'?)" if close else f"'{word}'")
        return f"unknown words: {', '.join(hints)}"

    def encode(self, text: str) -> np.ndarray:
        """The question as ``MAX_QUESTION_TOKENS`` int64 ids, padded with 0."""
        ids = np.zeros(MAX_QUESTION_TOKENS, dtype=np.int64)
        words = self.tokenize(text)
        ids[: len(words)] = [self._ids[w] for w in words]
        return ids

    def decode(self, ids: np.ndarray | list[int]) -> str:
        """The words of the non-padding ids, space separated (:meth:`encode`'s inverse up to case and '?')."""
        return " ".join(self.entries[int(i)] for i in ids if int(i) != 0)

    def answer_id(self, answer: str) -> int:
        """The id of an answer entry; raises :class:`QuestionTextError` for anything else."""
        if answer not in self.answers:
            raise QuestionTextError(f"unknown answer '{answer}'", (answer,))
        return self._ids[answer]

    def answer(self, answer_id: int) -> str:
        """The answer entry with id ``answer_id``."""
        entry = self.entries[int(answer_id)]
        if entry not in self.answers:
            raise ValueError(f"id {answer_id} is the word '{entry}', not an answer")
        return entry


def build_vocabulary(count_values: tuple[int, ...] = (0, 1, 2, 3)) -> Vocabulary:
    """Every word of every template question plus every answer, sorted after the padding entry."""
    words: set[str] = set()
    answers: set[str] = set()
    for level in LEVELS:
        answers.update(answer_set(level, count_values))
        for slots in question_slots(level):
            words.update(normalise(render(level, slots)).split())
    entries = (PAD, *sorted(words | answers))
    if len(entries) > MAX_VOCABULARY:
        raise ValueError(f"vocabulary of {len(entries)} entries exceeds {MAX_VOCABULARY}")
    return Vocabulary(entries=entries, answers=tuple(e for e in entries if e in answers))


@lru_cache(maxsize=4)
def vocabulary(count_values: tuple[int, ...] = (0, 1, 2, 3)) -> Vocabulary:
    """The shared vocabulary (cached)."""
    return build_vocabulary(count_values)

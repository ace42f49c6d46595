"""A typed question: checked, tokenised and read as its template once, where it enters.

:func:`check_question` is the one door: it refuses what the probe cannot take with a
:class:`QuestionRejected`, whose :meth:`~QuestionRejected.detail` is the JSON body of a 422 (a message
a person can act on, the offending words or characters and suggested replacements), and returns a
:class:`TypedQuestion` holding the text, the probe's token ids, and the template level and slots the
text reads as.  Everything downstream (the probe, the ground truth, the no-answer reason, the level
shown beside the answers) takes that object instead of reading the text again.
"""

from __future__ import annotations

import difflib
import re
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from env.questions.config import QuestionConfig
from env.questions.generate import enumerate_level
from env.questions.templates import LEVELS, Question, question_slots, render
from env.questions.vocab import QuestionTextError, Vocabulary, normalise
from env.scene import ObjectSpec

# Letters, digits, spaces and the punctuation a typed English question may carry.
_ALLOWED = re.compile(r"[A-Za-z0-9 ?.,!'\-]")


class QuestionRejected(ValueError):
    """A question the probe cannot take, with what to change."""

    def __init__(self, message: str, unknown_words: tuple[str, ...] = (), suggestions: dict | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.unknown_words = unknown_words
        self.suggestions = suggestions or {}

    def detail(self) -> dict[str, Any]:
        """The 422 body."""
        return {"message": self.message, "unknown_words": list(self.unknown_words), "suggestions": self.suggestions}


def _describe(ch: str) -> str:
    if not ch.isprintable():
        return f"a control character (U+{ord(ch):04X})"
    return f"'{ch}' ({unicodedata.name(ch, f'U+{ord(ch):04X}').lower()})"


def _singular_words(vocab: Vocabulary) -> list[str]:
    """The single question words, without plurals whose singular is a word too ("footballs" beside "football")."""
    known = [e for e in vocab.entries[1:] if " " not in e]
    words = set(known)
    return [w for w in known if not (w.endswith("s") and (w[:-1] in words or w[:-2] in words))]


def suggestions_for(words: tuple[str, ...], vocab: Vocabulary, n: int = 3) -> dict[str, list[str]]:
    """Close vocabulary words for each unknown word: every word that contains it ("ball": basketball,
    football, tennisball), then spelling neighbours (difflib), at most ``max(n, containing)`` of them."""
    known = _singular_words(vocab)
    out = {}
    for w in words:
        containing = sorted(k for k in known if len(w) >= 3 and w in k and k != w)
        close = [k for k in difflib.get_close_matches(w, known, n=n) if k not in containing]
        out[w] = (containing + close)[: max(n, len(containing))]
    return out


def _unknown_message(suggestions: dict[str, list[str]]) -> str:
    """ "unknown words: 'ball' (did you mean 'basketball', 'football' or 'tennisball'?)"."""
    hints = []
    for word, close in suggestions.items():
        quoted = [f"'{c}'" for c in close]
        options = " or ".join([", ".join(quoted[:-1]), quoted[-1]] if len(quoted) > 1 else quoted)
        hints.append(f"'{word}' (did you mean {options}?)" if close else f"'{word}'")
    return f"unknown words: {', '.join(hints)}"


@lru_cache(maxsize=1)
def template_index() -> dict[str, tuple[str, tuple[str, ...]]]:
    """Every template question over the whole catalogue, normalised text -> (level, slots) (about 5,600)."""
    return {normalise(render(level, slots)): (level, slots) for level in LEVELS for slots in question_slots(level)}


def parse_question(text: str) -> tuple[str, tuple[str, ...]] | None:
    """The (level, slots) ``text`` reads as (case and punctuation ignored), None for no template question."""
    return template_index().get(normalise(text))


def room_question(
    level: str, slots: tuple[str, ...], objects: Sequence[ObjectSpec], qcfg: QuestionConfig
) -> Question | None:
    """The room's valid question of template ``level`` with ``slots`` (one correct answer here), if it has one.

    What :func:`env.questions.generate.match_question` finds for the text, without reading the text again.
    """
    return next((q for q in enumerate_level(objects, level, qcfg) if q.slots == slots), None)


@dataclass(frozen=True)
class TypedQuestion:
    """A question a person typed, checked and read once (:func:`check_question`); immutable and hashable."""

    text: str
    """As typed (shown back as is)."""
    ids: tuple[int, ...]
    """The probe's token ids, padded with 0 (:meth:`env.questions.vocab.Vocabulary.encode`)."""
    level: str | None
    """The template it reads as (one of :data:`~env.questions.templates.LEVELS`); None: no template question."""
    slots: tuple[str, ...]
    """The template's fillers in the order of the text ("rubber duck", "bed"); () for no template question."""

    def __post_init__(self) -> None:
        if self.level is not None and self.level not in LEVELS:
            raise ValueError(f"unknown level {self.level!r}; choose one of {', '.join(LEVELS)}")
        if (self.level is None) != (not self.slots):
            raise ValueError(f"a template question has slots and no other question has: {self.level!r}, {self.slots!r}")
        if not self.ids:
            raise ValueError("a question has token ids")

    @classmethod
    def read(cls, text: str, ids: Sequence[int] | np.ndarray) -> TypedQuestion:
        """``text`` (already checked; ``ids`` its tokens) read as its template."""
        level, slots = parse_question(text) or (None, ())
        return cls(text, tuple(int(i) for i in np.asarray(ids).ravel()), level, slots)

    def room_question(self, objects: Sequence[ObjectSpec], qcfg: QuestionConfig) -> Question | None:
        """The room's valid question this reads as, None where it has none (no template, ambiguous, out of range)."""
        return None if self.level is None else room_question(self.level, self.slots, objects, qcfg)

    def ground_truth(self, objects: Sequence[ObjectSpec], qcfg: QuestionConfig) -> str | None:
        """The correct answer in a room of ``objects``, None where it has none."""
        q = self.room_question(objects, qcfg)
        return None if q is None else q.answer


def check_question(text: str, vocab: Vocabulary, max_chars: int = 200) -> TypedQuestion:
    """The question, tokenised and read as its template, or :class:`QuestionRejected` saying what to change."""
    if not isinstance(text, str) or not text.strip():
        raise QuestionRejected("the question is empty: type a question such as 'What is the color of the chair?'")
    if len(text) > max_chars:
        raise QuestionRejected(f"the question has {len(text)} characters; at most {max_chars} are allowed")
    odd = sorted({ch for ch in text if not _ALLOWED.fullmatch(ch)})
    if odd:
        shown = ", ".join(_describe(ch) for ch in odd[:10])
        raise QuestionRejected(f"the question has characters that cannot be part of a question: {shown}")
    try:
        ids = vocab.encode(text)
    except QuestionTextError as e:
        if not str(e).startswith("unknown words"):
            raise QuestionRejected(str(e)) from e
        suggestions = suggestions_for(tuple(e.words), vocab)
        raise QuestionRejected(_unknown_message(suggestions), tuple(e.words), suggestions) from e
    return TypedQuestion.read(text, ids)

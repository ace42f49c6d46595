"""Checking a typed question before the probe sees it.

Every refusal is a :class:`QuestionRejected` whose :meth:`~QuestionRejected.detail` is the
JSON body of a 422: a message a person can act on, the offending words or characters and
suggested replacements.
"""

from __future__ import annotations

import difflib
import re
import unicodedata
from typing import Any

import numpy as np

from env.questions.vocab import QuestionTextError, Vocabulary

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


def suggestions_for(words: tuple[str, ...], vocab: Vocabulary, n: int = 3) -> dict[str, list[str]]:
    """Up to ``n`` close vocabulary words for each unknown word."""
    known = [e for e in vocab.entries[1:] if " " not in e]
    return {w: difflib.get_close_matches(w, known, n=n) for w in words}


def check_question(text: str, vocab: Vocabulary, max_chars: int = 200) -> np.ndarray:
    """The question's token ids, or :class:`QuestionRejected` saying what to change."""
    if not isinstance(text, str) or not text.strip():
        raise QuestionRejected("the question is empty: type a question such as 'What is the color of the chair?'")
    if len(text) > max_chars:
        raise QuestionRejected(f"the question has {len(text)} characters; at most {max_chars} are allowed")
    odd = sorted({ch for ch in text if not _ALLOWED.fullmatch(ch)})
    if odd:
        shown = ", ".join(_describe(ch) for ch in odd[:10])
        raise QuestionRejected(f"the question has characters that cannot be part of a question: {shown}")
    try:
        return vocab.encode(text)
    except QuestionTextError as e:
        unknown = tuple(e.words) if str(e).startswith("unknown words") else ()
        raise QuestionRejected(str(e), unknown, suggestions_for(unknown, vocab)) from e

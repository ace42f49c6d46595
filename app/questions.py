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
        if not str(e).startswith("unknown words"):
            raise QuestionRejected(str(e)) from e
        suggestions = suggestions_for(tuple(e.words), vocab)
        raise QuestionRejected(_unknown_message(suggestions), tuple(e.words), suggestions) from e

"""``GET /api/vocabulary``: the words the probe knows and example questions, for the page's completions."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import Agent, Settings
from env.catalog import COLORS
from env.questions.templates import LEVELS, question_slots, render
from env.questions.vocab import MAX_QUESTION_TOKENS
from env.shapes import PAPER_ORDER as SHAPES

router = APIRouter(prefix="/api", tags=["questions"])


def _examples(per_level: int = 3) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for level in LEVELS:
        slots = question_slots(level)
        out[level] = [render(level, next(slots)) for _ in range(per_level)]
    return out


@router.get("/vocabulary")
def get_vocabulary(agent: Agent, settings: Settings) -> dict[str, object]:
    """Single question words, answers, shapes, colours, example questions per level and the limits."""
    return {
        "words": [e for e in agent.vocab.entries[1:] if " " not in e],
        "answers": list(agent.vocab.answers),
        "shapes": list(SHAPES),
        "colors": list(COLORS),
        "levels": list(LEVELS),
        "examples": _examples(),
        "max_question_chars": settings.max_question_chars,
        "max_question_tokens": MAX_QUESTION_TOKENS,
    }

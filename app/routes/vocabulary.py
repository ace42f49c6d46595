"""``GET /api/vocabulary``: the words the probe knows and example questions, for the page's completions."""

from __future__ import annotations

from fastapi import APIRouter

from app.deps import Agent, Settings
from env.actions import ACTIONS
from env.catalog import COLORS
from env.questions.templates import LEVELS, question_slots, render
from env.questions.vocab import MAX_QUESTION_TOKENS

router = APIRouter(prefix="/api", tags=["questions"])


def _examples(shapes: tuple[str, ...], per_level: int = 3) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for level in LEVELS:
        slots = question_slots(level, shapes)
        out[level] = [render(level, next(slots)) for _ in range(per_level)]
    return out


@router.get("/vocabulary")
def get_vocabulary(agent: Agent, settings: Settings) -> dict[str, object]:
    """Single question words, answers, the room's shapes, colours, example questions per level, the limits and the
    room's action names (what ``POST /api/sessions/{id}/act`` takes).

    ``shapes`` and the examples are those of the served agent's rooms (``EnvConfig.shapes``: ten for a run of
    the ``cpu10`` room); the words and answers are the probe's whole vocabulary.
    """
    shapes = agent.env_config.shape_kinds
    return {
        "words": [e for e in agent.vocab.entries[1:] if " " not in e],
        "answers": list(agent.vocab.answers),
        "shapes": list(shapes),
        "colors": list(COLORS),
        "levels": list(LEVELS),
        "examples": _examples(shapes),
        "max_question_chars": settings.max_question_chars,
        "max_question_tokens": MAX_QUESTION_TOKENS,
        "actions": list(ACTIONS),
    }

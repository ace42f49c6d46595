"""How long ago a question's objects were last in view: the ``by_recency`` split of a level's seen questions.

A probe that reads the state at step ``a`` answers a question about objects the agent may have seen a while ago.
Split by recency, a score tells a sharp code of what is in view from a memory of what left it (issue 31: SimCore's
state reads objects in the final frame better than random weights and those last seen five or more steps ago
worse).  The recency of a question asked at step ``a`` is, over the objects it ranges over
(:func:`env.questions.seen.question_objects`), the largest ``a - t`` where ``t <= a`` is the last frame in which
the object had at least :data:`~env.questions.seen.SEEN_PIXELS` visible pixels: the object that left the view
longest ago sets it.  ``0`` means every one of them is in view in the frame the state last consumed.  A question
with an object never in view up to ``a`` has no recency (:data:`NOT_SEEN`); nor has one about no object.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.probing.evaluate import summarise
from env.questions.seen import SEEN_PIXELS

NOT_SEEN = -1
"""The recency of a question whose objects were not all in view by the step it is asked at (or about no object)."""

RECENCY_BINS: dict[str, tuple[int, float]] = {
    "0": (0, 0),
    "1-4": (1, 4),
    "5-9": (5, 9),
    "10+": (10, float("inf")),
    "5+": (5, float("inf")),
}
"""Each bin's inclusive range of steps since the question's objects were last in view (``5+`` = ``5-9`` and
``10+`` together)."""


def steps_since_in_view(pixels: np.ndarray, ask_step: int, threshold: int = SEEN_PIXELS) -> np.ndarray:
    """Per object, the steps from its last frame in view (``>= threshold`` visible pixels) up to ``ask_step``.

    ``pixels`` ``[T, M]`` (one episode) or ``[N, T, M]``: each object's visible pixels per frame.  Returns
    ``[M]`` or ``[N, M]`` int64, :data:`NOT_SEEN` for an object never in view in frames ``0 .. ask_step``.
    """
    pixels = np.asarray(pixels)
    if not 0 <= ask_step < pixels.shape[-2]:
        raise ValueError(f"ask_step {ask_step} is outside the episode's {pixels.shape[-2]} frames")
    window = pixels[..., : ask_step + 1, :] >= threshold  # [..., a + 1, M]
    back = window[..., ::-1, :]  # back[..., k, :] is frame a - k
    ago = back.argmax(-2).astype(np.int64)  # first k with the object in view, 0 if never (masked below)
    return np.where(back.any(-2), ago, NOT_SEEN)


def question_recency(since: np.ndarray, about: Sequence[int]) -> int:
    """One question's recency from its room's :func:`steps_since_in_view` ``[M]`` and the objects it is about."""
    if len(about) == 0:
        return NOT_SEEN
    ago = since[list(about)]
    return NOT_SEEN if (ago == NOT_SEEN).any() else int(ago.max())


def recency_bin_masks(recency: np.ndarray | Sequence[int]) -> dict[str, np.ndarray]:
    """For each of :data:`RECENCY_BINS`, which of the questions with these recencies fall in it."""
    r = np.asarray(recency)
    return {name: (r != NOT_SEEN) & (r >= lo) & (r <= hi) for name, (lo, hi) in RECENCY_BINS.items()}


def by_recency(hits: Sequence[bool], recency: np.ndarray | Sequence[int]) -> dict[str, dict[str, Any]]:
    """``{bin: {"accuracy", "ci95", "n"}}`` of right/wrong answers ``hits`` split by their questions' recency."""
    hit = np.asarray(hits, dtype=bool)
    if len(hit) != len(np.asarray(recency)):
        raise ValueError(f"{len(hit)} answers but {len(np.asarray(recency))} recencies")
    return {name: summarise(hit[mask].tolist()) for name, mask in recency_bin_masks(recency).items()}

"""Statistics of probe scores: paired differences between readers, and calibration.

Two networks read the same episodes (``python -m agents.probe run --reader``): their probes answer identical
questions about identical rooms, so the honest comparison is *paired*.  Questions of one room are correlated (one
state answers them all), so :func:`paired_bootstrap` resamples rooms, not questions: each replicate draws rooms with
replacement and takes every scored question of each drawn room, for both readers at once.

Calibration (:func:`calibration`): a probe's top-1 probability is its stated confidence; the expected calibration
error is the gap between confidence and accuracy averaged over equal-width confidence bins, weighted by their
counts (Guo et al. 2017, "On calibration of modern neural networks"), returned with the reliability bins a
diagram draws.  With fewer than about a thousand questions per level the estimate is biased upward.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def paired_bootstrap(
    hits_a: Sequence[bool],
    hits_b: Sequence[bool],
    rooms: Sequence[int],
    replicates: int = 2000,
    seed: int = 0,
) -> dict[str, Any]:
    """Accuracy of A minus accuracy of B on the same questions, with a 95% interval from a bootstrap over rooms.

    ``hits_a[i]`` and ``hits_b[i]`` are the two readers' right/wrong on question i, asked about room ``rooms[i]``.
    Returns ``{"diff", "ci95": [lo, hi], "n", "rooms"}`` (``diff`` None and the interval ``[None, None]`` when
    there is no question)."""
    a, b = np.asarray(hits_a, dtype=np.float64), np.asarray(hits_b, dtype=np.float64)
    room = np.asarray(rooms)
    if not (len(a) == len(b) == len(room)):
        raise ValueError(f"paired scores need one room per question: {len(a)}, {len(b)} and {len(room)} given")
    if replicates < 1:
        raise ValueError(f"replicates must be >= 1, got {replicates}")
    if len(a) == 0:
        return {"diff": None, "ci95": [None, None], "n": 0, "rooms": 0}
    ids, inverse = np.unique(room, return_inverse=True)
    # Per room: the summed difference and the number of questions; a replicate's diff is a ratio of their sums.
    diff_sum = np.bincount(inverse, weights=a - b, minlength=len(ids))
    count = np.bincount(inverse, minlength=len(ids)).astype(np.float64)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(ids), size=(replicates, len(ids)))
    weights = np.stack([np.bincount(d, minlength=len(ids)) for d in draws])  # [replicates, rooms]
    boot = (weights @ diff_sum) / np.maximum(weights @ count, 1.0)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {
        "diff": round(float((a - b).mean()), 4),
        "ci95": [round(float(lo), 4), round(float(hi), 4)],
        "n": int(len(a)),
        "rooms": int(len(ids)),
    }


def calibration(confidence: Sequence[float], correct: Sequence[bool], bins: int = 10) -> dict[str, Any]:
    """Expected calibration error of top-1 ``confidence`` (probabilities in [0, 1]) against ``correct``.

    Returns ``{"ece", "n", "bins": [{"confidence", "accuracy", "n"}, ...]}``: per equal-width bin of confidence
    (empty bins left out) the mean confidence, the accuracy and the count; ``ece`` is their count-weighted mean
    absolute gap (None when there is no answer)."""
    p = np.asarray(confidence, dtype=np.float64)
    hit = np.asarray(correct, dtype=np.float64)
    if len(p) != len(hit):
        raise ValueError(f"{len(p)} confidences but {len(hit)} right/wrong answers")
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    if len(p) and (np.nanmin(p) < 0 or np.nanmax(p) > 1 or np.isnan(p).any()):
        raise ValueError("confidences must be probabilities in [0, 1]")
    if len(p) == 0:
        return {"ece": None, "n": 0, "bins": []}
    which = np.minimum((p * bins).astype(np.int64), bins - 1)  # confidence 1.0 falls in the top bin
    out, gap = [], 0.0
    for k in range(bins):
        mask = which == k
        n = int(mask.sum())
        if not n:
            continue
        conf, acc = float(p[mask].mean()), float(hit[mask].mean())
        gap += n * abs(conf - acc)
        out.append({"confidence": round(conf, 4), "accuracy": round(acc, 4), "n": n})
    return {"ece": round(gap / len(p), 4), "n": int(len(p)), "bins": out}

"""Temperature scaling of a probe's answers, and where each probe keeps its temperature.

Temperature scaling (Guo et al. 2017, "On calibration of modern neural networks"): one scalar ``T > 0`` divides
the probe's logits, chosen to minimise the negative log-likelihood of the right answers on held-out question
pairs.  It moves no arg-max, so a probe's accuracy is unchanged and only its stated confidence moves; with one
parameter it cannot over-fit a few hundred pairs (histogram binning or isotonic regression would need many more
pairs than a CPU budget gives, and Guo et al. find them no better).  The NLL is convex in ``1 / T`` (a
log-sum-exp minus a linear term), so it is unimodal in ``log T`` and a golden-section search on ``log T`` over
:data:`TEMPERATURE_RANGE` finds its minimum.

One temperature per question level (:class:`Temperatures`), and a pooled one for the rest: a single T cannot
calibrate a probe that is over-confident on one kind of question and right on another.  The shipped post-hoc
probes say 90% on colour and shape questions they get right a third of the time, and are calibrated on the yes/no
levels (existence, comparison); the pooled T that halves the first gap opens one of 0.2 on the second
(docs/results/calibration).  The level is a function of the question (its template), so this is still a map from
the probe's own input, fitted post hoc, that moves no top answer.  A level with fewer than
:data:`MIN_LEVEL_PAIRS` fitting pairs keeps the pooled T.

Where T is kept (absent means ``T = 1``, so folders written before calibration load unchanged):

* a post-hoc probe (:mod:`agents.probing.saved_probe`): ``"temperature"`` (the pooled T) and ``"temperatures"``
  (``{level: T}``) in its ``config.json``, with the fit and its held-out check in ``"calibration"``;
* the online probe: :data:`ONLINE_CALIBRATION` (``calibration.json``) in the checkpoint folder, ``{"format",
  "probe": "online", "temperature", "temperatures", "calibration"}``; ``agents.export`` copies it.

``python -m agents.probe calibrate`` (:mod:`agents.probing.calibrate`) fits and writes both.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from agents.checkpoint import CheckpointError
from agents.probing.saved_probe import PROBE_CONFIG
from agents.probing.stats import calibration
from env.questions import LEVELS
from env.questions.templates import question_slots, render
from env.questions.vocab import normalise

TEMPERATURE_KEY = "temperature"
LEVELS_KEY = "temperatures"
CALIBRATION_KEY = "calibration"
MASK_KEY = "answer_mask"
MASK_LEVEL = "level"
"""``"answer_mask": "level"``: a level's softmax runs over its own answers only (:attr:`Temperatures.answer_mask`)."""
MIN_LEVEL_PAIRS = 50
"""Fitting pairs a level needs for a temperature of its own (fewer: the pooled one)."""
ONLINE_CALIBRATION = "calibration.json"
"""The online probe's temperature, beside the checkpoint's weights."""
CALIBRATION_FORMAT = "probing-emergent-semantics/calibration/1"
TEMPERATURE_RANGE = (0.05, 20.0)
"""The temperatures searched: a fit at either end says the probe's logits carry (almost) no ranking, or are
(almost) always right."""
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class Temperatures:
    """A probe's temperatures: one per question level where fitted, ``default`` (pooled) for any other question."""

    default: float = 1.0
    """The pooled temperature: for levels without their own, and for questions that are no template."""
    levels: dict[str, float] = field(default_factory=dict)
    """Level -> its own temperature."""
    answer_mask: bool = False
    """The softmax of a question of a level runs over the answers a question of that level can have in the agent's
    rooms (counts for a count question, yes and no for a yes/no one; the app's ``served_probabilities``), each
    level's temperature fitted on that softmax (issue 33: one temperature over the whole vocabulary cannot make a
    count question's uninformative confidence read as the 1 in 4 it is).  False: over every answer."""

    def of(self, level: str | None) -> float:
        """The temperature of a question of ``level`` (None: not a template question)."""
        return self.levels.get(level, self.default) if level is not None else self.default

    def to_json(self) -> dict[str, Any]:
        """``{"temperature": default, "temperatures": levels}`` (and ``"answer_mask": "level"`` where set), rounded as
        the files keep them."""
        out = {TEMPERATURE_KEY: round(self.default, 4), LEVELS_KEY: {k: round(v, 4) for k, v in self.levels.items()}}
        return out | ({MASK_KEY: MASK_LEVEL} if self.answer_mask else {})


@lru_cache(maxsize=1)
def _template_levels() -> dict[str, str]:
    """Every template question over the whole catalogue, normalised text -> its level (about 5,600)."""
    return {normalise(render(level, slots)): level for level in LEVELS for slots in question_slots(level)}


def question_level(text: str) -> str | None:
    """The level of the template ``text`` reads as (case and punctuation ignored), None for no template question:
    which temperature answers it."""
    return _template_levels().get(normalise(text))


def temperature_nll(logits: Tensor, answers: Tensor, temperature: float) -> float:
    """Mean negative log-likelihood of ``answers`` ``[N]`` under ``softmax(logits / temperature)`` (``[N, V]``)."""
    return float(torch.nn.functional.cross_entropy(logits.double() / temperature, answers))


def fit_temperature(
    logits: Tensor, answers: Tensor, bounds: tuple[float, float] = TEMPERATURE_RANGE, iterations: int = 60
) -> float:
    """The ``T`` in ``bounds`` minimising :func:`temperature_nll` on held-out pairs (logits ``[N, V]``, answers
    ``[N]``)."""
    if logits.dim() != 2 or answers.shape != logits.shape[:1]:
        raise ValueError(f"need logits [N, V] and answers [N], got {tuple(logits.shape)} and {tuple(answers.shape)}")
    if len(answers) == 0:
        raise ValueError("no question pair to fit a temperature on")
    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    if not (0 < bounds[0] < bounds[1] and math.isfinite(hi)):
        raise ValueError(f"temperature bounds must be 0 < low < high, got {bounds}")
    z, y = logits.detach().double(), answers.long()

    def nll(log_t: float) -> float:
        return temperature_nll(z, y, math.exp(log_t))

    a, b = lo + (1 - _GOLDEN) * (hi - lo), lo + _GOLDEN * (hi - lo)
    fa, fb = nll(a), nll(b)
    for _ in range(iterations):  # the bracket shrinks by 0.618 each time: 60 steps leave ~1e-12 of log T
        if fa <= fb:
            hi, b, fb = b, a, fa
            a = lo + (1 - _GOLDEN) * (hi - lo)
            fa = nll(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + _GOLDEN * (hi - lo)
            fb = nll(b)
    return math.exp((lo + hi) / 2)


def fit_temperatures(per_level: dict[str, tuple[Tensor, Tensor]], least: int = MIN_LEVEL_PAIRS) -> Temperatures:
    """The pooled temperature of every level's ``(logits [N, V], answers [N])``, and each level's own where it has
    at least ``least`` pairs (:func:`fit_temperature`)."""
    logits, answers = torch.cat([z for z, _ in per_level.values()]), torch.cat([a for _, a in per_level.values()])
    pooled = fit_temperature(logits, answers)
    own = {lv: fit_temperature(z, a) for lv, (z, a) in per_level.items() if len(a) >= least}
    return Temperatures(pooled, own)


def confidence(logits: Tensor, temperature: float | Tensor = 1.0) -> Tensor:
    """The top-1 probability ``[N]`` of ``softmax(logits / temperature)`` over the whole vocabulary (``[N, V]``);
    ``temperature`` one number or one per row ``[N]``."""
    t = temperature.double().unsqueeze(-1) if isinstance(temperature, Tensor) else temperature
    return (logits.double() / t).softmax(-1).max(-1).values


def before_after(
    logits: Tensor,
    answers: Tensor,
    temperature: float | Tensor,
    bins: int = 10,
    after: tuple[Tensor, Tensor] | None = None,
) -> dict[str, Any]:
    """``{"temperature", "before": {"ece", "reliability", "n"}, "after": {...}}``: the calibration
    (:func:`agents.probing.stats.calibration`) of the top-1 answers at ``T = 1`` and at ``temperature`` (one number,
    or one per row ``[N]``: then ``"temperature"`` is None, as for pooled levels of different temperatures).

    ``after``: ``(probabilities [N, K], right answers [N])`` scored as "after" instead of ``softmax(logits /
    temperature)``, e.g. the served probabilities of a level-masked calibration (:mod:`agents.probing.served`),
    whose top answer can differ from the logits' (a level's impossible top answer gives way to a possible one)."""
    hits = (logits.argmax(-1) == answers).tolist()  # the same at every temperature
    single = not isinstance(temperature, Tensor)
    out: dict[str, Any] = {"temperature": round(float(temperature), 4) if single else None}
    c = calibration(confidence(logits, 1.0).tolist(), hits, bins)
    out["before"] = {"ece": c["ece"], "reliability": c["bins"], "n": c["n"]}
    if after is None:
        c = calibration(confidence(logits, temperature).tolist(), hits, bins)
        out["after"] = {"ece": c["ece"], "reliability": c["bins"], "n": c["n"]}
        return out
    probs, truth = after
    top = probs.double().max(-1)
    c = calibration(top.values.tolist(), (top.indices == truth).tolist(), bins)
    out["after"] = {"ece": c["ece"], "reliability": c["bins"], "n": c["n"]}
    return out


def check_temperature(value: Any, where: str | Path) -> float:
    """``value`` as a temperature; :class:`CheckpointError` naming ``where`` unless it is a finite number > 0."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
        raise CheckpointError(f"{where}: temperature must be a finite number > 0, got {value!r}")
    return float(value)


def _read(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise CheckpointError(f"{path}: unreadable ({type(e).__name__}: {e})") from e
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _temperatures(data: dict[str, Any], where: Path) -> Temperatures:
    """The temperatures a file keeps (``"temperature"``, ``"temperatures"``); T = 1 where absent."""
    default = check_temperature(data[TEMPERATURE_KEY], where) if TEMPERATURE_KEY in data else 1.0
    levels = data.get(LEVELS_KEY, {})
    if not isinstance(levels, dict) or not set(levels) <= set(LEVELS):
        raise CheckpointError(f"{where}: temperatures must map question levels ({', '.join(LEVELS)}) to numbers")
    mask = data.get(MASK_KEY)
    if mask not in (None, MASK_LEVEL):
        raise CheckpointError(f"{where}: answer_mask must be {MASK_LEVEL!r} or absent, got {mask!r}")
    return Temperatures(default, {lv: check_temperature(t, where) for lv, t in levels.items()}, mask == MASK_LEVEL)


def posthoc_temperatures(folder: str | Path) -> Temperatures:
    """A saved post-hoc probe's temperatures (its ``config.json``'s; T = 1 where absent)."""
    path = Path(folder) / PROBE_CONFIG
    return _temperatures(_read(path), path)


def posthoc_temperature(folder: str | Path) -> float:
    """A saved post-hoc probe's pooled temperature (its ``config.json``'s ``"temperature"``; 1 where absent)."""
    return posthoc_temperatures(folder).default


def online_calibration(checkpoint_folder: str | Path) -> dict[str, Any] | None:
    """A checkpoint's :data:`ONLINE_CALIBRATION` (checked), or None where there is none."""
    path = Path(checkpoint_folder) / ONLINE_CALIBRATION
    if not path.exists():
        return None
    data = _read(path)
    if data.get("format") != CALIBRATION_FORMAT or TEMPERATURE_KEY not in data:
        raise CheckpointError(f"{path}: not a probe calibration (format {CALIBRATION_FORMAT}, with a temperature)")
    _temperatures(data, path)
    return data


def online_temperatures(checkpoint_folder: str | Path) -> Temperatures:
    """The online probe's temperatures (:data:`ONLINE_CALIBRATION` in the checkpoint folder; T = 1 where absent)."""
    data = online_calibration(checkpoint_folder)
    return Temperatures() if data is None else _temperatures(data, Path(checkpoint_folder) / ONLINE_CALIBRATION)


def online_temperature(checkpoint_folder: str | Path) -> float:
    """The online probe's pooled temperature (1 where none was fitted)."""
    return online_temperatures(checkpoint_folder).default


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``path`` atomically (a reader never sees half a file), readable by all as the exports are."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps(data, indent=2) + "\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _as_temperatures(temperature: float | Temperatures, where: Path) -> dict[str, Any]:
    t = temperature if isinstance(temperature, Temperatures) else Temperatures(temperature)
    return _temperatures(t.to_json(), where).to_json()  # the same checks as reading it back


def write_posthoc_temperature(folder: str | Path, temperature: float | Temperatures, details: dict[str, Any]) -> Path:
    """Put ``temperature`` (one, or :class:`Temperatures`) and its fit (``details``) into a saved post-hoc probe's
    ``config.json``."""
    path = Path(folder) / PROBE_CONFIG
    data = _read(path)
    data.pop(MASK_KEY, None)  # the new temperatures say whether they mask
    data |= _as_temperatures(temperature, path)
    data[CALIBRATION_KEY] = details
    _write_json(path, data)
    return path


def write_online_temperature(
    checkpoint_folder: str | Path, temperature: float | Temperatures, details: dict[str, Any]
) -> Path:
    """Write the online probe's :data:`ONLINE_CALIBRATION` into the checkpoint folder."""
    path = Path(checkpoint_folder) / ONLINE_CALIBRATION
    data = {"format": CALIBRATION_FORMAT, "probe": "online", **_as_temperatures(temperature, path)}
    data[CALIBRATION_KEY] = details
    _write_json(path, data)
    return path

"""Validating the QA probe before reading any agent through it.

Two controls bracket what the probe (:mod:`agents.probe`, the paper's QA decoder, unchanged)
can report:

- ``oracle``: the probe reads a state made from the ground truth of the room, standing in
  for the memory of a perfect agent.  Each room is given as its objects' (shape, colour) ids
  (:func:`object_ids`) and a "near" flag per ordered pair of objects, computed with the question
  suite's own definition (:func:`near_pairs`: footprint gap at most ``QuestionConfig.near_distance``).
  :class:`OracleEncoder` (part of the oracle, not of the probe) turns them into the probe's initial
  decoder state ``(h, c)``: a permutation-invariant bag of bound facts, one learned vector per
  object's (shape, colour) conjunction plus, for every near pair, the near object's conjunction
  vector bound (elementwise product) to its neighbour's shape vector.  So every fact the 9 levels ask
  (this shape has this colour, so many objects have this shape or colour, this object is near that
  one) is a term of the state, which a linear map of concatenated object slots could not form.
  The default ``hybrid`` code also gives every shape and colour a fixed count thermometer in the
  cell (:func:`presence_code`), so existence, counts and comparisons are single units rather than sums
  the encoder must learn to align (``--oracle-code learned`` drops them).  Encoder and probe are trained
  together with Adam on the QA loss.  A working probe, given enough updates, should answer (nearly)
  every level (near-)perfectly.
- ``zero``: the state is all zeros (no encoder) and the probe alone is trained; it can
  use only the question, so its accuracy per level should approach the question-only
  ceiling.

Data: rooms drawn by :func:`env.scene.sample_scene` (no rendering), every valid question
of every level from :func:`env.questions.enumerate_questions`, thinned by the suite's own
:func:`env.questions.balanced_subset` so that answers are balanced and the analytic
question-only ceiling (:func:`env.questions.question_only_ceiling`) applies.  A level whose
balanced pairs are too few is topped up with rooms of the suite's own answer-first episode
sampler (:func:`env.questions.sample_episode`, one question per room, balanced by construction):
``count_shape`` in ``cpu`` rooms needs it, since a count of 3 of one of 50 shapes among at most
6 objects is so rare that balancing keeps almost none of its pairs (about 15 in 2000 rooms).
Train and test rooms are disjoint (separate seeds).  Training batches draw a level uniformly,
then a (room, question) pair uniformly within it, so the numerous comparison questions do not
crowd out the rest.

The report gives, per level and overall (the mean over levels), test top-1 accuracy beside
two question-only ceilings: ``ceiling_analytic`` (env.questions' exact figure for balanced
answers) and ``ceiling_empirical`` (the majority answer of each question string on the
training rooms, the level's majority for strings unseen in training, scored on the test
rooms: what a question-only model fitted to this finite training set could reach).

The committed evidence in ``docs/results/probe_validation/`` came from::

    python -m lab.diagnostics.probe_validation --kind oracle --json > probe_validation_oracle_hybrid.json
    python -m lab.diagnostics.probe_validation --kind zero --json > probe_validation_zero.json

and, for the learned code alone (made before ``oracle_code`` existed, so their configs lack it),
``probe_validation_oracle.json`` and ``probe_validation_oracle_12k.json`` (``--updates 12000``)

(default :class:`ValidationConfig`, one CPU thread); ``--from FILE`` prints such a file as a table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm import tqdm

from agents.probe import ProbeConfig, QABatch, QAProbe, level_uniform_picks, train_qa
from env.catalog import COLORS
from env.cli import config_arguments, replace_arguments
from env.config import PRESETS as ENV_PRESETS
from env.config import EnvConfig
from env.config import preset as env_preset
from env.questions import (
    LEVELS,
    QuestionConfig,
    balanced_subset,
    enumerate_questions,
    majority_answer_hits,
    question_only_ceiling,
    vocabulary,
)
from env.questions.generate import footprint_gap
from env.questions.sample import sample_episode
from env.questions.templates import Question
from env.scene import ObjectSpec, PlacementError, sample_scene
from env.shapes import SHAPES

KINDS = ("oracle", "zero")


def object_ids(objects: Sequence[ObjectSpec], max_objects: int) -> np.ndarray:
    """The room's objects as ids ``[2, max_objects]`` int64: row 0 the shape (``env.SHAPES`` index), row 1
    the colour (``env.COLORS`` index), in the scene's object order; ``-1`` past the room's objects."""
    if len(objects) > max_objects:
        raise ValueError(f"{len(objects)} objects exceed max_objects={max_objects}")
    out = np.full((2, max_objects), -1, dtype=np.int64)
    for k, obj in enumerate(objects):
        out[:, k] = SHAPES.index(obj.shape), COLORS.index(obj.color)
    return out


def near_pairs(objects: Sequence[ObjectSpec], max_objects: int, qcfg: QuestionConfig) -> np.ndarray:
    """``[max_objects, max_objects]`` float32: 1 where objects ``i != j`` are "near" as the question suite
    defines it (:func:`env.questions.generate.footprint_gap` at most ``qcfg.near_distance``)."""
    out = np.zeros((max_objects, max_objects), dtype=np.float32)
    for i, a in enumerate(objects):
        for j, b in enumerate(objects):
            if i != j and footprint_gap(a, b) <= qcfg.near_distance:
                out[i, j] = 1.0
    return out


ORACLE_CODES = ("hybrid", "learned")


def presence_code(ids: Tensor, levels: int) -> Tensor:
    """The fixed, disentangled part of the ``hybrid`` oracle: count thermometers of every shape and colour.

    Ids ``[B, 2, K]`` (:func:`object_ids`) -> ``[B, (len(SHAPES) + len(COLORS)) * levels]`` float: unit
    ``(s, k)`` is 1 where the room holds at least ``k + 1`` objects of shape ``s`` (then the same for each
    colour), so existence is one unit, a count is a run of units and a comparison is two runs.
    """
    real = ids[:, 0] >= 0
    shapes = F.one_hot(ids[:, 0].clamp(min=0), len(SHAPES)) * real.unsqueeze(-1)  # [B, K, S]
    colors = F.one_hot(ids[:, 1].clamp(min=0), len(COLORS)) * real.unsqueeze(-1)  # [B, K, C]
    counts = torch.cat([shapes.sum(1), colors.sum(1)], dim=-1)  # [B, S + C]
    steps = torch.arange(1, levels + 1, device=ids.device)
    return (counts.unsqueeze(-1) >= steps).flatten(1).float()


class OracleEncoder(nn.Module):
    """Ground-truth objects -> the probe's initial state ``(h, c)``; part of the oracle, not of the probe.

    The ``learned`` code is a bag of bound facts, each a learned vector ``[2 * layers * hidden]``::

        s = sum_i A[shape_i, colour_i] + sum_{i != j near} B[shape_i, colour_i] * C[shape_j]

    ``A`` holds each object as a (shape, colour) conjunction, so counts, existence and "the colour of
    the shape" are sums of those vectors; ``B * C`` (elementwise) binds an object to the shape of each
    object near it, which is what ``near_color`` ("the colour of the cup near the bed") and ``near_shape``
    ("the red object near the bed") ask.  The sums ignore the scene's object order.  ``s`` is
    layer-normalised per (h or c, layer); ``h = tanh(s_h)`` as an LSTM's output, ``c = cell_scale * s_c``
    (``cell_scale`` in :class:`ValidationConfig`).

    The ``hybrid`` code (the default) replaces the last units of the cell ``c`` with the fixed count
    thermometers of :func:`presence_code` (``levels`` = ``max_objects`` per shape and colour, 0 or 1),
    leaving the learned bag in the rest.  In the learned code alone, existence, counts and comparisons are
    sums over 10 colours or 50 shapes of random conjunction vectors, which the encoder must first learn
    to align; with PyTorch's or this probe's init that took more updates than the validation has
    (docs/notes/2026-12-14-probe-validation.md).  The thermometers give those facts a unit each, as a memory that had
    learnt them would; the conjunctions and near relations stay learned.
    """

    def __init__(self, layers: int, hidden: int, cell_scale: float, code: str = "learned", levels: int = 6) -> None:
        super().__init__()
        if code not in ORACLE_CODES:
            raise ValueError(f"oracle code must be one of {ORACLE_CODES}, got {code!r}")
        self.layers, self.hidden, self.cell_scale, self.code, self.levels = layers, hidden, cell_scale, code, levels
        self.fixed_units = (len(SHAPES) + len(COLORS)) * levels if code == "hybrid" else 0
        if self.fixed_units > layers * hidden:
            raise ValueError(
                f"the hybrid oracle's {self.fixed_units} count units do not fit a cell of {layers} x {hidden}; "
                "use a larger decoder_hidden or code='learned'"
            )
        size = 2 * layers * hidden
        self.objects = nn.Parameter(torch.randn(len(SHAPES) * len(COLORS), size))  # A
        self.near_objects = nn.Parameter(torch.randn(len(SHAPES) * len(COLORS), size))  # B
        self.near_shapes = nn.Parameter(torch.randn(len(SHAPES), size))  # C

    def forward(self, ids: Tensor, near: Tensor) -> tuple[Tensor, Tensor]:
        """Ids ``[B, 2, K]`` (:func:`object_ids`), near flags ``[B, K, K]`` -> ``(h, c)``, each
        ``[layers, B, hidden]``."""
        batch = ids.shape[0]
        real = (ids[:, 0] >= 0).unsqueeze(-1).to(near.dtype)  # [B, K, 1]
        shape = ids[:, 0].clamp(min=0)  # [B, K]
        pair = shape * len(COLORS) + ids[:, 1].clamp(min=0)  # [B, K]
        singles = (self.objects[pair] * real).sum(1)  # [B, D]
        bound = torch.einsum("bij,bid,bjd->bd", near, self.near_objects[pair] * real, self.near_shapes[shape])
        out = (singles + bound).view(batch, 2, self.layers, self.hidden)
        out = F.layer_norm(out, (self.hidden,)).permute(1, 2, 0, 3)  # [2, layers, B, hidden]
        h, c = torch.tanh(out[0]), self.cell_scale * out[1]
        if self.fixed_units:
            flat = c.permute(1, 0, 2).reshape(batch, -1)  # [B, layers * hidden]
            flat = torch.cat([flat[:, : -self.fixed_units], presence_code(ids, self.levels)], dim=1)
            c = flat.view(batch, self.layers, self.hidden).permute(1, 0, 2)
        return h.contiguous(), c.contiguous()


class QuestionTable:
    """Distinct question strings met so far, each tokenised once; rows of pairs refer to them by id."""

    def __init__(self, qcfg: QuestionConfig) -> None:
        self.vocab = vocabulary(qcfg.count_values)
        self.ids: dict[str, int] = {}
        self.rows: list[np.ndarray] = []

    def id(self, text: str) -> int:
        """The id of ``text``, tokenising it on first sight."""
        if text not in self.ids:
            self.ids[text] = len(self.rows)
            self.rows.append(self.vocab.encode(text))
        return self.ids[text]

    def tokens(self) -> Tensor:
        """Token ids of every question so far ``[questions, 15]``."""
        return torch.from_numpy(np.stack(self.rows)).long()


@dataclass
class QASet:
    """Balanced question-answer pairs of a set of rooms, per level."""

    ids: Tensor
    """Shape and colour ids of each room's objects ``[rooms, 2, max_objects]`` (:func:`object_ids`)."""
    near: Tensor
    """Near flags of ordered object pairs ``[rooms, max_objects, max_objects]`` (:func:`near_pairs`)."""
    room: dict[str, Tensor]
    """Per level, the room index of each pair ``[n]``."""
    question: dict[str, Tensor]
    """Per level, the question id of each pair (a row of ``tokens``) ``[n]``."""
    answers: dict[str, Tensor]
    """Per level, answer ids ``[n]``."""
    tokens: Tensor
    """Tokenised questions ``[questions, 15]``, shared by the sets built with the same table."""
    topped_up: dict[str, int]
    """Per level, how many of its pairs came from :func:`env.questions.sample_episode` rooms."""


_EPISODE_ATTEMPTS = 5


def _episode(
    rng: np.random.Generator, level: str, env_cfg: EnvConfig, qcfg: QuestionConfig
) -> tuple[list[ObjectSpec], list[Question]]:
    """One :func:`env.questions.sample_episode` room and its question.

    A rare plan (a count of 3 of one shape) can exhaust the room's placement tries; another plan is
    drawn then, as :class:`env.questions.wrapper.QuestionWrapper` does (a bias against such plans of about
    0.1 % of them).
    """
    for _ in range(_EPISODE_ATTEMPTS - 1):
        try:
            objects, question = sample_episode(rng, level, env_cfg, qcfg=qcfg)
            return objects, [question]
        except PlacementError:
            continue
    objects, question = sample_episode(rng, level, env_cfg, qcfg=qcfg)  # the last try lets its error through
    return objects, [question]


def build_set(
    rng: np.random.Generator,
    env_cfg: EnvConfig,
    qcfg: QuestionConfig,
    rooms: int,
    levels: Sequence[str],
    min_pairs: int = 0,
    table: QuestionTable | None = None,
) -> QASet:
    """Draw ``rooms`` rooms (object count uniform in the preset's range) and their balanced questions.

    A level left with fewer than ``min_pairs`` pairs gets rooms of :func:`env.questions.sample_episode`
    (one question each) until it has ``min_pairs``.  Sets built with one ``table`` share question ids.
    """
    table = table or QuestionTable(qcfg)
    vocab = table.vocab
    ids, near = [], []
    room, qid, ans = defaultdict(list), defaultdict(list), defaultdict(list)

    def add_room(objects: Sequence[ObjectSpec], questions: Sequence[Question]) -> None:
        r = len(ids)
        ids.append(object_ids(objects, env_cfg.max_objects))
        near.append(near_pairs(objects, env_cfg.max_objects, qcfg))
        for q in questions:
            room[q.level].append(r)
            qid[q.level].append(table.id(q.text))
            ans[q.level].append(vocab.answer_id(q.answer))

    for _ in range(rooms):
        n = int(rng.integers(env_cfg.min_objects, env_cfg.max_objects + 1))
        objects = sample_scene(rng, env_cfg, None, n).objects
        add_room(objects, balanced_subset(rng, objects, enumerate_questions(objects, qcfg, levels=levels), qcfg))
    topped_up = {}
    for lv in levels:
        missing = max(0, min_pairs - len(room[lv]))
        for _ in range(missing):
            add_room(*_episode(rng, lv, env_cfg, qcfg))
        topped_up[lv] = missing
    present = [lv for lv in levels if room[lv]]
    return QASet(
        ids=torch.from_numpy(np.stack(ids)),
        near=torch.from_numpy(np.stack(near)),
        room={lv: torch.tensor(room[lv]) for lv in present},
        question={lv: torch.tensor(qid[lv]) for lv in present},
        answers={lv: torch.tensor(ans[lv]) for lv in present},
        tokens=table.tokens(),
        topped_up={lv: topped_up[lv] for lv in present},
    )


def _state(encoder: OracleEncoder | None, data: QASet, rooms: Tensor, pcfg: ProbeConfig) -> tuple[Tensor, Tensor]:
    if encoder is not None:
        return encoder(data.ids[rooms], data.near[rooms])
    zeros = torch.zeros(pcfg.decoder_layers, len(rooms), pcfg.decoder_hidden)
    return zeros, zeros


def empirical_ceiling(train: QASet, test: QASet, level: str) -> float:
    """Test accuracy of answering each question with its majority answer on the training rooms.

    A question unseen in training gets the level's majority answer.  Both sets must share a question table.
    """
    hits = majority_answer_hits(
        train.question[level].tolist(),
        train.answers[level].tolist(),
        test.question[level].tolist(),
        test.answers[level].tolist(),
    )
    return float(np.mean(hits))


def _batch(data: QASet, used: Sequence[str], batch: int, gen: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
    """A training batch: a level uniformly per row, then a pair uniformly within it -> rooms, questions, answers."""
    rows_r, rows_q, rows_a = [], [], []
    for i, pick in level_uniform_picks([len(data.answers[lv]) for lv in used], batch, gen):
        lv = used[i]
        rows_r.append(data.room[lv][pick])
        rows_q.append(data.tokens[data.question[lv][pick]])
        rows_a.append(data.answers[lv][pick])
    return torch.cat(rows_r), torch.cat(rows_q), torch.cat(rows_a)


def _train(
    probe: QAProbe, encoder: OracleEncoder | None, train: QASet, used: Sequence[str], cfg: ValidationConfig, seed: int
) -> list[float]:
    """Adam on the QA loss, learning rate decayed along a cosine to zero; the loss of every update."""
    params = list(probe.parameters()) + (list(encoder.parameters()) if encoder is not None else [])
    opt = torch.optim.Adam(params, lr=cfg.lr)
    gen = torch.Generator().manual_seed(seed)
    losses: list[float] = []

    def next_batch() -> QABatch:
        r, q, a = _batch(train, used, cfg.batch, gen)
        return QABatch(_state(encoder, train, r, probe.cfg), q, a)

    def log(update: int) -> None:
        if update % cfg.log_every == 0:
            tqdm.write(f"update {update}: loss {np.mean(losses[-cfg.log_every :]):.3f}", file=sys.stderr)

    return train_qa(
        probe,
        next_batch,
        opt,
        cfg.updates,
        cosine=True,
        clip_norm=10.0,
        losses=losses,
        eval_every=cfg.log_every,
        evaluate=log,
        desc="probe",
    )


def _accuracy(probe: QAProbe, encoder: OracleEncoder | None, test: QASet, level: str, idx: Tensor) -> float:
    correct = 0
    with torch.no_grad():
        for chunk in idx.split(512):
            state = _state(encoder, test, test.room[level][chunk], probe.cfg)
            logits = probe(state, test.tokens[test.question[level][chunk]])
            correct += int((logits.argmax(-1) == test.answers[level][chunk]).sum())
    return correct / max(len(idx), 1)


@dataclass(frozen=True)
class ValidationConfig:
    """Data, budget and oracle of one validation run; the defaults made the committed ``docs/`` evidence."""

    preset: str = "cpu"
    """Room preset (env.config) whose rooms (size, object count range) and question config are used (flag:
    ``--room``; the field keeps its name, which the saved reports carry)."""
    rooms: int = 10000
    """Training rooms (every balanced question of each)."""
    test_rooms: int = 300
    """Test rooms, drawn from a separate seed."""
    min_pairs: int = 300
    """Training pairs a level is topped up to from ``sample_episode`` rooms (a quarter of it for test)."""
    updates: int = 3500
    """Adam updates (about 10 minutes on one CPU thread with the default probe)."""
    batch: int = 128
    """Pairs per update, a level drawn uniformly for each."""
    lr: float = 3e-3
    """Adam's initial learning rate, decayed along a cosine to zero; gradients clipped to norm 10."""
    seed: int = 0
    """Seed of the rooms, the initialisation and the batches."""
    levels: tuple[str, ...] = LEVELS
    """Levels to train and report."""
    eval_per_level: int = 1000
    """Test pairs scored per level at most (a fixed random subset)."""
    cell_scale: float = 1.0
    """Scale of the oracle's cell state (its units are layer-normalised, so 1 is an LSTM cell's usual size)."""
    oracle_code: str = "hybrid"
    """The oracle's code (:class:`OracleEncoder`): ``hybrid``, fixed count units beside learned conjunctions and
    near relations, or ``learned`` alone (the code of the reports made before ``oracle_code`` existed)."""
    forget_bias: float | None = None
    """If set, replaces :attr:`agents.probe.ProbeConfig.forget_bias`; ``None`` keeps the probe exactly as
    :mod:`agents.probe` builds it for agents."""
    init_gain: float | None = None
    """If set, replaces :attr:`agents.probe.ProbeConfig.init_gain` (0: PyTorch's default initialisation)."""
    decoding_steps: int | None = None
    """If set, replaces :attr:`agents.probe.ProbeConfig.decoding_steps` (the paper's decoder-depth ablation)."""
    log_every: int = 0
    """Print the mean training loss to stderr every so many updates (0: never)."""

    def __post_init__(self) -> None:
        for name in ("rooms", "test_rooms", "batch", "eval_per_level"):
            if getattr(self, name) < 1:
                raise ValueError(f"ValidationConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.decoding_steps is not None and self.decoding_steps < 1:
            raise ValueError(f"ValidationConfig.decoding_steps must be >= 1 or None, got {self.decoding_steps}")
        for name in ("updates", "min_pairs", "log_every"):
            if getattr(self, name) < 0:
                raise ValueError(f"ValidationConfig.{name} must be >= 0, got {getattr(self, name)}")
        unknown = [lv for lv in self.levels if lv not in LEVELS]
        if unknown:
            raise ValueError(f"unknown levels {unknown}; known: {list(LEVELS)}")
        object.__setattr__(self, "levels", tuple(self.levels))
        if self.oracle_code not in ORACLE_CODES:
            raise ValueError(f"ValidationConfig.oracle_code must be one of {ORACLE_CODES}, got {self.oracle_code!r}")


def validate(
    kind: str, cfg: ValidationConfig | None = None, probe_cfg: ProbeConfig | None = None, **overrides: Any
) -> dict[str, Any]:
    """Train the probe on the ``oracle`` or ``zero`` state and report test accuracy per level vs the ceilings.

    ``overrides`` replace fields of ``cfg``.  Returns ``{"kind", "config", "levels": {level: {"accuracy",
    "ceiling_analytic", "ceiling_empirical", "train_pairs", "test_pairs", "episode_pairs"}}, "overall":
    {...the first three, means over levels...}, "absent", "final_loss", "data_seconds", "seconds"}``;
    ``absent`` names requested levels left with no train or test pair.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    cfg = replace(cfg or ValidationConfig(), **overrides)
    start = time.perf_counter()
    torch.manual_seed(cfg.seed)
    env_cfg = env_preset(cfg.preset)
    qcfg = QuestionConfig.for_env(env_cfg)
    # The probe detaches its input state by default (the stop-gradient on agents); the oracle's encoder
    # must be trained through it, so the oracle turns that off.  The zero state has nothing to train.
    init = {k: getattr(cfg, k) for k in ("forget_bias", "init_gain", "decoding_steps") if getattr(cfg, k) is not None}
    pcfg = replace(probe_cfg or ProbeConfig(), stop_gradient=kind == "zero", **init)
    table = QuestionTable(qcfg)
    train = build_set(np.random.default_rng([cfg.seed, 0]), env_cfg, qcfg, cfg.rooms, cfg.levels, cfg.min_pairs, table)
    test = build_set(
        np.random.default_rng([cfg.seed, 1]), env_cfg, qcfg, cfg.test_rooms, cfg.levels, cfg.min_pairs // 4, table
    )
    used = [lv for lv in cfg.levels if lv in train.answers and lv in test.answers]
    data_seconds = time.perf_counter() - start

    probe = QAProbe(pcfg)
    encoder = None
    if kind == "oracle":
        encoder = OracleEncoder(
            pcfg.decoder_layers, pcfg.decoder_hidden, cfg.cell_scale, cfg.oracle_code, levels=env_cfg.max_objects
        )
    losses = _train(probe, encoder, train, used, cfg, seed=cfg.seed)

    eval_gen = torch.Generator().manual_seed(cfg.seed + 1)
    report: dict[str, dict[str, float]] = {}
    for lv in used:
        idx = torch.randperm(len(test.answers[lv]), generator=eval_gen)[: cfg.eval_per_level]
        report[lv] = {
            "accuracy": round(_accuracy(probe, encoder, test, lv, idx), 4),
            "ceiling_analytic": round(question_only_ceiling(lv, "all", qcfg), 4),
            "ceiling_empirical": round(empirical_ceiling(train, test, lv), 4),
            "train_pairs": len(train.answers[lv]),
            "test_pairs": len(test.answers[lv]),
            "episode_pairs": train.topped_up[lv] + test.topped_up[lv],
        }
    keys = ("accuracy", "ceiling_analytic", "ceiling_empirical")
    overall = {k: round(float(np.mean([report[lv][k] for lv in used])), 4) for k in keys}
    tail = losses[-max(1, cfg.updates // 10) :] if losses else [float("nan")]
    config = asdict(cfg)
    del config["log_every"]  # progress printing only; leaves the result unchanged
    config["levels"] = list(cfg.levels)
    config["probe"] = {
        "decoder_hidden": pcfg.decoder_hidden,
        "decoding_steps": pcfg.decoding_steps,
        "mlp_hidden": list(pcfg.mlp_hidden),
        "init_gain": pcfg.init_gain,
        "forget_bias": pcfg.forget_bias,
    }
    return {
        "kind": kind,
        "config": config,
        "levels": report,
        "overall": overall,
        "absent": [lv for lv in cfg.levels if lv not in used],
        "final_loss": round(float(np.mean(tail)), 4),
        "data_seconds": round(data_seconds, 1),
        "seconds": round(time.perf_counter() - start, 1),
    }


def format_report(result: dict[str, Any]) -> str:
    """The report as an aligned text table."""
    c = result["config"]
    probe = c.get("probe", {})
    code = f" ({c.get('oracle_code', 'learned')} code)" if result["kind"] == "oracle" else ""
    lines = [
        f"{result['kind']} state{code}: "
        f"{c['updates']} updates of {c['batch']}, lr {c['lr']}, init gain "
        f"{probe.get('init_gain', 0)}, forget bias {probe.get('forget_bias', c.get('forget_bias'))}, "
        f"{c['rooms']} rooms, {result['seconds']} s"
    ]
    lines.append(f"{'level':<16} {'accuracy':>9} {'ceil(an)':>9} {'ceil(emp)':>9} {'test n':>7}")
    rows = list(result["levels"].items()) + [("overall", result["overall"])]
    for name, r in rows:
        n = f"{r['test_pairs']:>7}" if "test_pairs" in r else ""
        lines.append(
            f"{name:<16} {r['accuracy']:>9.3f} {r['ceiling_analytic']:>9.3f} {r['ceiling_empirical']:>9.3f} {n}"
        )
    if result.get("absent"):
        lines.append(f"absent (no train or test pair): {', '.join(result['absent'])}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.diagnostics.probe_validation --kind oracle|zero [--json] [--updates N] ...``.

    Every :class:`ValidationConfig` field is a flag (``--levels`` takes a comma-separated list,
    ``--forget-bias`` a number or ``none``).
    """
    parser = argparse.ArgumentParser(
        prog="python -m lab.diagnostics.probe_validation", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--kind", choices=KINDS, help="the state the probe reads: the oracle's or zeros")
    parser.add_argument("--from", dest="from_file", metavar="FILE", help="print a saved --json report as a table")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    options = {"oracle_code": {"choices": ORACLE_CODES}, "preset": {"choices": sorted(ENV_PRESETS)}}
    config_arguments(parser, ValidationConfig, flags={"preset": "--room"}, options=options)
    args = parser.parse_args(argv)
    if args.from_file:
        try:
            with open(args.from_file) as fh:
                report = json.load(fh)
            text = format_report(report)
        except (OSError, ValueError, KeyError, TypeError) as e:
            parser.exit(2, f"error: {args.from_file} is not a saved --json report of this command ({e!r})\n")
        print(text)
        return
    if args.kind is None:
        parser.error("give --kind oracle|zero, or --from FILE to print a saved report")
    torch.set_num_threads(1)
    cfg = replace_arguments(ValidationConfig(), args)
    result = validate(args.kind, cfg)
    print(json.dumps(result, indent=2) if args.json else format_report(result))


if __name__ == "__main__":
    main()

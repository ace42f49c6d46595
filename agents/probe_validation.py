"""Validating the QA probe before reading any agent through it (issue 4).

Two controls bracket what the probe (:mod:`agents.probe`) can report:

- ``oracle``: the probe reads a state made from the ground truth of the room.  The
  room's objects are encoded as a fixed vector (:func:`encode_objects`) and a learned
  linear *adapter* (part of the oracle, not of the probe) maps it to the probe's initial
  decoder state ``(h, c)``, each ``[decoder_layers, B, decoder_hidden]``.  Adapter and
  probe are trained together with Adam on the QA loss.  A working probe should answer
  (nearly) every level (near-)perfectly given enough updates.
- ``zero``: the state is all zeros (no adapter) and the probe alone is trained; it can
  use only the question, so its accuracy per level should approach the question-only
  ceiling.

Data: rooms drawn by :func:`env.scene.sample_scene` (no rendering), every valid question
of every level from :func:`env.questions.enumerate_questions`, thinned by the suite's own
:func:`env.questions.balanced_subset` so that answers are balanced and the analytic
question-only ceiling (:func:`env.questions.question_only_ceiling`) applies.  Train and
test rooms are disjoint (drawn from separate seeds).  Training batches draw a level
uniformly, then a (room, question) pair uniformly within it, so the numerous comparison
questions do not crowd out the rest.

The report gives, per level and overall (the mean over levels), test top-1 accuracy beside
two question-only ceilings: ``ceiling_analytic`` (env.questions' exact figure for balanced
answers) and ``ceiling_empirical`` (the majority answer of each question string on the
training rooms, the level's majority for strings unseen in training, scored on the test
rooms: what a question-only model fitted to this finite training set could reach).

The committed evidence ``docs/probe_validation_{oracle,zero}.json`` came from::

    python -m agents.probe_validation --kind oracle --json > docs/probe_validation_oracle.json
    python -m agents.probe_validation --kind zero --json > docs/probe_validation_zero.json

(default budget, one CPU thread).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from agents.probe import ProbeConfig, QAProbe, qa_loss
from env.catalog import COLORS
from env.config import EnvConfig
from env.config import preset as env_preset
from env.questions import (
    LEVELS,
    QuestionConfig,
    balanced_subset,
    enumerate_questions,
    question_only_ceiling,
    vocabulary,
)
from env.questions.templates import Question
from env.scene import ObjectSpec, sample_scene
from env.shapes import SHAPES

KINDS = ("oracle", "zero")

#: Features of one object slot: one-hot shape, one-hot colour, (x, y) scaled to [-1, 1].
SLOT_FEATURES = len(SHAPES) + len(COLORS) + 2


def encoding_size(max_objects: int) -> int:
    """Length of :func:`encode_objects`' vector: ``max_objects * (50 + 10 + 2)``."""
    return max_objects * SLOT_FEATURES


def encode_objects(objects: Sequence[ObjectSpec], env_cfg: EnvConfig) -> np.ndarray:
    """The room's ground truth as a float32 vector of :func:`encoding_size` entries.

    Slot ``k`` (the scene's own object order) holds object ``k``'s one-hot shape (``env.SHAPES``
    order), one-hot colour (``env.COLORS`` order) and floor position ``(x / width, y / depth) * 2 - 1``;
    slots past the room's objects are zero.  Size and yaw are left out (no question asks them).
    """
    if len(objects) > env_cfg.max_objects:
        raise ValueError(f"{len(objects)} objects exceed max_objects={env_cfg.max_objects}")
    out = np.zeros((env_cfg.max_objects, SLOT_FEATURES), dtype=np.float32)
    width, depth = env_cfg.room.width, env_cfg.room.depth
    for k, obj in enumerate(objects):
        out[k, SHAPES.index(obj.shape)] = 1.0
        out[k, len(SHAPES) + COLORS.index(obj.color)] = 1.0
        out[k, -2:] = (2.0 * obj.position[0] / width - 1.0, 2.0 * obj.position[1] / depth - 1.0)
    return out.reshape(-1)


@dataclass
class QASet:
    """Balanced question-answer pairs of a set of rooms, per level."""

    encodings: Tensor
    """Room encodings ``[rooms, encoding_size]``."""
    room: dict[str, Tensor]
    """Per level, the room index of each pair ``[n]``."""
    questions: dict[str, Tensor]
    """Per level, tokenised questions ``[n, 15]``."""
    answers: dict[str, Tensor]
    """Per level, answer ids ``[n]``."""
    texts: dict[str, list[str]]
    """Per level, the question strings (for the empirical ceiling)."""


def build_set(
    rng: np.random.Generator, env_cfg: EnvConfig, qcfg: QuestionConfig, rooms: int, levels: Sequence[str]
) -> QASet:
    """Draw ``rooms`` rooms (object count uniform in the preset's range) and their balanced questions."""
    vocab = vocabulary(qcfg.count_values)
    token_cache: dict[str, np.ndarray] = {}
    enc, room, qs, ans, texts = [], defaultdict(list), defaultdict(list), defaultdict(list), defaultdict(list)
    for r in range(rooms):
        n = int(rng.integers(env_cfg.min_objects, env_cfg.max_objects + 1))
        objects = sample_scene(rng, env_cfg, None, n).objects
        enc.append(encode_objects(objects, env_cfg))
        pairs: list[Question] = balanced_subset(rng, objects, enumerate_questions(objects, qcfg, levels=levels), qcfg)
        for q in pairs:
            if q.text not in token_cache:
                token_cache[q.text] = vocab.encode(q.text)
            room[q.level].append(r)
            qs[q.level].append(token_cache[q.text])
            ans[q.level].append(vocab.answer_id(q.answer))
            texts[q.level].append(q.text)
    present = [lv for lv in levels if room[lv]]
    return QASet(
        encodings=torch.from_numpy(np.stack(enc)),
        room={lv: torch.tensor(room[lv]) for lv in present},
        questions={lv: torch.from_numpy(np.stack(qs[lv])) for lv in present},
        answers={lv: torch.tensor(ans[lv]) for lv in present},
        texts={lv: texts[lv] for lv in present},
    )


class OracleAdapter(nn.Module):
    """Linear map from the room encoding to the probe's initial state ``(h, c)``."""

    def __init__(self, in_features: int, layers: int, hidden: int) -> None:
        super().__init__()
        self.layers, self.hidden = layers, hidden
        self.linear = nn.Linear(in_features, 2 * layers * hidden)

    def forward(self, encoding: Tensor) -> tuple[Tensor, Tensor]:
        """``[B, in_features]`` -> ``(h, c)``, each ``[layers, B, hidden]``."""
        out = self.linear(encoding).view(-1, 2, self.layers, self.hidden).permute(1, 2, 0, 3)
        return out[0].contiguous(), out[1].contiguous()


def _state(kind: str, adapter: OracleAdapter | None, encoding: Tensor, pcfg: ProbeConfig) -> tuple[Tensor, Tensor]:
    if kind == "oracle":
        assert adapter is not None
        return adapter(encoding)
    zeros = torch.zeros(pcfg.decoder_layers, encoding.shape[0], pcfg.decoder_hidden)
    return zeros, zeros


def empirical_ceiling(train: QASet, test: QASet, level: str) -> float:
    """Test accuracy of answering each question string with its majority answer on the training rooms."""
    by_text: dict[str, Counter[int]] = defaultdict(Counter)
    overall: Counter[int] = Counter()
    for text, a in zip(train.texts[level], train.answers[level].tolist(), strict=True):
        by_text[text][a] += 1
        overall[a] += 1
    fallback = overall.most_common(1)[0][0] if overall else -1
    hits = [
        (by_text[t].most_common(1)[0][0] if t in by_text else fallback) == a
        for t, a in zip(test.texts[level], test.answers[level].tolist(), strict=True)
    ]
    return float(np.mean(hits))


def validate(
    kind: str,
    preset: str = "cpu",
    rooms: int = 2000,
    test_rooms: int = 300,
    updates: int = 1500,
    batch: int = 128,
    lr: float = 1e-3,
    seed: int = 0,
    levels: Sequence[str] = LEVELS,
    probe_cfg: ProbeConfig | None = None,
    eval_per_level: int = 1000,
) -> dict[str, Any]:
    """Train the probe on the ``oracle`` or ``zero`` state and report test accuracy per level vs the ceilings.

    Returns ``{"kind", "config", "levels": {level: {"accuracy", "ceiling_analytic", "ceiling_empirical",
    "train_pairs", "test_pairs"}}, "overall": {...same, means over levels...}, "final_loss", "seconds"}``.
    Accuracy is scored on at most ``eval_per_level`` test pairs per level (a fixed random subset).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    start = time.perf_counter()
    torch.manual_seed(seed)
    env_cfg = env_preset(preset)
    qcfg = QuestionConfig.for_env(env_cfg)
    pcfg = probe_cfg or ProbeConfig()
    # The probe detaches its input state by default (the stop-gradient on agents); the oracle's adapter
    # must be trained through it, so the oracle turns that off.  The zero state has nothing to train.
    pcfg = replace(pcfg, stop_gradient=kind == "zero")
    train = build_set(np.random.default_rng([seed, 0]), env_cfg, qcfg, rooms, levels)
    test = build_set(np.random.default_rng([seed, 1]), env_cfg, qcfg, test_rooms, levels)
    used = [lv for lv in levels if lv in train.answers and lv in test.answers]

    probe = QAProbe(pcfg)
    adapter = (
        OracleAdapter(train.encodings.shape[1], pcfg.decoder_layers, pcfg.decoder_hidden) if kind == "oracle" else None
    )
    params = list(probe.parameters()) + (list(adapter.parameters()) if adapter is not None else [])
    opt = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)
    losses: list[float] = []
    for _ in range(updates):
        lv_idx = torch.randint(len(used), (batch,), generator=gen)
        rows_r, rows_q, rows_a = [], [], []
        for i, lv in enumerate(used):
            count = int((lv_idx == i).sum())
            if count == 0:
                continue
            pick = torch.randint(len(train.answers[lv]), (count,), generator=gen)
            rows_r.append(train.room[lv][pick])
            rows_q.append(train.questions[lv][pick])
            rows_a.append(train.answers[lv][pick])
        r, q, a = torch.cat(rows_r), torch.cat(rows_q), torch.cat(rows_a)
        loss = qa_loss(probe(_state(kind, adapter, train.encodings[r], pcfg), q), a)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))

    probe.eval()
    eval_gen = torch.Generator().manual_seed(seed + 1)
    report: dict[str, dict[str, float]] = {}
    with torch.no_grad():
        for lv in used:
            n = len(test.answers[lv])
            idx = torch.randperm(n, generator=eval_gen)[:eval_per_level]
            correct = 0
            for chunk in idx.split(512):
                logits = probe(
                    _state(kind, adapter, test.encodings[test.room[lv][chunk]], pcfg), test.questions[lv][chunk]
                )
                correct += int((logits.argmax(-1) == test.answers[lv][chunk]).sum())
            report[lv] = {
                "accuracy": round(correct / len(idx), 4),
                "ceiling_analytic": round(question_only_ceiling(lv, "all", qcfg), 4),
                "ceiling_empirical": round(empirical_ceiling(train, test, lv), 4),
                "train_pairs": len(train.answers[lv]),
                "test_pairs": n,
            }
    keys = ("accuracy", "ceiling_analytic", "ceiling_empirical")
    overall = {k: round(float(np.mean([report[lv][k] for lv in used])), 4) for k in keys}
    tail = losses[-max(1, updates // 10) :] if losses else [float("nan")]
    return {
        "kind": kind,
        "config": {
            "preset": preset,
            "rooms": rooms,
            "test_rooms": test_rooms,
            "updates": updates,
            "batch": batch,
            "lr": lr,
            "seed": seed,
            "encoding_size": int(train.encodings.shape[1]),
            "probe": {
                "decoder_hidden": pcfg.decoder_hidden,
                "decoding_steps": pcfg.decoding_steps,
                "mlp_hidden": list(pcfg.mlp_hidden),
            },
        },
        "levels": report,
        "overall": overall,
        "final_loss": round(float(np.mean(tail)), 4),
        "seconds": round(time.perf_counter() - start, 1),
    }


def format_report(result: dict[str, Any]) -> str:
    """The report as an aligned text table."""
    lines = [f"{result['kind']} state: {result['config']['updates']} updates, {result['seconds']} s"]
    lines.append(f"{'level':<16} {'accuracy':>9} {'ceil(an)':>9} {'ceil(emp)':>9}")
    rows = list(result["levels"].items()) + [("overall", result["overall"])]
    for name, r in rows:
        lines.append(f"{name:<16} {r['accuracy']:>9.3f} {r['ceiling_analytic']:>9.3f} {r['ceiling_empirical']:>9.3f}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``python -m agents.probe_validation --kind oracle|zero [--json] [--updates N]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kind", choices=KINDS, required=True)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--updates", type=int, default=1500)
    parser.add_argument("--rooms", type=int, default=2000, help="training rooms")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="cpu")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    result = validate(args.kind, preset=args.preset, rooms=args.rooms, updates=args.updates, seed=args.seed)
    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

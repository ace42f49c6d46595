"""Post-hoc QA probing of a frozen agent on recorded episodes (paper, Sections 4-5).

The probe is model-agnostic: it reads an agent only through its recurrent state ``(h, c)``.  So an
agent, ours or anyone's, can be probed after training: record the state it ends its episodes in,
train a fresh :class:`agents.probe.QAProbe` on those frozen states, and score it on held-out rooms.

    python -m agents.probe collect --checkpoint C --episodes N --seed S --out states.safetensors
    python -m agents.probe train --train states_train.safetensors --test states_test.safetensors [--json]
    python -m agents.probe run --checkpoint C --train-episodes 2000 --test-episodes 500 --seed S [--json]
    python -m agents.probe calibrate --checkpoint C [--episodes 200] [--check-episodes 200]

``collect`` plays N episodes with the agent's policy (:func:`agents.rollout.rollout`, batched) in
unconstrained rooms of the checkpoint's preset, seeded from ``--seed`` (held out from training
rooms as in :mod:`agents.probing.evaluate`; give the train and the test file different seeds).  ``train``
trains the probe with *many questions per episode*: every valid question of the room
(:func:`env.questions.enumerate_questions`), thinned to balanced answers by
:func:`env.questions.balanced_subset` (which assumes rooms drawn without a constraint, as
``collect`` draws them); each batch draws a level uniformly, then a (room, question) pair
uniformly within it; Adam on the cross-entropy.  One room's tens of questions are tens of facts
learned from one episode, where the online probe of training sees one question per episode.
``run`` does both in one go (temporary files, or ``--keep DIR``).  ``calibrate`` fits the temperature of the
checkpoint's probes on held-out rooms and writes it beside them (:mod:`agents.probing.calibrate`).  ``--reader R``
(collect and run) records R's network instead, as it consumes the very episodes C's agent plays: C's policy, R's
representation.  With an untrained R, or another trained agent, it compares what two networks keep of the same
frames.

Report (one JSON object with ``--json``): per level the test top-1 ``accuracy``, its Wilson 95%
interval ``ci95`` and ``n`` (test pairs scored, at most ``--eval-per-level``; pairs of one room are
correlated, so the interval is optimistic), the question-only ``ceiling``
(:func:`env.questions.question_only_ceiling`, exact for balanced answers) and ``ceiling_empirical``
(the majority answer of each question string on the training rooms); ``control``: the same probe
trained the same way on all-zero states (what the question alone gives); ``online``, when the
checkpoint has one: the probe trained online beside the agent, scored on the same pairs without
retraining; ``overall`` pools the levels.  ``compositional``: a probe trained on ``shape``
questions of the compositional split's train pairs only, scored on the train and test pairs of the
test rooms (:mod:`env.questions.split`).  ``--out DIR`` saves the trained probe
(:func:`agents.probing.saved_probe.save_probe`, :func:`~agents.probing.saved_probe.load_probe`).

State file protocol (how to probe your own agent)
-------------------------------------------------
A state file is a safetensors file with two float32 tensors and string metadata:

* ``h`` and ``c``: ``[N, layers, hidden]``, the recurrent state of N episodes at the step the
  questions are asked about (ours: after the agent consumed the episode's last frame).  Any
  agent whose memory is an LSTM-like ``(h, c)`` fits; the probe's decoder LSTM is sized from it.
* metadata ``"format"``: ``"probing-emergent-semantics/states/1"``;
* metadata ``"episodes"``: a JSON list of N objects, in the tensors' order, each
  ``{"objects": [{"shape", "color", "size", "position": [x, y], "yaw", "radius"}, ...],
  "seed", "return"}``: the room's objects (``env.SHAPES``, ``env.COLORS``, ``env.SIZES``
  names; position in metres on the floor; ``yaw`` degrees, optional; ``radius`` the footprint
  circle's radius in metres, optional: computed for an upright object when absent); ``seed``
  and ``return`` are informative and may be null;
* metadata ``"env_config"``: a JSON object read by :meth:`env.config.EnvConfig.from_dict`
  (missing fields take the ``paper`` defaults).  It fixes "near" and "far"
  (:meth:`env.questions.QuestionConfig.for_env` scales them with ``room.object_scale``);
* metadata ``"agent"``: a JSON object describing the agent, free-form (ours: kind,
  checkpoint, frames, policy).

:func:`write_states` writes one from tensors and :class:`env.scene.ObjectSpec` lists.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import safetensors
import safetensors.torch
import torch
from torch import Tensor
from tqdm import tqdm

from agents.checkpoint import load_checkpoint, read_tagged_safetensors
from agents.loading import initial_agent, load_agent
from agents.nets import LSTMAgent
from agents.probe import ProbeConfig, QABatch, QAProbe, level_uniform_picks, train_qa
from agents.probing.calibrate import add_arguments as calibrate_arguments
from agents.probing.calibrate import run as run_calibration
from agents.probing.evaluate import eval_seeds, summarise
from agents.probing.recency import by_recency, question_recency, steps_since_in_view
from agents.probing.saved_probe import save_probe
from agents.probing.stats import calibration, paired_bootstrap
from agents.rollout import rollout
from env.cli import config_arguments, replace_arguments
from env.config import PRESETS as ENV_PRESETS
from env.config import EnvConfig
from env.questions import (
    LEVELS,
    QuestionConfig,
    balanced_subset,
    enumerate_questions,
    majority_answer_hits,
    question_only_ceiling,
)
from env.questions.seen import SEEN_PIXELS, question_objects
from env.questions.vocab import vocabulary
from env.room_env import RoomEnv
from env.scene import ObjectSpec, footprint_radius, validate_object

STATES_FORMAT = "probing-emergent-semantics/states/1"
POSTHOC_BLOCK = 100  # seed block of collected rooms: apart from agents.probing.evaluate's blocks 0..10
EVAL_CHUNK = 1024


class StatesFileError(ValueError):
    """A state file that does not follow the protocol; the message names the file and the problem."""


# ----------------------------------------------------------------------------- state files
@dataclass
class StateSet:
    """The content of a state file (see the module docstring)."""

    h: Tensor
    """``[N, layers, hidden]`` float32."""
    c: Tensor
    """``[N, layers, hidden]`` float32."""
    objects: list[list[ObjectSpec]]
    """Each episode's room."""
    seeds: list[int | None]
    """Each episode's room seed (None if unknown)."""
    returns: list[float | None]
    """Each episode's return (None if unknown)."""
    env_cfg: EnvConfig
    """The room config the episodes ran in."""
    agent: dict[str, Any]
    """Free-form description of the agent."""
    best_pixels: np.ndarray | None = None
    """``[N, max_objects]``: each object's most visible pixels in one frame of the episode (``best_pixels`` in the
    file), for the seen-object protocol; None in files written without it."""
    since_in_view: np.ndarray | None = None
    """``[N, max_objects]``: per object, the frames since it was last in view at the final state's frame
    (``since_in_view`` in the file; -1 if never), for the ``by_recency`` split; None in files written without it."""

    def seen_step(self) -> np.ndarray | None:
        """For :func:`build_questions`: 0 where an object was seen (>= SEEN_PIXELS in some frame), 1 where not."""
        return None if self.best_pixels is None else (self.best_pixels < SEEN_PIXELS).astype(np.int64)


def _object_json(o: ObjectSpec) -> dict[str, Any]:
    return {
        "shape": o.shape,
        "color": o.color,
        "size": o.size,
        "position": [float(o.position[0]), float(o.position[1])],
        "yaw": float(o.yaw),
        "radius": float(o.radius),
    }


def write_states(
    path: str | Path,
    h: Tensor,
    c: Tensor,
    objects: Sequence[Sequence[ObjectSpec]],
    env_cfg: EnvConfig,
    agent: dict[str, Any],
    seeds: Sequence[int | None] | None = None,
    returns: Sequence[float | None] | None = None,
    best_pixels: np.ndarray | None = None,
    since_in_view: np.ndarray | None = None,
) -> Path:
    """Write a state file: ``h``, ``c`` ``[N, layers, hidden]`` and each episode's objects (module docstring), and
    optionally ``best_pixels`` ``[N, max_objects]`` for the seen-object protocol and ``since_in_view`` (the same
    shape) for the recency split."""
    n = len(objects)
    seeds = list(seeds) if seeds is not None else [None] * n
    returns = list(returns) if returns is not None else [None] * n
    if h.shape != c.shape or h.dim() != 3 or h.shape[0] != n or len(seeds) != n or len(returns) != n:
        raise ValueError(f"h {tuple(h.shape)}, c {tuple(c.shape)} must be [N, layers, hidden] for N={n} episodes")
    episodes = [
        {"objects": [_object_json(o) for o in objs], "seed": s, "return": r}
        for objs, s, r in zip(objects, seeds, returns, strict=True)
    ]
    metadata = {
        "format": STATES_FORMAT,
        "episodes": json.dumps(episodes),
        "env_config": json.dumps(env_cfg.to_dict()),
        "agent": json.dumps(agent),
    }
    tensors = {"h": h.detach().float().cpu().contiguous(), "c": c.detach().float().cpu().contiguous()}
    if best_pixels is not None:
        tensors["best_pixels"] = torch.from_numpy(np.ascontiguousarray(best_pixels, dtype=np.int64))
    if since_in_view is not None:
        tensors["since_in_view"] = torch.from_numpy(np.ascontiguousarray(since_in_view, dtype=np.int64))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    safetensors.torch.save_file(tensors, str(path), metadata=metadata)
    return path


def _parse_object(d: Any, env_cfg: EnvConfig) -> ObjectSpec:
    if not isinstance(d, dict) or not {"shape", "color", "size", "position"} <= set(d):
        raise ValueError(f"an object needs shape, color, size and position, got {d!r}")
    x, y = (float(v) for v in d["position"])
    radius = d.get("radius")
    radius = footprint_radius(d["shape"], d["size"], env_cfg.room) if radius is None else float(radius)
    obj = ObjectSpec(str(d["shape"]), str(d["color"]), str(d["size"]), (x, y), float(d.get("yaw", 0.0)), radius)
    validate_object(obj)
    return obj


def read_states(path: str | Path) -> StateSet:
    """Read and check a state file; :class:`StatesFileError` says what does not follow the protocol."""
    path = Path(path)
    tensors, meta = read_tagged_safetensors(path, STATES_FORMAT, StatesFileError, "no such state file")
    h, c = tensors.get("h"), tensors.get("c")
    if h is None or c is None or h.shape != c.shape or h.dim() != 3:
        shapes = {k: tuple(v.shape) for k, v in tensors.items()}
        raise StatesFileError(f"{path}: needs tensors h and c of one shape [N, layers, hidden], has {shapes}")
    if not (torch.isfinite(h).all() and torch.isfinite(c).all()):
        raise StatesFileError(f"{path}: h or c holds NaN or infinite values")
    try:
        env_cfg = EnvConfig.from_dict(json.loads(meta.get("env_config", "{}")))
        episodes = json.loads(meta["episodes"])
        agent = json.loads(meta.get("agent", "{}"))
    except (KeyError, TypeError, ValueError) as e:
        raise StatesFileError(f"{path}: metadata episodes / env_config / agent unreadable ({e})") from e
    if not isinstance(episodes, list) or len(episodes) != h.shape[0]:
        raise StatesFileError(f"{path}: {h.shape[0]} states but metadata lists {len(episodes)} episodes")
    objects = []
    for i, episode in enumerate(episodes):
        try:
            objects.append([_parse_object(d, env_cfg) for d in episode["objects"]])
        except (KeyError, TypeError, ValueError) as e:
            raise StatesFileError(f"{path}: episode {i}: {e}") from e
    seeds = [e.get("seed") for e in episodes]
    returns = [e.get("return") for e in episodes]
    best = tensors.get("best_pixels")
    if best is not None and (best.dim() != 2 or best.shape[0] != h.shape[0]):
        raise StatesFileError(
            f"{path}: best_pixels must be [N, max_objects] for N={h.shape[0]}, is {tuple(best.shape)}"
        )
    best_pixels = None if best is None else best.numpy().astype(np.int64)
    since = tensors.get("since_in_view")
    if since is not None and (since.dim() != 2 or since.shape[0] != h.shape[0]):
        raise StatesFileError(
            f"{path}: since_in_view must be [N, max_objects] for N={h.shape[0]}, is {tuple(since.shape)}"
        )
    since_in_view = None if since is None else since.numpy().astype(np.int64)
    return StateSet(h.float(), c.float(), objects, seeds, returns, env_cfg, agent, best_pixels, since_in_view)


# ----------------------------------------------------------------------------- collection
def _about(ckpt: Any) -> dict[str, Any]:
    """A checkpoint as a state file's ``agent`` metadata names it."""
    return {
        "kind": ckpt.config.agent,
        "checkpoint": str(ckpt.folder),
        "frames": ckpt.counters.frames,
        "updates": ckpt.counters.updates,
    }


UNTRAINED = "untrained"
"""A reader name: the acting checkpoint's architecture at its run's initial weights
(:func:`agents.loading.initial_agent`: ``torch.manual_seed(seed)``, ``make_agent`` and the run's ``encoder_init``,
as training starts a run)."""


def untrained_like(checkpoint: str | Path) -> LSTMAgent:
    """The network ``checkpoint``'s run started from: its architecture, at the weights its seed drew first."""
    loaded = load_agent(checkpoint)
    return initial_agent(loaded.checkpoint.config, loaded.env_cfg).eval()


def reader_name(spec: str) -> str:
    """The name a reader's results go under: ``untrained``, or the checkpoint folder's name."""
    return UNTRAINED if spec == UNTRAINED else Path(spec).name


def collect(
    checkpoint: str | Path,
    episodes: int,
    seed: int,
    out: str | Path,
    batch_size: int = 32,
    greedy: bool = False,
    block: int = POSTHOC_BLOCK,
    shapes: tuple[str, ...] | None = None,
    reader: str | Path | None = None,
) -> Path:
    """Play ``episodes`` held-out rooms with the checkpoint's agent and write their final states (a state file).

    ``shapes`` draws the rooms from those shapes instead of the checkpoint's own (``EnvConfig.shapes``); the
    state file records them, so that the probe's questions range over them too.  ``reader``, another checkpoint
    of the same frame size, is the network whose states are written as it consumes the episodes the
    checkpoint's agent plays (:func:`agents.rollout.rollout`): the policy of one, the representation of the other.
    """
    if reader is None:
        return collect_readers(checkpoint, episodes, seed, {"agent": out}, batch_size, greedy, block, shapes)["agent"]
    return collect_readers(
        checkpoint, episodes, seed, {str(reader): out}, batch_size, greedy, block, shapes, own=False
    )[str(reader)]


def collect_readers(
    checkpoint: str | Path,
    episodes: int,
    seed: int,
    outs: dict[str, str | Path],
    batch_size: int = 32,
    greedy: bool = False,
    block: int = POSTHOC_BLOCK,
    shapes: tuple[str, ...] | None = None,
    own: bool = True,
) -> dict[str, Path]:
    """Play the rooms once and write one state file per network reading them: ``outs`` maps ``"agent"`` (the
    checkpoint's own states, when ``own``) and each reader (:data:`UNTRAINED` or a checkpoint of the same frame
    size) to its file.  Every file holds the same episodes, objects and visibility; only the states differ."""
    if episodes < 1 or batch_size < 1:
        raise ValueError(f"episodes and batch_size must be >= 1, got {episodes} and {batch_size}")
    policy = load_agent(checkpoint)
    env_cfg = policy.env_cfg if shapes is None else replace(policy.env_cfg, shapes=shapes)
    specs = [name for name in outs if not (own and name == "agent")]
    readers, about = [], {}
    for spec in specs:
        if spec == UNTRAINED:
            readers.append(untrained_like(checkpoint))
            about[spec] = {**_about(policy.checkpoint), "weights": "the run's initial weights (untrained)"}
            continue
        reading = load_agent(spec)
        size, other = (policy.env_cfg.height, policy.env_cfg.width), (reading.env_cfg.height, reading.env_cfg.width)
        if size != other:
            raise ValueError(f"the reader {spec} sees {other[1]}x{other[0]} frames, the agent {size[1]}x{size[0]}")
        readers.append(reading.model)
        about[spec] = _about(reading.checkpoint)
    seeds = eval_seeds(seed, block, episodes)
    generator = None if greedy else torch.Generator().manual_seed(seeds[0])
    # Visibility tracked for the seen-object protocol (a segmentation render per step; the frames are the same).
    rooms = [RoomEnv(replace(env_cfg, track_visibility=True)) for _ in range(min(batch_size, episodes))]
    try:
        with tqdm(total=episodes, desc="collect", unit="episode", file=sys.stderr, dynamic_ncols=True) as bar:
            done = rollout(
                policy.model,
                rooms,
                seeds,
                greedy=greedy,
                generator=generator,
                on_episodes=bar.update,
                readers=readers,
            )
    finally:
        for room in rooms:
            room.close()
    policy_about = {"policy": "greedy" if greedy else "sampled", "state": "after the last consumed frame"}
    written: dict[str, Path] = {}
    for name, out in outs.items():
        if own and name == "agent":
            h, c, agent = done.h, done.c, {**_about(policy.checkpoint), **policy_about}
        else:
            r = specs.index(name)
            h, c = done.reader_h[r], done.reader_c[r]
            agent = {**about[name], **policy_about, "actions_of": _about(policy.checkpoint)}
        written[name] = write_states(
            out, h, c, done.objects, env_cfg, agent, done.seeds, done.returns.tolist(), done.best_pixels,
            done.since_in_view,
        )  # fmt: skip
    return written


# ----------------------------------------------------------------------------- questions
@dataclass
class QuestionSet:
    """Question-answer pairs of a set of rooms, per level (rooms index the state file's episodes)."""

    room: dict[str, Tensor]
    """Per level, the episode index of each pair ``[n]``."""
    tokens: dict[str, Tensor]
    """Per level, tokenised questions ``[n, 15]``."""
    answers: dict[str, Tensor]
    """Per level, answer ids ``[n]``."""
    texts: dict[str, list[str]]
    """Per level, the question strings (for the empirical ceiling)."""
    seen_by: dict[str, Tensor] | None = None
    """Per level, the first step by which every object of the pair's question was seen ``[n]`` (the episode's
    length if never; :mod:`env.questions.seen`), when the rooms' ``seen_step`` was given; else None."""
    never: int = 1
    """The ``seen_by`` of a pair whose objects were not all seen (the final state is after the episode's last
    frame, so a pair is seen at the episode's end when ``seen_by < never``)."""
    recency: dict[str, Tensor] | None = None
    """Per level, the steps since the pair's objects were last in view at the step it is asked ``[n]``
    (:mod:`agents.probing.recency`; ``NOT_SEEN`` if one never was), when the rooms' per-frame ``pixels`` were
    given; else None."""


def build_questions(
    rooms: Sequence[Sequence[ObjectSpec]],
    qcfg: QuestionConfig,
    levels: Sequence[str],
    rng: np.random.Generator,
    split: str = "all",
    per_room: int = 0,
    seen_step: np.ndarray | None = None,
    never: int = 1,
    pixels: np.ndarray | None = None,
    ask_step: int | None = None,
    since: np.ndarray | None = None,
) -> QuestionSet:
    """Every valid question of each room, answer-balanced; at most ``per_room`` per room when it is > 0.

    ``seen_step`` ``[rooms, max_objects]`` (each object's first seen step, ``never`` if not seen) adds each pair's
    ``seen_by``; ``pixels`` ``[rooms, T, max_objects]`` (each object's visible pixels per frame) adds each pair's
    ``recency`` at ``ask_step`` (default the last frame, where the final state is read); ``since`` ``[rooms,
    max_objects]`` (each object's frames since it was last in view, -1 if never: a state file's ``since_in_view``)
    gives the same without the frames."""
    vocab = vocabulary(qcfg.count_values)
    cache: dict[str, np.ndarray] = {}
    room, tokens, answers, texts = defaultdict(list), defaultdict(list), defaultdict(list), defaultdict(list)
    seen_by: dict[str, list[int]] = defaultdict(list)
    recency: dict[str, list[int]] = defaultdict(list)
    if pixels is not None:
        if since is not None:
            raise ValueError("give build_questions the frames' pixels or the objects' since, not both")
        since = steps_since_in_view(pixels, pixels.shape[1] - 1 if ask_step is None else ask_step)
    for r, objects in enumerate(rooms):
        pairs = balanced_subset(rng, objects, enumerate_questions(objects, qcfg, split, levels), qcfg)
        if 0 < per_room < len(pairs):
            pairs = [pairs[i] for i in sorted(rng.choice(len(pairs), per_room, replace=False))]
        for q in pairs:
            if q.text not in cache:
                cache[q.text] = vocab.encode(q.text)
            room[q.level].append(r)
            tokens[q.level].append(cache[q.text])
            answers[q.level].append(vocab.answer_id(q.answer))
            texts[q.level].append(q.text)
            if seen_step is not None:
                about = question_objects(q.level, q.slots, objects)
                seen_by[q.level].append(int(seen_step[r][about].max()) if about else 0)
            if since is not None:
                recency[q.level].append(question_recency(since[r], question_objects(q.level, q.slots, objects)))
    present = [lv for lv in levels if room[lv]]
    return QuestionSet(
        room={lv: torch.tensor(room[lv]) for lv in present},
        tokens={lv: torch.from_numpy(np.stack(tokens[lv])) for lv in present},
        answers={lv: torch.tensor(answers[lv]) for lv in present},
        texts={lv: texts[lv] for lv in present},
        seen_by={lv: torch.tensor(seen_by[lv]) for lv in present} if seen_step is not None else None,
        never=never,
        recency={lv: torch.tensor(recency[lv], dtype=torch.int64) for lv in present} if since is not None else None,
    )


def empirical_ceiling_hits(train: QuestionSet, test: QuestionSet, level: str, index: Tensor) -> list[bool]:
    """Per scored test pair: does the majority answer of its string on the training rooms get it right?"""
    train_texts = train.texts.get(level, [])
    train_answers = train.answers[level].tolist() if level in train.texts else []
    answers = test.answers[level].tolist()
    rows = index.tolist()
    return majority_answer_hits(
        train_texts, train_answers, [test.texts[level][i] for i in rows], [answers[i] for i in rows]
    )


# ----------------------------------------------------------------------------- training
@dataclass(frozen=True)
class PosthocConfig:
    """How the post-hoc probe is trained and scored."""

    updates: int = 1500
    """Adam updates of each probe (main, control and compositional)."""
    batch_size: int = 128
    """Question-answer pairs per update."""
    learning_rate: float = 1e-3
    """Adam's learning rate."""
    decoding_steps: int = 12
    """Steps the probe's decoder is unrolled for (the paper's depth ablation varies it)."""
    init_gain: float = ProbeConfig.init_gain
    """The probe's weight scale at initialisation (:attr:`agents.probe.ProbeConfig.init_gain`; 0: PyTorch's)."""
    forget_bias: float = ProbeConfig.forget_bias
    """The decoder's forget-gate bias at initialisation (:attr:`agents.probe.ProbeConfig.forget_bias`)."""
    levels: tuple[str, ...] = LEVELS
    """Levels trained and scored."""
    eval_per_level: int = 2000
    """Most test pairs scored per level (a fixed random subset)."""
    questions_per_room: int = 0
    """Training pairs kept per room; 0 keeps every balanced pair (the many-questions mode), 1 is the online regime."""
    control: bool = True
    """Also train the zero-state control."""
    compositional: bool = True
    """Also train and score the compositional-split probe on ``shape`` questions."""
    seed: int = 0
    """Seed of the question thinning, the batches and the probe's initialisation."""

    def __post_init__(self) -> None:
        for name in ("updates", "batch_size", "decoding_steps", "eval_per_level"):
            if getattr(self, name) < 1:
                raise ValueError(f"PosthocConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.questions_per_room < 0 or self.learning_rate <= 0:
            raise ValueError("questions_per_room must be >= 0 and learning_rate > 0")
        unknown = [lv for lv in self.levels if lv not in LEVELS]
        if unknown or not self.levels:
            raise ValueError(f"unknown or no levels {unknown}; known levels: {', '.join(LEVELS)}")


def _states(h: Tensor, c: Tensor, rows: Tensor, zero: bool) -> tuple[Tensor, Tensor]:
    """The probe's input ``(h, c)`` ``[layers, B, hidden]`` for episodes ``rows`` (zeros for the control)."""
    hs, cs = h[rows].transpose(0, 1), c[rows].transpose(0, 1)
    if zero:
        return torch.zeros_like(hs), torch.zeros_like(cs)
    return hs.contiguous(), cs.contiguous()


def train_probe(
    states: StateSet, qset: QuestionSet, probe_cfg: ProbeConfig, cfg: PosthocConfig, zero: bool, desc: str
) -> tuple[QAProbe, float]:
    """A fresh probe trained on frozen states (zeros if ``zero``); returns it and its mean loss over the last 10%."""
    torch.manual_seed(cfg.seed)
    probe = QAProbe(probe_cfg)
    opt = torch.optim.Adam(probe.parameters(), lr=cfg.learning_rate)
    gen = torch.Generator().manual_seed(cfg.seed)
    levels = list(qset.answers)

    def next_batch() -> QABatch:
        rows, questions, answers = [], [], []
        for i, pick in level_uniform_picks([len(qset.answers[lv]) for lv in levels], cfg.batch_size, gen):
            lv = levels[i]
            rows.append(qset.room[lv][pick])
            questions.append(qset.tokens[lv][pick])
            answers.append(qset.answers[lv][pick])
        state = _states(states.h, states.c, torch.cat(rows), zero)
        return QABatch(state, torch.cat(questions), torch.cat(answers))

    losses = train_qa(probe, next_batch, opt, cfg.updates, desc=desc, leave=False)
    probe.eval()
    return probe, float(np.mean(losses[-max(1, len(losses) // 10) :]))


@torch.no_grad()
def score_detail(
    probe: QAProbe, states: StateSet, qset: QuestionSet, level: str, index: Tensor, zero: bool
) -> tuple[list[bool], list[float]]:
    """Right/wrong of the probe's top-1 answer on the pairs ``index`` of a level, and its probability."""
    hits: list[bool] = []
    confidence: list[float] = []
    for chunk in index.split(EVAL_CHUNK):
        rows = qset.room[level][chunk]
        logits = probe(_states(states.h, states.c, rows, zero), qset.tokens[level][chunk])
        top = logits.float().softmax(-1).max(-1)
        hits += (top.indices == qset.answers[level][chunk]).tolist()
        confidence += top.values.tolist()
    return hits, confidence


def score(probe: QAProbe, states: StateSet, qset: QuestionSet, level: str, index: Tensor, zero: bool) -> list[bool]:
    """Right/wrong of the probe's top-1 answer on the pairs ``index`` of a level."""
    return score_detail(probe, states, qset, level, index, zero)[0]


# ----------------------------------------------------------------------------- the report
OnlineProbe = tuple[ProbeConfig, dict[str, Tensor]]


def online_probe_of(checkpoint: str | Path) -> OnlineProbe | None:
    """The online-trained probe of a checkpoint (its config and weights), or None if the run had none."""
    ckpt = load_checkpoint(checkpoint)
    return None if ckpt.probe_state is None else (ckpt.config.probe, ckpt.probe_state)


def _probe_config(states: StateSet, qcfg: QuestionConfig, cfg: PosthocConfig) -> ProbeConfig:
    _, layers, hidden = states.h.shape
    vocab_size = len(vocabulary(qcfg.count_values))
    return ProbeConfig(
        vocab_size=vocab_size,
        decoder_layers=layers,
        decoder_hidden=hidden,
        decoding_steps=cfg.decoding_steps,
        init_gain=cfg.init_gain,
        forget_bias=cfg.forget_bias,
    )


def _check_pair(train: StateSet, test: StateSet) -> QuestionConfig:
    """The question config both files share; ValueError if their states or rooms do not match."""
    if train.h.shape[1:] != test.h.shape[1:]:
        raise ValueError(
            f"train states are {tuple(train.h.shape[1:])} per episode, test states {tuple(test.h.shape[1:])}"
        )
    qcfg = QuestionConfig.for_env(train.env_cfg)
    if QuestionConfig.for_env(test.env_cfg) != qcfg:
        raise ValueError("train and test files come from rooms with different object scales (near/far distances)")
    overlap = {s for s in train.seeds if s is not None} & {s for s in test.seeds if s is not None}
    if overlap:
        print(f"warning: {len(overlap)} room seeds are in both the train and the test file", file=sys.stderr)
    return qcfg


def _online(online: OnlineProbe | None, pcfg: ProbeConfig) -> QAProbe | None:
    if online is None:
        return None
    cfg, weights = online
    if (cfg.decoder_layers, cfg.decoder_hidden) != (pcfg.decoder_layers, pcfg.decoder_hidden):
        raise ValueError(f"the online probe reads {cfg.decoder_layers}x{cfg.decoder_hidden} states, not the file's")
    probe = QAProbe(replace(cfg, stop_gradient=True))
    try:
        probe.load_state_dict(weights, strict=True)
    except RuntimeError as e:
        raise ValueError(f"the online probe's weights do not fit its config ({e})") from e
    return probe.eval()


def _eval_index(qset: QuestionSet, level: str, limit: int, seed: int) -> Tensor:
    gen = torch.Generator().manual_seed(seed + LEVELS.index(level))
    return torch.randperm(len(qset.answers[level]), generator=gen)[:limit]


def score_levels(
    probes: dict[str, tuple[QAProbe, bool]],
    train: QuestionSet,
    test: StateSet,
    test_q: QuestionSet,
    levels: list[str],
    cfg: PosthocConfig,
    qcfg: QuestionConfig,
    keep: bool = False,
) -> dict[str, Any]:
    """Per level (and pooled as ``overall``) each probe's top-1 accuracy beside the two ceilings, and the probe's
    calibration (``ece`` and the ``reliability`` bins, :func:`agents.probing.stats.calibration`).

    ``keep`` adds ``"_scored"``: per level the main probe's right/wrong on each scored pair with its room, whether
    it is seen and its recency, for paired comparisons between readers of the same episodes (not for JSON)."""
    report: dict[str, Any] = {}
    pooled: dict[str, list[bool]] = defaultdict(list)
    confidence: list[float] = []
    scored: dict[str, dict[str, list]] = {}
    weighted_ceiling = 0.0
    for lv in levels:
        idx = _eval_index(test_q, lv, cfg.eval_per_level, cfg.seed)
        hits, conf = {}, []
        for name, (p, zero) in probes.items():
            hits[name], c = score_detail(p, test, test_q, lv, idx, zero)
            if name == "probe":
                conf = c
        confidence += conf
        ceiling_hits = empirical_ceiling_hits(train, test_q, lv, idx)
        analytic = question_only_ceiling(lv, "all", qcfg)
        report[lv] = {
            **summarise(hits["probe"]),
            "ceiling": round(analytic, 4),
            "ceiling_empirical": round(float(np.mean(ceiling_hits)), 4),
            "train_pairs": len(train.answers[lv]),
            **{name: summarise(h) for name, h in hits.items() if name != "probe"},
        }
        calibrated = calibration(conf, hits["probe"])
        report[lv]["ece"], report[lv]["reliability"] = calibrated["ece"], calibrated["bins"]
        rows = test_q.room[lv][idx].tolist()
        seen_of = None if test_q.seen_by is None else [bool(test_q.seen_by[lv][i] < test_q.never) for i in idx.tolist()]
        ago_of = [int(test_q.recency[lv][i]) for i in idx.tolist()] if test_q.recency is not None else None
        scored[lv] = {"hits": hits["probe"], "rooms": rows, "seen": seen_of, "recency": ago_of}
        for name, h in hits.items():
            pooled[name] += h
        if test_q.seen_by is not None:  # the questions about objects seen by the episode's end
            seen = [bool(test_q.seen_by[lv][i] < test_q.never) for i in idx.tolist()]
            report[lv]["seen"] = summarise([hit for hit, s in zip(hits["probe"], seen, strict=True) if s])
            pooled["seen"] += [hit for hit, s in zip(hits["probe"], seen, strict=True) if s]
            if test_q.recency is not None:  # the seen questions split by how long ago their objects were in view
                ago = [int(test_q.recency[lv][i]) for i in idx.tolist()]
                kept = [(hit, a) for hit, a, s in zip(hits["probe"], ago, seen, strict=True) if s]
                report[lv]["seen"]["by_recency"] = by_recency([h for h, _ in kept], [a for _, a in kept])
                pooled["recency_hits"] += [h for h, _ in kept]
                pooled["recency"] += [a for _, a in kept]
        pooled["ceiling_empirical"] += ceiling_hits
        weighted_ceiling += analytic * len(idx)
    n = len(pooled["probe"])
    report["overall"] = {
        **summarise(pooled["probe"]),
        "ceiling": round(weighted_ceiling / n, 4),
        "ceiling_empirical": round(float(np.mean(pooled["ceiling_empirical"])), 4),
        **{name: summarise(pooled[name]) for name in probes if name != "probe"},
    }
    if test_q.seen_by is not None:
        report["overall"]["seen"] = summarise(pooled["seen"])
        if test_q.recency is not None:
            report["overall"]["seen"]["by_recency"] = by_recency(pooled["recency_hits"], pooled["recency"])
    calibrated = calibration(confidence, pooled["probe"])
    report["overall"]["ece"], report["overall"]["reliability"] = calibrated["ece"], calibrated["bins"]
    if keep:
        report["_scored"] = scored
    return report


def _compositional(
    train: StateSet, test: StateSet, qcfg: QuestionConfig, pcfg: ProbeConfig, cfg: PosthocConfig
) -> dict[str, Any] | None:
    """A probe trained on the train split's ``shape`` pairs, scored on both splits' pairs of the test rooms."""
    rng = np.random.default_rng([cfg.seed, 2])
    train_q = build_questions(train.objects, qcfg, ("shape",), rng, "train", cfg.questions_per_room)
    if "shape" not in train_q.answers:
        return None
    probe, loss = train_probe(train, train_q, pcfg, cfg, zero=False, desc="compositional")
    out: dict[str, Any] = {}
    for split in ("train", "test"):
        q = build_questions(test.objects, qcfg, ("shape",), rng, split)
        if "shape" not in q.answers:
            out[split] = {**summarise([]), "ceiling": round(question_only_ceiling("shape", split, qcfg), 4)}
            continue
        idx = _eval_index(q, "shape", cfg.eval_per_level, cfg.seed)
        out[split] = {
            **summarise(score(probe, test, q, "shape", idx, zero=False)),
            "ceiling": round(question_only_ceiling("shape", split, qcfg), 4),
            "ceiling_empirical": round(float(np.mean(empirical_ceiling_hits(train_q, q, "shape", idx))), 4),
        }
    return {**out, "train_pairs": len(train_q.answers["shape"]), "final_loss": round(loss, 4)}


def state_statistics(h: Tensor, c: Tensor) -> dict[str, float]:
    """How much the states say about their episodes: magnitudes, and spread across episodes.

    ``h`` and ``c`` are ``[N, layers, hidden]``.  ``h_spread`` and ``c_spread`` are the standard
    deviation across episodes, averaged over units; ``h_saturated`` is the fraction of entries with
    ``|h| > 0.95`` (the LSTM's output near tanh's limits).  A state whose spread is tiny beside its
    magnitude is nearly the same in every room, and no probe can read the room out of it.
    """
    h, c = h.float(), c.float()
    return {
        "h_mean_abs": round(float(h.abs().mean()), 4),
        "h_spread": round(float(h.std(0).mean()), 4) if len(h) > 1 else 0.0,
        "h_saturated": round(float((h.abs() > 0.95).float().mean()), 4),
        "c_mean_abs": round(float(c.abs().mean()), 4),
        "c_spread": round(float(c.std(0).mean()), 4) if len(c) > 1 else 0.0,
    }


def probe_states(
    train: StateSet,
    test: StateSet,
    cfg: PosthocConfig | None = None,
    online: OnlineProbe | None = None,
    keep: bool = False,
) -> tuple[dict[str, Any], QAProbe]:
    """Train the post-hoc probe (and its controls) on ``train`` and score it on ``test``: (report, probe).

    ``keep`` leaves :func:`score_levels`' per-pair ``"_scored"`` in the report (for :func:`paired_readers`)."""
    cfg = cfg or PosthocConfig()
    start = time.perf_counter()
    qcfg = _check_pair(train, test)
    train_q = build_questions(
        train.objects, qcfg, cfg.levels, np.random.default_rng([cfg.seed, 0]), "all", cfg.questions_per_room
    )
    test_q = build_questions(
        test.objects,
        qcfg,
        cfg.levels,
        np.random.default_rng([cfg.seed, 1]),
        seen_step=test.seen_step(),
        since=test.since_in_view,
    )
    levels = [lv for lv in cfg.levels if lv in train_q.answers and lv in test_q.answers]
    if not levels:
        raise ValueError("no level has both training and test questions: collect more episodes")
    pcfg = _probe_config(train, qcfg, cfg)
    probe, loss = train_probe(train, train_q, pcfg, cfg, zero=False, desc="probe")
    probes: dict[str, tuple[QAProbe, bool]] = {"probe": (probe, False)}
    losses = {"probe": round(loss, 4)}
    if cfg.control:
        control, losses["control"] = train_probe(train, train_q, pcfg, cfg, zero=True, desc="control (zero state)")
        probes["control"] = (control, True)
    online_probe = _online(online, pcfg)
    if online_probe is not None:
        probes["online"] = (online_probe, False)
    report = score_levels(probes, train_q, test, test_q, levels, cfg, qcfg, keep=keep)
    result = {"overall": report.pop("overall"), **report}
    train_pairs = sum(len(a) for a in train_q.answers.values())
    result["passes"] = round(cfg.updates * cfg.batch_size / max(1, train_pairs), 3)  # times a pair is drawn, on average
    if cfg.compositional:
        result["compositional"] = _compositional(train, test, qcfg, pcfg, cfg)
    result |= {
        "mode": "many_questions" if cfg.questions_per_room == 0 else f"{cfg.questions_per_room}_per_room",
        "skipped_levels": [lv for lv in cfg.levels if lv not in levels],
        "train_episodes": len(train.objects),
        "test_episodes": len(test.objects),
        "agent": train.agent,
        "state_statistics": state_statistics(train.h, train.c),
        "config": asdict(cfg),
        "final_loss": {k: round(v, 4) for k, v in losses.items()},
        "seconds": round(time.perf_counter() - start, 1),
    }
    return result, probe


# ----------------------------------------------------------------------------- readers of the same episodes
PAIRED_SUBSETS = {"seen": 0, "5+": 5}
"""Paired comparisons per level: on every seen question, and on those whose objects were last in view 5 or more
frames before the state is read."""


def paired_readers(
    a: dict[str, dict[str, list]], b: dict[str, dict[str, list]], replicates: int = 2000, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """Per level (and ``overall``), reader A's accuracy minus reader B's on identical questions, with a 95% interval
    from a bootstrap over rooms (:func:`agents.probing.stats.paired_bootstrap`): ``{"seen": {...}, "5+": {...}}``.

    ``a`` and ``b`` are two readers' ``"_scored"`` (:func:`score_levels` with ``keep``) on the same episodes."""
    out: dict[str, dict[str, Any]] = {}
    pooled: dict[str, list[list]] = {name: [[], [], []] for name in PAIRED_SUBSETS}
    for lv in a:
        if lv not in b:
            continue
        x, y = a[lv], b[lv]
        if x["rooms"] != y["rooms"] or x["seen"] != y["seen"]:
            raise ValueError(f"{lv}: the two readers were not scored on the same questions of the same rooms")
        out[lv] = {}
        for name, least in PAIRED_SUBSETS.items():
            if x["seen"] is None or (least > 0 and x["recency"] is None):
                continue
            keep = [i for i, seen in enumerate(x["seen"]) if seen and (least == 0 or (x["recency"][i] >= least))]
            picked = [[x["hits"][i] for i in keep], [y["hits"][i] for i in keep], [x["rooms"][i] for i in keep]]
            out[lv][name] = paired_bootstrap(*picked, replicates=replicates, seed=seed)
            for k in range(3):
                pooled[name][k] += picked[k]
    out["overall"] = {
        name: paired_bootstrap(*lists, replicates=replicates, seed=seed) for name, lists in pooled.items() if lists[0]
    }
    return out


def probe_readers(
    train: dict[str, StateSet],
    test: dict[str, StateSet],
    cfg: PosthocConfig,
    online: OnlineProbe | None = None,
) -> tuple[dict[str, Any], dict[str, QAProbe]]:
    """One probe per reader, trained on the same batches of the same questions and scored on the same test pairs;
    ``({"readers": {name: report}, "paired": {"agent-NAME": ...}}, {name: probe})``.  ``online`` (the agent's
    online probe) is scored on the agent's own states only."""
    if "agent" not in train or set(train) != set(test):
        raise ValueError(f"probe_readers needs the agent and the same readers in train and test, got {sorted(train)}")
    reports, probes, scored = {}, {}, {}
    # The zero-state control and the compositional probe depend on the questions, not the states: the agent's say it
    other_cfg = replace(cfg, control=False, compositional=False)
    for name in train:
        reports[name], probes[name] = probe_states(
            train[name],
            test[name],
            cfg if name == "agent" else other_cfg,
            online if name == "agent" else None,
            keep=True,
        )
        scored[name] = reports[name].pop("_scored")
    paired = {
        f"agent-{name}": paired_readers(scored["agent"], scored[name], seed=cfg.seed)
        for name in train
        if name != "agent"
    }
    return {"readers": reports, "paired": paired}, probes


# ----------------------------------------------------------------------------- command line
def format_report(result: dict[str, Any]) -> str:
    """A human-readable table of :func:`probe_states`' report."""
    extra = [name for name in ("seen", "control", "online") if name in result["overall"]]
    head = f"{'level':<18} {'accuracy':>8}  {'95% CI':<15} {'n':>6} {'ceiling':>8} {'ceil(emp)':>9}"
    lines = [head + "".join(f" {name:>8}" for name in extra)]
    rows = [(lv, result[lv]) for lv in LEVELS if lv in result] + [("overall", result["overall"])]
    comp = result.get("compositional") or {}
    rows += [(f"compositional/{split}", comp[split]) for split in ("train", "test") if split in comp]
    for name, r in rows:
        acc = "-" if r["accuracy"] is None else f"{r['accuracy']:.3f}"
        lo, hi = r["ci95"]
        line = f"{name:<18} {acc:>8}  [{lo:.3f}, {hi:.3f}] {r['n']:>6} {r['ceiling']:>8.3f}"
        line += f" {r['ceiling_empirical']:>9.3f}" if "ceiling_empirical" in r else f" {'-':>9}"
        for key in extra:
            line += f" {r[key]['accuracy']:>8.3f}" if key in r and r[key]["accuracy"] is not None else f" {'-':>8}"
        lines.append(line)
    lines.append(
        f"{result['mode']}, {result['train_episodes']} train / {result['test_episodes']} test episodes, "
        f"{result['seconds']} s"
    )
    if "state_statistics" in result:
        lines.append("training states: " + ", ".join(f"{k} {v}" for k, v in result["state_statistics"].items()))
    return "\n".join(lines)


def _control(text: str) -> bool:
    if text not in ("zero", "none"):
        raise argparse.ArgumentTypeError(f"expected zero or none, got {text!r}")
    return text == "zero"


def _train_arguments() -> argparse.ArgumentParser:
    """The flags shared by ``train`` and ``run``: a flag per :class:`PosthocConfig` field, and the output's."""
    p = argparse.ArgumentParser(add_help=False)
    control = {"action": "store", "type": _control, "metavar": "{zero,none}"}
    control["help"] = "zero: also train the zero-state control; none: do not (default: zero)"
    config_arguments(
        p,
        PosthocConfig,
        flags={"learning_rate": "--lr", "seed": "--probe-seed"},
        options={"control": control},
        title="probe training",
    )
    g = p.add_argument_group("output")
    g.add_argument("--out", default=None, help="folder to save the trained probe in")
    g.add_argument("--json", action="store_true", help="print one JSON object (default: a table)")
    g.add_argument("--threads", type=int, default=1, help="torch threads")
    return p


def parse_shapes(text: str) -> tuple[str, ...] | None:
    """``--shapes``: "own" (the checkpoint's rooms), an env preset's name (its shapes) or comma-separated shapes."""
    text = text.strip()
    if text in ("", "own"):
        return None
    if text in ENV_PRESETS:
        return ENV_PRESETS[text].shape_kinds
    shapes = tuple(s.strip() for s in text.split(",") if s.strip())
    try:
        return EnvConfig(shapes=shapes).shapes
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{e} (or name an env preset: {sorted(ENV_PRESETS)})") from None


_SHAPES_HELP = "rooms' shapes: own (the checkpoint's), an env preset (cpu10) or comma-separated shape names"


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The ``python -m agents.probe`` command line (subcommands collect, train, run, calibrate)."""
    parser = argparse.ArgumentParser(prog="python -m agents.probe", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="play episodes and write their final agent states")
    c.add_argument("--checkpoint", required=True, help="checkpoint folder, run folder or exported folder")
    c.add_argument("--episodes", type=int, required=True, help="episodes (rooms) to play")
    c.add_argument("--seed", type=int, default=0, help="room and action seed (use another for the test file)")
    c.add_argument("--out", required=True, help="state file to write (.safetensors)")
    c.add_argument("--batch-size", type=int, default=32, help="rooms stepped in lock-step")
    c.add_argument("--greedy", action="store_true", help="arg-max actions instead of the sampled policy")
    c.add_argument("--shapes", type=parse_shapes, default=None, help=_SHAPES_HELP)
    c.add_argument("--reader", default=None, help=_READER_HELP)
    c.add_argument("--threads", type=int, default=1, help="torch threads")
    shared = _train_arguments()
    t = sub.add_parser("train", parents=[shared], help="train and score a probe on two state files")
    t.add_argument("--train", required=True, help="state file of the training rooms")
    t.add_argument("--test", required=True, help="state file of the test rooms")
    t.add_argument("--online-probe", default=None, help="checkpoint whose online probe to score beside")
    r = sub.add_parser("run", parents=[shared], help="collect train and test states, then train (one go)")
    r.add_argument("--checkpoint", required=True, help="checkpoint folder, run folder or exported folder")
    r.add_argument(
        "--train-episodes",
        type=int,
        default=None,
        help=f"training rooms (default: 2000; with --stream {STREAM_ROOMS:,})",
    )
    r.add_argument("--test-episodes", type=int, default=500, help="test rooms")
    r.add_argument("--seed", type=int, default=0, help="room and action seed")
    r.add_argument("--rollout-batch", type=int, default=32, help="rooms stepped in lock-step")
    r.add_argument("--greedy", action="store_true", help="arg-max actions instead of the sampled policy")
    r.add_argument("--shapes", type=parse_shapes, default=None, help=_SHAPES_HELP)
    r.add_argument("--reader", default=None, help=_READER_HELP)
    r.add_argument("--keep", default=None, help="folder to keep the state files in (default: temporary)")
    r.add_argument(
        "--readers",
        type=_reader_list,
        default=(),
        help="comma-separated networks that read the same episodes besides the agent, each probed on the same "
        "batches and compared with it pair by pair: 'untrained' (the agent's architecture at its run's initial "
        "weights) or checkpoints",
    )
    r.add_argument(
        "--stream",
        action="store_true",
        help=f"train the probes on a pool of fresh rooms large enough that each question is drawn about once "
        f"(--train-episodes defaults to {STREAM_ROOMS:,}; the report's 'passes' says how often): a probe that "
        "cannot memorise its rooms",
    )
    k = sub.add_parser("calibrate", help="fit the temperature of a checkpoint's probes on held-out rooms")
    calibrate_arguments(k)
    args = parser.parse_args(argv)
    if args.command == "run":
        if args.train_episodes is None:
            args.train_episodes = STREAM_ROOMS if args.stream else 2000
        if args.readers and args.reader:
            parser.error("give --reader (one network instead of the agent) or --readers (networks beside it)")
    return args


STREAM_ROOMS = 20_000
"""Training rooms of ``run --stream``: 6,000 updates of 128 pairs draw each pair of 20,000 rooms about once."""


def _reader_list(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    if not names:
        raise argparse.ArgumentTypeError("name at least one reader: untrained or a checkpoint folder")
    if len({reader_name(n) for n in names}) != len(names) or "agent" in names:
        raise argparse.ArgumentTypeError(f"readers need distinct names (and none called 'agent'), got {list(names)}")
    return names


_READER_HELP = (
    "checkpoint whose network's states are recorded as it consumes the episodes --checkpoint's agent plays "
    "(e.g. an untrained network on a trained agent's episodes); default: the agent's own states"
)


def _train_and_report(args: argparse.Namespace, train: Path, test: Path, online: OnlineProbe | None) -> None:
    cfg = replace_arguments(PosthocConfig(), args)
    result, probe = probe_states(read_states(train), read_states(test), cfg, online)
    result |= {"train_file": str(train), "test_file": str(test)}
    if args.out:
        result["saved_to"] = str(save_probe(args.out, probe, result))
    print(json.dumps(result, indent=2) if args.json else format_report(result))


def _run(args: argparse.Namespace) -> None:
    if args.readers:
        _run_readers(args)
        return
    with tempfile.TemporaryDirectory(prefix="posthoc-") as tmp:
        folder = Path(args.keep or tmp)
        train, test = folder / "states_train.safetensors", folder / "states_test.safetensors"
        for path, episodes, block in ((train, args.train_episodes, 0), (test, args.test_episodes, 1)):
            collect(
                args.checkpoint,
                episodes,
                args.seed,
                path,
                args.rollout_batch,
                args.greedy,
                POSTHOC_BLOCK + block,
                args.shapes,
                args.reader,
            )
        # the checkpoint's online probe read its own agent's states, not the reader's
        _train_and_report(args, train, test, None if args.reader else online_probe_of(args.checkpoint))


def _run_readers(args: argparse.Namespace) -> None:
    """``run --readers``: one collection, a state file per network, one probe each, paired differences."""
    start = time.perf_counter()
    cfg = replace_arguments(PosthocConfig(), args)
    with tempfile.TemporaryDirectory(prefix="posthoc-") as tmp:
        folder = Path(args.keep or tmp)
        files: dict[str, dict[str, Path]] = {}
        for split, episodes, block in (("train", args.train_episodes, 0), ("test", args.test_episodes, 1)):
            outs = {"agent": folder / f"states_{split}.safetensors"}
            outs |= {spec: folder / f"states_{split}_{reader_name(spec)}.safetensors" for spec in args.readers}
            files[split] = collect_readers(
                args.checkpoint, episodes, args.seed, outs, args.rollout_batch, args.greedy,
                POSTHOC_BLOCK + block, args.shapes,
            )  # fmt: skip
        collected = time.perf_counter() - start
        train = {reader_name(k): read_states(v) for k, v in files["train"].items()}
        test = {reader_name(k): read_states(v) for k, v in files["test"].items()}
        result, probes = probe_readers(train, test, cfg, online_probe_of(args.checkpoint))
    agent_report = result["readers"]["agent"]
    result["probe_data"] = {
        "variant": "pool" if args.stream else "rooms",
        "train_rooms": args.train_episodes,
        "test_rooms": args.test_episodes,
        "passes": agent_report["passes"],
        "collect_seconds": round(collected, 1),
        "seconds": round(time.perf_counter() - start, 1),
    }
    if args.out:
        result["saved_to"] = str(save_probe(args.out, probes["agent"], agent_report))
    print(json.dumps(result, indent=2) if args.json else format_readers(result))


def format_readers(result: dict[str, Any]) -> str:
    """``run --readers`` as text: each reader's table, then the paired differences on seen and 5+ questions."""
    parts = []
    for name, report in result["readers"].items():
        parts += [f"== {name}", format_report(report), ""]
    for pair, levels in result["paired"].items():
        parts.append(f"== {pair}: accuracy difference [95% interval, bootstrap over rooms]")
        for lv, subsets in levels.items():
            cells = []
            for subset, d in subsets.items():
                if d["diff"] is None:
                    continue
                lo, hi = d["ci95"]
                cells.append(f"{subset} {100 * d['diff']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] (n {d['n']})")
            parts.append(f"{lv:<18} " + "   ".join(cells))
        parts.append("")
    data = result.get("probe_data", {})
    if data:
        parts.append(
            f"{data['train_rooms']:,} training rooms ({data['variant']}), each pair drawn {data['passes']} times on "
            f"average; {data['seconds']:.0f} s ({data['collect_seconds']:.0f} s collecting)"
        )
    return "\n".join(parts)


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line and run the subcommand; bad inputs exit with their message."""
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        if args.command == "collect":
            path = collect(
                args.checkpoint,
                args.episodes,
                args.seed,
                args.out,
                args.batch_size,
                args.greedy,
                shapes=args.shapes,
                reader=args.reader,
            )
            print(f"wrote {args.episodes} episodes' states to {path}", file=sys.stderr)
        elif args.command == "train":
            online = online_probe_of(args.online_probe) if args.online_probe else None
            _train_and_report(args, Path(args.train), Path(args.test), online)
        elif args.command == "calibrate":
            run_calibration(args)
        else:
            _run(args)
    except ValueError as e:  # CheckpointError, StatesFileError and bad settings: the message says what to fix
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    main()

"""What the agent's architecture can learn to answer when the QA loss trains all of it.

Every agent read through the probe in the ``cpu`` rooms, the No-SG oracle included, answered at the
question-only ceiling.  The probe passes its oracle check (:mod:`lab.diagnostics.probe_validation`), so the
open question is upstream of it: can the agent's own network -- the frame encoder and the 2-layer
LSTM core, fed frames, previous action and previous reward -- hold the room's facts at the end of an
episode at all, at these frame sizes and budgets?  This tool answers it with RL taken out:

1. ``collect``: a scripted explorer (:class:`env.explorer.RandomWalkExplorer`, the issue's suggested
   way to tune losses before paying for RL) plays held-out-seeded rooms of a preset; every frame it
   sees is kept (100 frames of 48x36 per ``cpu`` episode, about 0.5 MB).
2. ``train``: the agent network (:func:`agents.training.learner.make_agent`, the ``cpu`` training preset's
   :class:`agents.nets.NetConfig`; or a trained agent's weights with ``--init``) and a QA probe
   *without* stop-gradient are trained together, end to end, by the QA loss alone: each update unrolls
   the core over ``rooms_per_update`` whole episodes and asks up to ``pairs_per_level`` balanced
   questions of each level about those rooms (:func:`agents.probing.posthoc.build_questions`) at the final
   state.  This is the No-SG oracle with the RL loss removed and every update spent on questions.
3. ``score``: on held-out rooms, per level, with the post-hoc probe's report
   (:func:`agents.probing.posthoc.score_levels`: accuracy, Wilson interval, analytic and empirical
   question-only ceilings).  ``--blind`` trains the same way on all-black frames: the question-only
   agent under the same budget.  ``--memory mean`` replaces the LSTM core by the episode's frame
   embeddings averaged and mapped to the probe's state: no recurrence, so it tells whether the frames'
   facts can be learnt at all from whether the core fails to carry them to the episode's end.

``--dense`` asks each question at a step after its objects were seen (``--asks-per-question`` steps of one
unroll); ``--encoder-pretrain-updates`` first teaches the encoder the most visible object's colour and shape
(:mod:`lab.diagnostics.encoder_pretrain`, privileged labels), and ``--freeze-encoder`` keeps it fixed after.

``--objective simcore`` asks the other question, the issue's "tune the auxiliary losses before paying
for RL": the SimCore loss alone (the ``cpu`` preset's simulation network, ConvDRAW and GECO, with
``--kappa`` / ``--overshoot`` / ``--lambda-max`` to vary them) trains the network on the same
episodes, and the probe reads its final state *detached* (stop-gradient, as in the RL agents): what the
predictive loss by itself makes the state hold.  The report adds :mod:`lab.diagnostics.prediction`'s check of
the trained head (does its prior predict from the state?).

Every level's ``"seen"`` score carries ``"by_recency"`` (:mod:`agents.probing.recency`): the seen questions split by
the steps since their objects were last in view at the final frame.  For SimCore, ``--overshoot``, ``--lambda-max``
/ ``--lambda-init``, ``--target-downsample`` / ``--latent-downsample``, ``--spatial-condition``,
``--head-learning-rate`` (the head's own Adam group, clipped apart), ``--freeze-core`` and the privileged
``--oracle-condition`` vary the head; ``--probe-after`` trains the network by SimCore first (``--simcore-updates``)
and then the probe on its fixed states, on the frozen control's batches; ``--episode-cache DIR`` keeps the
explorer's episodes between runs (docs/results/simcore_memory).

If the network learns the facts here, the RL agents' failure is one of pressure and budget (the RL
loss does not ask for them, and 1,875 updates at the agent's Adam 1e-4 are few); if it cannot, the
bottleneck is the architecture or the frames.

    python -m lab.diagnostics.supervised --room cpu10 --train-episodes 4000 --test-episodes 500 --updates 2000 \\
        --out runs/supervised_cpu10 --json

Writes ``metrics.jsonl`` (loss and held-out accuracy along training), ``curve.png``, ``result.json``,
and the trained ``model.safetensors`` / ``probe.safetensors`` under ``--out``.  A run longer than a
session checkpoints itself to ``--out``/``resume.safetensors`` every few minutes (network, probe, Adam,
the batch RNG, the curve so far; one atomically replaced file, no pickle) and ``--resume`` continues it
exactly where it stopped, the episodes being re-collected from their seeds; ``--resume --updates N``
with a larger ``N`` extends a finished run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.torch
import torch
from torch import Tensor, nn
from tqdm import tqdm

from agents.auxiliary import CpcAuxLoss, SimCoreAuxLoss
from agents.checkpoint import atomic_write, read_optimizer_state, read_tagged_safetensors, tensor_dict
from agents.config import PRESETS as TRAIN_PRESETS
from agents.loading import load_agent
from agents.nets import CoreOutput, LSTMAgent, freeze_encoder, make_agent
from agents.predictive.simulation import SimulationOutput, gather_time
from agents.probe import ProbeConfig, QABatch, QAProbe, train_qa
from agents.probing.evaluate import eval_seeds
from agents.probing.posthoc import PosthocConfig, QuestionSet, StateSet, build_questions, score, score_levels
from env.cli import config_arguments, replace_arguments
from env.config import PRESETS as ENV_PRESETS
from env.config import EnvConfig
from env.questions import LEVELS, QuestionConfig
from env.questions.seen import SEEN_PIXELS
from env.questions.vocab import vocabulary
from lab.diagnostics.colour_content import ColourContentLoss
from lab.diagnostics.encoder_pretrain import pretrain_encoder
from lab.diagnostics.episodes import Episodes, cached_episodes, time_major
from lab.diagnostics.frame_prediction import SOURCES, FramePredictionConfig, FramePredictionLoss

MEMORIES = ("lstm", "mean")
Head = SimCoreAuxLoss | CpcAuxLoss | ColourContentLoss | FramePredictionLoss  # what a predictive objective trains
OBJECTIVES = ("qa", "simcore", "cpca", "colour", "frames", "frozen")
PREDICTIVE = ("simcore", "cpca", "colour", "frames")  # objectives whose head simulates from the core's states
RESUME_FILE = "resume.safetensors"
RESUME_FORMAT = "agents.diagnostics.supervised/resume-v1"  # the tag files had before the move to lab/
SUPERVISED_BLOCK = 300  # seed blocks of this tool's rooms (train: 300, test: 301), apart from evaluate and posthoc


@dataclass(frozen=True)
class SupervisedConfig:
    """One end-to-end supervised QA run."""

    env_preset: str = "cpu10"
    """Room preset (:data:`env.config.PRESETS`); ignored with ``init``, whose checkpoint fixes the room."""
    train_episodes: int = 4000
    """Scripted-explorer episodes to train on."""
    test_episodes: int = 500
    """Held-out episodes (other seeds) to score on."""
    updates: int = 2000
    """Adam updates."""
    rooms_per_update: int = 16
    """Whole episodes unrolled per update."""
    pairs_per_level: int = 32
    """Most questions per level per update, drawn from the update's rooms."""
    learning_rate: float = 1e-3
    """Adam's learning rate of the probe (and of the network, unless ``agent_learning_rate`` is set)."""
    agent_learning_rate: float | None = None
    """Adam's rate for the agent network alone (None: ``learning_rate``).  At 1e-3 on the agent, the core's input
    weights (527 unit-scale inputs) push its gates the same way: within ~25 updates its cell grows from 0.8 to ~9,
    the final state stops differing between rooms and the probe answers one constant per level; 1e-4 keeps it
    at ~1.3 while the probe learns at ``learning_rate``."""
    decoding_steps: int = 3
    """The probe decoder's unroll (3: the setting that passes the oracle check)."""
    blind: bool = False
    """Replace every frame with black: the question-only agent trained the same way."""
    memory: str = "lstm"
    """What holds the episode: ``lstm``, the agent's core; ``mean``, the frame embeddings averaged over the
    episode and mapped to the probe's initial state (no recurrence: tells perception from integration)."""
    init: str | None = None
    """A checkpoint whose agent network starts the run (else: random weights of the ``cpu`` training preset)."""
    objective: str = "qa"
    """What trains the network: ``qa``, the probe's loss (no stop-gradient); ``simcore``, the SimCore loss
    alone, the probe reading the detached state; ``cpca``, the CPC|A loss alone (the ``head_preset``'s simulation
    network and discriminator), the same way; ``colour``, the same simulation network predicting the colour histogram
    of the frames it reaches (:mod:`lab.diagnostics.colour_content`, not in the paper: a predictive loss that does
    not place anything); ``frames``, a deterministic decoder drawing whole frames from the embedding or the
    simulation state (:mod:`lab.diagnostics.frame_prediction`, not in the paper: pixel pressure with no posterior);
    ``frozen``, nothing (the control: the probe on the state of the network at its initial weights, detached)."""
    kappa: float | None = None
    """``simcore``: GECO's reconstruction target (None: the ``cpu`` preset's)."""
    overshoot: int | None = None
    """``simcore`` or ``cpca``: the longest simulation K (None: the ``head_preset``'s)."""
    lambda_max: float | None = None
    """``simcore``: GECO's largest multiplier (None: the ``cpu`` preset's)."""
    lambda_init: float | None = None
    """``simcore``: GECO's initial multiplier (None: the ``cpu`` preset's 1).  With ``lambda_max`` equal to it and a
    ``kappa`` out of reach, the multiplier stays there: a fixed-scale VAE of that ``lambda = 1 / (2 sigma^2)``."""
    target_downsample: int | None = None
    """``simcore``: average-pooling factor from the frames to the modelled resolution (None: the ``cpu`` preset's 2,
    48x36 frames modelled at 24x18; 1: at full resolution)."""
    latent_downsample: int | None = None
    """``simcore``: factor from the modelled resolution to the ConvDRAW's latent grid (None: the ``cpu`` preset's 3)."""
    oracle_condition: bool | None = None
    """``simcore``, a diagnostic with privileged input: condition the ConvDRAW on the target frame's object map
    (:attr:`~agents.predictive.simcore.SimCoreConfig.oracle_condition`; the training rooms are collected with
    their object maps).  None: off."""
    object_weight: float | None = None
    """``simcore``, a diagnostic with privileged input: the ConvDRAW's squared error on target pixels that show an
    object (from the segmentation) counts ``1 + object_weight`` times a room pixel's
    (:class:`~agents.predictive.simcore.SimCore`'s ``pixel_weight``; GECO's error keeps its scale).  Objects are
    ~4% of the modelled values and their error is what the unweighted loss ignores (issue 31, point 3).  None: 0,
    the paper's likelihood.  The training rooms are collected with their object maps."""
    remembered_weight: float | None = None
    """``simcore``, privileged like ``object_weight`` and added to it: the weight on pixels of objects that the
    simulation has to *remember*: out of view at its start t (< ``SEEN_PIXELS`` visible pixels in frame t) but in
    view in some frame before t.  A loss that pays for memory in so many pixels (:func:`memory_weights`).  None: 0."""
    frame_source: str | None = None
    """``frames`` (a deterministic decoder, :mod:`lab.diagnostics.frame_prediction`; not in the paper): what it
    draws the frames from, ``simulation`` (``s_t^k`` predicts ``x_{t+k}``, the default) or ``embedding`` (``z_t``
    reconstructs ``x_t``).  Its error weighs coloured pixels by ``chroma_weight`` (None: 10)."""
    edge_weight: float | None = None
    """``frames``: pixels on a silhouette's edge (the chroma mask's dilation minus its erosion) count this much more
    (:attr:`~lab.diagnostics.frame_prediction.FramePredictionConfig.edge_weight`; None: 0)."""
    chroma_weight: float | None = None
    """``simcore`` or ``frames``, unprivileged (from the target frame's pixels alone): coloured pixels count ``1 +
    chroma_weight`` times a grey one's (:attr:`~agents.predictive.simcore.SimCoreConfig.chroma_weight`; None: the
    ``head_preset``'s): ``object_weight`` without the segmentation, blind to white objects."""
    spatial_condition: bool | None = None
    """``simcore``: condition every latent-grid cell on the state by a map of its own
    (:attr:`~agents.predictive.simcore.SimCoreConfig.spatial_condition`; None: the ``cpu`` preset's, off)."""
    head_learning_rate: float | None = None
    """``simcore``: Adam's rate for the SimCore head (simulation network and ConvDRAW) in a parameter group of its
    own, its gradient clipped apart from the network's and the probe's (None: today's, the head in the probe's
    group at ``learning_rate``, under the clip shared by all the parameters)."""
    probe_after: bool = False
    """``simcore``, ``cpca`` or ``frozen``: train the network first (``simcore`` / ``cpca``: ``simcore_updates`` updates
    of the head's loss alone, its own Adam, rooms drawn by a generator of their own), then the probe for ``updates``
    updates on the final network's detached states, computed once for every training room, its batches those the frozen
    control draws.  The probe then reads one fixed network, as the post-hoc probe does, and its budget is the same
    whatever the network's training cost (a SimCore update costs ~6 probe updates).  False: the probe learns beside the
    network, reading its state as it changes (the issue 31 figures)."""
    simcore_updates: int | None = None
    """``probe_after``: the predictive head's (SimCore's or CPC|A's) updates before the probe's (None: ``updates``)."""
    freeze_core: bool = False
    """``simcore``: keep the core LSTM at its initial weights, so that SimCore's gradient trains the encoder (through
    the core) and the head only.  400 SimCore updates lower the core's mean forget gate (layer 0: 0.72 to 0.64)
    and the state's memory with it; a frozen core keeps the random network's memory."""
    eval_every: int = 250
    """Updates between held-out checks of the learning curve (on ``curve_rooms`` test rooms)."""
    curve_rooms: int = 200
    """Test rooms scored at each check of the learning curve."""
    eval_per_level: int = 2000
    """Most test pairs scored per level in the final report."""
    seed: int = 0
    """Seed of the rooms, the explorer, the batches and the initialisation."""
    train_preset: str = "cpu"
    """Training preset whose ``NetConfig`` builds the network (``cpu_distinct``: the checked network with the
    pooled conv head); ignored with ``init``."""
    dense: bool = False
    """Ask each training question at a random step at or after the one by which every object it ranges over was
    seen (env.questions.seen), instead of at the episode's end; questions about objects never seen are not asked."""
    asks_per_question: int = 1
    """``dense``: each question is asked at this many steps, each drawn on its own at or after its seen step.  The
    unroll is paid once, so 8 asks cost ~10% more per update than 1, and the answers reach more of the frames
    that showed the object."""
    encoder_pretrain_updates: int = 0
    """Before the QA training, Adam updates (batch 128, lr 1e-3) that train the encoder alone to name the colour and
    shape of the most visible object in the training episodes' frames (:mod:`lab.diagnostics.encoder_pretrain`;
    labels from the segmentation render, privileged); 0: none, the pure end-to-end run.  The QA loss alone does
    not teach the encoder shape in a CPU-hour (about 27 shape answers an update against 800 unrolled frames)."""
    encoder_pretrain_joint: bool = False
    """``encoder_pretrain_updates``: also a head on the (colour, shape) pair, so that the embedding holds the
    conjunction.  The QA network trained on a colour/shape-separate encoder remembers which colours and shapes a
    room held but not which went together: 95% of its wrong colour answers name another object's colour in the
    room (docs/notes/2026-12-16-supervised-binding.md)."""
    freeze_encoder: bool = False
    """Keep the encoder and its embedding LayerNorm fixed while the QA loss trains the core and the probe (with
    ``encoder_pretrain_updates``: what the core can hold of what the pretrained encoder sees); with a predictive
    objective (and ``probe_after``), while that loss trains the core and its head: does the loss teach the core to
    remember what a perceiving encoder sees, beyond the same core at its initial weights (``objective frozen``
    with the same pretraining)?"""
    head_preset: str = "cpu"
    """``simcore``: the training preset whose SimCore, simulation and auxiliary settings build the head before the
    overrides above (``kappa``, ``overshoot``, ...).  ``cpu`` (the default, what every run in
    docs/results/simcore_memory used): GECO uncapped unless ``lambda_max`` says, the loss normalised per value
    (cost 1); ``cpu_distinct``: capped at 10, nats per frame.  Independent of ``train_preset``, which builds the
    network."""
    core_forget_bias: float | None = None
    """The core LSTM's forget-gate bias at initialisation (None: the training preset's ``NetConfig``, 1.0).  At 1
    the cell keeps sigmoid(1) = 0.73 of itself a step, 0.002 after 20 steps; ignored with ``init``."""

    def __post_init__(self) -> None:
        for name in ("train_preset", "head_preset"):
            if getattr(self, name) not in TRAIN_PRESETS:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; choose one of {sorted(TRAIN_PRESETS)}")
        if self.dense and (self.memory != "lstm" or self.objective != "qa"):
            raise ValueError("dense questions read the core's state at every step: use memory lstm, objective qa")
        if self.asks_per_question < 1 or (self.asks_per_question > 1 and not self.dense):
            raise ValueError(f"asks_per_question must be >= 1, and > 1 only with dense, got {self.asks_per_question}")
        if self.encoder_pretrain_updates < 0:
            raise ValueError(f"encoder_pretrain_updates must be >= 0, got {self.encoder_pretrain_updates}")
        if self.encoder_pretrain_joint and not self.encoder_pretrain_updates:
            raise ValueError("encoder_pretrain_joint needs encoder_pretrain_updates > 0")
        if self.freeze_encoder and self.objective == "frozen":
            raise ValueError("freeze_encoder does not apply to objective frozen, which keeps every weight already")
        if self.freeze_encoder and self.objective in PREDICTIVE and not self.probe_after:
            raise ValueError("freeze_encoder with a predictive objective needs probe_after (the core trains first)")
        counts = ("train_episodes", "test_episodes", "updates", "rooms_per_update", "pairs_per_level")
        for name in (*counts, "decoding_steps", "eval_every", "curve_rooms", "eval_per_level"):
            if getattr(self, name) < 1:
                raise ValueError(f"SupervisedConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.rooms_per_update > self.train_episodes:
            raise ValueError(
                f"rooms_per_update ({self.rooms_per_update}) exceeds train_episodes ({self.train_episodes})"
            )
        if not self.learning_rate > 0:
            raise ValueError(f"SupervisedConfig.learning_rate must be > 0, got {self.learning_rate}")
        if self.agent_learning_rate is not None and not self.agent_learning_rate > 0:
            raise ValueError(f"SupervisedConfig.agent_learning_rate must be > 0, got {self.agent_learning_rate}")
        if self.memory not in MEMORIES:
            raise ValueError(f"SupervisedConfig.memory must be one of {MEMORIES}, got {self.memory!r}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"SupervisedConfig.objective must be one of {OBJECTIVES}, got {self.objective!r}")
        if self.objective in PREDICTIVE and (self.memory != "lstm" or self.blind):
            raise ValueError(
                f"objective {self.objective} predicts from the LSTM core's states: use memory lstm, not blind"
            )
        simcore_only = {
            "kappa": self.kappa,
            "lambda_max": self.lambda_max,
            "lambda_init": self.lambda_init,
            "target_downsample": self.target_downsample,
            "latent_downsample": self.latent_downsample,
            "spatial_condition": self.spatial_condition,
            "oracle_condition": self.oracle_condition,
            "head_learning_rate": self.head_learning_rate,
            "object_weight": self.object_weight,
            "remembered_weight": self.remembered_weight,
        }
        if self.objective != "simcore" and any(v is not None for v in simcore_only.values()):
            raise ValueError(f"{[k for k, v in simcore_only.items() if v is not None]} only apply to objective simcore")
        if self.chroma_weight is not None and self.objective not in ("simcore", "frames"):
            raise ValueError("chroma_weight only applies to objective simcore or frames")
        if self.edge_weight is not None and self.objective != "frames":
            raise ValueError("edge_weight only applies to objective frames")
        if self.frame_source is not None and (self.objective != "frames" or self.frame_source not in SOURCES):
            raise ValueError(f"frame_source applies to objective frames, one of {SOURCES}; got {self.frame_source!r}")
        for name in ("object_weight", "remembered_weight", "chroma_weight", "edge_weight"):
            value = getattr(self, name)
            if value is not None and not (value >= 0 and np.isfinite(value)):
                raise ValueError(f"{name} must be a finite number >= 0 (1 + it weighs those pixels), got {value}")
        if self.overshoot is not None and self.objective not in PREDICTIVE:
            raise ValueError("overshoot only applies to objective simcore, cpca, colour or frames")
        if self.probe_after and (self.objective not in (*PREDICTIVE, "frozen") or self.dense):
            raise ValueError(
                "probe_after applies to objectives simcore, cpca, colour, frames, frozen, without dense questions"
            )
        if self.simcore_updates is not None and (not self.probe_after or self.objective not in PREDICTIVE):
            raise ValueError("simcore_updates needs probe_after and objective simcore, cpca, colour or frames")
        if self.simcore_updates is not None and self.simcore_updates < 0:
            raise ValueError(f"simcore_updates must be >= 0, got {self.simcore_updates}")
        if self.freeze_core and self.objective not in PREDICTIVE:
            raise ValueError("freeze_core applies to objective simcore, cpca, colour or frames")
        if self.init is None and self.env_preset not in ENV_PRESETS:
            raise ValueError(f"unknown env preset {self.env_preset!r}; choose one of {sorted(ENV_PRESETS)}")


# ----------------------------------------------------------------------------- model
class EpisodeReader(nn.Module):
    """The agent network that reads an episode, and for ``memory="mean"`` the map from its averaged frame
    embeddings to an LSTM-shaped state (``tanh`` of one linear layer)."""

    def __init__(self, agent: LSTMAgent, memory: str = "lstm") -> None:
        super().__init__()
        self.agent = agent
        self.memory = memory
        layers, hidden = agent.core.num_layers, agent.core.hidden_size
        self.pool = nn.Linear(agent.cfg.embedding_size, 2 * layers * hidden) if memory == "mean" else None
        self.embedded = False
        """Whether the episodes it reads hold frame embeddings (:func:`embed_episodes`) instead of frames."""

    def encode(self, frames: Tensor) -> Tensor:
        """Frames ``[T, B, H, W, 3]`` (or, once :attr:`embedded`, their embeddings ``[T, B, E]``) -> ``[T, B, E]``."""
        return frames if self.embedded else self.agent.encode(frames)

    def unroll(self, frames: Tensor, prev_action: Tensor, prev_reward: Tensor, notdone: Tensor) -> CoreOutput:
        """The core over whole episodes from a zero state, every step's state kept (as :meth:`LSTMAgent.forward`,
        without the policy and value heads, which no QA loss reads)."""
        agent = self.agent
        inputs = agent.core_inputs(self.encode(frames), prev_action, prev_reward, notdone)
        return agent.core(inputs, notdone, agent.initial_state(frames.shape[1]))


@torch.no_grad()
def embed_episodes(model: EpisodeReader, episodes: Episodes, chunk: int = 50) -> Episodes:
    """``episodes`` with each frame replaced by its embedding under the model's (frozen) encoder, float32
    ``[N, T, E]``; the reader is marked :attr:`~EpisodeReader.embedded`.  A frozen encoder gives the same embedding
    at every update, so it is computed once: the update then costs the core and the probe alone (~0.8 s against
    ~1.45 s an update, one thread, ``cpu_distinct``)."""
    was_training = model.training
    model.eval()
    out = []
    for start in range(0, len(episodes.objects), chunk):
        frames = torch.from_numpy(episodes.frames[start : start + chunk]).transpose(0, 1)
        out.append(model.agent.encode(frames).transpose(0, 1).contiguous().numpy())
    model.train(was_training)
    model.embedded = True
    return replace(episodes, frames=np.concatenate(out) if out else np.zeros((0,), np.float32))


def build_model(cfg: SupervisedConfig) -> tuple[EpisodeReader, EnvConfig]:
    """The network to train and the room it reads: a checkpoint's agent (``init``) or a fresh ``cpu``-preset one."""
    torch.manual_seed(cfg.seed)
    if cfg.init is not None:
        policy = load_agent(cfg.init)
        agent, env_cfg = policy.model, policy.env_cfg
    else:
        env_cfg = ENV_PRESETS[cfg.env_preset]
        net = TRAIN_PRESETS[cfg.train_preset].net
        if cfg.core_forget_bias is not None:
            net = replace(net, core_forget_bias=cfg.core_forget_bias)
        agent = make_agent("lstm", net, env_cfg.height, env_cfg.width)
    return EpisodeReader(agent, cfg.memory).train(), env_cfg


def config_of(result: Mapping[str, Any]) -> SupervisedConfig:
    """The config a finished run's ``result.json`` (``result``) recorded; fields a later version dropped are
    ignored, fields it added take their defaults."""
    known = {f.name for f in fields(SupervisedConfig)}
    return SupervisedConfig(**{k: v for k, v in result["config"].items() if k in known})


def load_network(folder: str | Path) -> tuple[SupervisedConfig, EpisodeReader, EnvConfig]:
    """A finished run's trained network (``folder``: its ``--out``, with ``result.json`` and
    ``model.safetensors``), its config and room, in eval mode.  A clear error names what the folder lacks."""
    folder = Path(folder)
    missing = [name for name in ("result.json", "model.safetensors") if not (folder / name).is_file()]
    if missing:
        raise ValueError(f"{folder} is not a finished lab.diagnostics.supervised run: no {' or '.join(missing)}")
    cfg = config_of(json.loads((folder / "result.json").read_text()))
    model, env_cfg = build_model(cfg)
    model.load_state_dict(safetensors.torch.load_file(folder / "model.safetensors"))
    return cfg, model.eval(), env_cfg


def build_probe(model: EpisodeReader, qcfg: QuestionConfig, cfg: SupervisedConfig) -> QAProbe:
    """A QA probe sized to the model's core, with gradients into the agent (no stop-gradient)."""
    torch.manual_seed(cfg.seed + 1)
    return QAProbe(
        ProbeConfig(
            vocab_size=len(vocabulary(qcfg.count_values)),
            decoder_layers=model.agent.core.num_layers,
            decoder_hidden=model.agent.core.hidden_size,
            decoding_steps=cfg.decoding_steps,
            stop_gradient=False,
        )
    )


def build_head(cfg: SupervisedConfig, env_cfg: EnvConfig) -> Head | None:
    """``simcore``: the ``head_preset``'s simulation network and ConvDRAW with GECO (and the config's overrides),
    modelling ``env_cfg``'s frames; ``cpca``: its simulation network and CPC|A discriminator (the frame embeddings
    of the network ``train_preset`` builds); ``colour`` and ``frames``: that simulation network and their heads."""
    if cfg.objective not in PREDICTIVE:
        return None
    train = TRAIN_PRESETS[cfg.head_preset]
    embedding = TRAIN_PRESETS[cfg.train_preset].net.embedding_size
    simulation = train.simulation if cfg.overshoot is None else replace(train.simulation, overshoot=cfg.overshoot)
    if cfg.objective == "colour":
        torch.manual_seed(cfg.seed + 2)
        return ColourContentLoss(simulation).train()
    if cfg.objective == "frames":
        frames = FramePredictionConfig(
            source=cfg.frame_source or "simulation",
            chroma_weight=10.0 if cfg.chroma_weight is None else cfg.chroma_weight,
            edge_weight=cfg.edge_weight or 0.0,
            frame_height=env_cfg.height,
            frame_width=env_cfg.width,
        )
        torch.manual_seed(cfg.seed + 2)
        return FramePredictionLoss(simulation, frames, embedding_dim=embedding).train()
    if cfg.objective == "cpca":
        torch.manual_seed(cfg.seed + 2)
        return CpcAuxLoss(simulation, replace(train.cpca, embedding_dim=embedding)).train()
    overrides = {"kappa": cfg.kappa, "lambda_max": cfg.lambda_max, "frame_height": env_cfg.height}
    overrides["lambda_init"] = cfg.lambda_init
    overrides |= {"frame_width": env_cfg.width, "spatial_condition": cfg.spatial_condition}
    overrides["oracle_condition"] = cfg.oracle_condition
    overrides["chroma_weight"] = cfg.chroma_weight
    overrides |= {"target_downsample": cfg.target_downsample, "latent_downsample": cfg.latent_downsample}
    simcore = replace(train.simcore, **{k: v for k, v in overrides.items() if v is not None})
    torch.manual_seed(cfg.seed + 2)
    return SimCoreAuxLoss(simulation, simcore, normalise=train.auxiliary.simcore_normalise).train()


def memory_weights(
    episodes: Episodes,
    rows: np.ndarray,
    start: Tensor,
    target_time: Tensor,
    object_weight: float = 0.0,
    remembered_weight: float = 0.0,
) -> Tensor:
    """Per-pixel weights of the target frames of simulations started at ``start`` ``[M, B]`` (time-major indices
    into episodes ``rows``) and ending at ``target_time`` ``[M, B]``: ``1 + object_weight`` on pixels that show an
    object, plus ``remembered_weight`` where that object was out of view in frame ``start`` (fewer than
    ``SEEN_PIXELS`` visible pixels) and in view in some frame before it.  ``[M, B, H, W]`` float.  Privileged:
    needs the episodes' object maps and per-object visible pixels."""
    if episodes.object_slots is None or episodes.pixels is None:
        raise ValueError("memory weights need episodes collected with object maps and visibility")
    slots = torch.from_numpy(episodes.object_slots[rows]).transpose(0, 1).long()  # [T, B, H, W], -1: room
    in_view = torch.from_numpy(episodes.pixels[rows] >= SEEN_PIXELS).transpose(0, 1)  # [T, B, O]
    seen_before = torch.cumsum(in_view.long(), 0) - in_view.long() > 0  # in view in some frame before t
    remembered = gather_time(seen_before & ~in_view, start)  # [M, B, O]
    target = gather_time(slots, target_time)  # [M, B, H, W]
    m, b, h, w = target.shape
    on_object = target >= 0
    index = target.clamp(min=0).view(m, b, h * w)
    to_remember = torch.gather(remembered, 2, index).view(m, b, h, w) & on_object
    return 1.0 + object_weight * on_object.float() + remembered_weight * to_remember.float()


def predictive_loss(
    model: EpisodeReader,
    head: Head,
    episodes: Episodes,
    rows: np.ndarray,
    object_weight: float | None = None,
    remembered_weight: float | None = None,
) -> tuple[Tensor, Tensor, Tensor, dict[str, float]]:
    """The head's loss on whole episodes ``rows`` (SimCore: GECO's Lagrangian, normalised as in training; CPC|A:
    the discriminator's binary cross-entropy), the final state ``(h, c)`` and the head's metrics.  SimCore's error
    is weighted by :func:`memory_weights` when ``object_weight`` or ``remembered_weight`` is set (and by the head's
    own ``chroma_weight``, in :class:`~agents.predictive.simcore.SimCore`)."""
    frames, prev_action, prev_reward, notdone, actions = time_major(episodes, rows)
    out = model.agent(frames, prev_action, prev_reward, notdone)
    if isinstance(head, ColourContentLoss):
        loss, info = head.predict(out.states, actions, notdone, frames)
        return loss, out.final_state.h, out.final_state.c, info
    if isinstance(head, FramePredictionLoss):
        loss, info = head.predict(out.states, actions, notdone, frames, out.embeddings)
        return loss, out.final_state.h, out.final_state.c, info
    if isinstance(head, CpcAuxLoss):
        sim = head.simulation(out.states, actions, notdone)
        bce, accuracy = head.cpca(sim, out.embeddings)
        info = {"cpca_bce": float(bce.detach()), "cpca_accuracy": float(accuracy)}
        return bce, out.final_state.h, out.final_state.c, info
    masks = episodes.object_mask(rows) if head.simcore.cfg.oracle_condition else None
    weigh = None
    if object_weight or remembered_weight:

        def weigh(sim: SimulationOutput) -> Tensor:
            return memory_weights(
                episodes, rows, sim.start, sim.target_time, object_weight or 0.0, remembered_weight or 0.0
            )

    loss, result = head.predict(out.states, actions, notdone, frames, masks, weigh)
    metrics = {
        "simcore_err": float(result.err),
        "simcore_kl": float(result.kl),
        "simcore_lambda": float(result.multiplier),
    }
    return loss, out.final_state.h, out.final_state.c, metrics


def pretrain_simcore(
    model: EpisodeReader,
    head: Head,
    episodes: Episodes,
    cfg: SupervisedConfig,
    metrics: Any = None,
) -> float:
    """``probe_after``: ``simcore_updates`` Adam updates of SimCore's loss alone on the network and the head (the
    network at ``agent_learning_rate``, the head at ``head_learning_rate`` clipped apart, else at
    ``learning_rate`` under one clip of 40 with the network), on rooms drawn by a generator of their own.  Returns
    the seconds it took."""
    start = time.perf_counter()
    updates = cfg.updates if cfg.simcore_updates is None else cfg.simcore_updates
    rng = np.random.default_rng([cfg.seed, 2])
    agent_lr = cfg.learning_rate if cfg.agent_learning_rate is None else cfg.agent_learning_rate
    head_lr = cfg.learning_rate if cfg.head_learning_rate is None else cfg.head_learning_rate
    trained = [p for p in model.parameters() if p.requires_grad]
    groups = [{"params": trained, "lr": agent_lr}, {"params": list(head.parameters()), "lr": head_lr}]
    opt = torch.optim.Adam(groups)
    clip_sets = (
        [g["params"] for g in groups]
        if cfg.head_learning_rate is not None
        else [groups[0]["params"] + groups[1]["params"]]
    )
    model.train()
    head.train()
    phase = cfg.objective  # simcore, cpca, colour or frames: the head's loss alone
    bar = tqdm(range(updates), desc=phase, unit="update", file=sys.stderr, dynamic_ncols=True)
    for update in bar:
        rooms = np.sort(rng.choice(cfg.train_episodes, cfg.rooms_per_update, replace=False))
        loss, _, _, info = predictive_loss(model, head, episodes, rooms, cfg.object_weight, cfg.remembered_weight)
        opt.zero_grad()
        loss.backward()
        for params in clip_sets:
            nn.utils.clip_grad_norm_(params, 40.0)
        opt.step()
        if metrics is not None:
            metrics.write(json.dumps({"phase": phase, "update": update + 1, "loss": float(loss.detach()), **info}))
            metrics.write("\n")
        if update % 25 == 0 and phase == "colour":
            bar.set_postfix(hellinger=f"{info['colour_hellinger']:.4f}", copy=f"{info['colour_copy_hellinger']:.4f}")
        elif update % 25 == 0 and phase == "frames":
            bar.set_postfix(err=f"{info['frame_error']:.4f}", copy=f"{info['frame_copy_error']:.4f}")
        elif update % 25 == 0 and phase == "cpca":
            bar.set_postfix(bce=f"{info['cpca_bce']:.4f}", acc=f"{info['cpca_accuracy']:.3f}")
        elif update % 25 == 0:
            bar.set_postfix(
                err=f"{info['simcore_err']:.4f}", kl=f"{info['simcore_kl']:.1f}", lam=f"{info['simcore_lambda']:.3g}"
            )
    return time.perf_counter() - start


def final_states(model: EpisodeReader, episodes: Episodes, rows: Tensor, blind: bool) -> tuple[Tensor, Tensor]:
    """The state ``(h, c)`` ``[layers, B, hidden]`` after the last frame of episodes ``rows`` (with gradients):
    the agent core's, or for ``memory="mean"`` the map of the episode's mean frame embedding."""
    frames, prev_action, prev_reward, notdone, _ = time_major(episodes, rows.numpy())
    if blind:
        frames = torch.zeros_like(frames)
    agent = model.agent
    embeddings = model.encode(frames)  # [T, B, E]
    if model.pool is not None:
        layers, hidden = agent.core.num_layers, agent.core.hidden_size
        state = torch.tanh(model.pool(embeddings.mean(0))).view(len(rows), 2, layers, hidden).permute(1, 2, 0, 3)
        return state[0], state[1]
    # Whole episodes from a zero state: no reset inside the unroll, so the core's LSTM runs over the sequence in
    # one fused call (the same function as AgentCore.forward, which must be able to reset mid-unroll and return
    # every step's state; measured here about 2x faster than that unroll was before it went layer by layer).
    inputs = agent.core_inputs(embeddings, prev_action, prev_reward, notdone)
    _, (h, c) = agent.core.lstm(inputs, tuple(agent.initial_state(len(rows))))
    return h, c


@torch.no_grad()
def state_set(
    model: EpisodeReader, episodes: Episodes, env_cfg: EnvConfig, blind: bool, count: int | None = None, chunk: int = 64
) -> StateSet:
    """The final state of the first ``count`` episodes (all by default) under ``model``, as a post-hoc
    :class:`~agents.probing.posthoc.StateSet`."""
    n = len(episodes.objects) if count is None else min(count, len(episodes.objects))
    hs, cs = [], []
    for rows in torch.arange(n).split(chunk):
        h, c = final_states(model, episodes, rows, blind)
        hs.append(h.transpose(0, 1))
        cs.append(c.transpose(0, 1))
    agent = {"kind": "supervised", "memory": model.memory, "blind": blind, "state": "after the last consumed frame"}
    returns = [float(r) for r in episodes.returns[:n]]
    return StateSet(torch.cat(hs), torch.cat(cs), episodes.objects[:n], episodes.seeds[:n], returns, env_cfg, agent)


def ask_steps(seen_by: Tensor, steps: int, rng: np.random.Generator) -> Tensor:
    """A step drawn uniformly from ``seen_by .. steps - 1`` for each question (``seen_by`` ``[n]`` < ``steps``)."""
    return seen_by + torch.from_numpy((rng.random(len(seen_by)) * (steps - seen_by.numpy())).astype(np.int64))


def dense_batch(
    model: EpisodeReader, episodes: Episodes, pairs: PairIndex, rooms: np.ndarray, cfg: SupervisedConfig, rng: Any
) -> QABatch:
    """Questions about ``rooms`` each asked at ``cfg.asks_per_question`` random steps at or after the one by which
    its objects were seen: the core's state after that frame (every step's state, both layers, with gradients)
    answers it."""
    position, tokens, answers, seen_by = pairs.batch(rooms, cfg.pairs_per_level, rng, with_seen=True)
    steps = episodes.frames.shape[1]
    keep = (seen_by < steps).repeat(cfg.asks_per_question)  # questions about objects never seen are not asked
    position, tokens, answers, seen_by = (
        x.repeat(cfg.asks_per_question, *([1] * (x.dim() - 1)))[keep] for x in (position, tokens, answers, seen_by)
    )
    frames, prev_action, prev_reward, notdone, _ = time_major(episodes, rooms)
    out = model.unroll(frames, prev_action, prev_reward, notdone)  # states: [T, layers, B, hidden]
    ask = ask_steps(seen_by, steps, rng)
    h = out.states.h[ask, :, position].transpose(0, 1)  # [layers, n, hidden]
    c = out.states.c[ask, :, position].transpose(0, 1)
    return QABatch((h, c), tokens, answers, info={"asked_step": float(ask.float().mean()) if len(ask) else 0.0})


class PairIndex:
    """The question pairs of each room, per level, so that an update can ask about its own rooms."""

    def __init__(self, qset: QuestionSet, rooms: int) -> None:
        self.qset = qset
        self.levels = list(qset.answers)
        self.by_room: dict[str, list[np.ndarray]] = {}
        for lv in self.levels:
            room = qset.room[lv].numpy()
            order = np.argsort(room, kind="stable")
            bounds = np.searchsorted(room[order], np.arange(rooms + 1))
            self.by_room[lv] = [order[bounds[r] : bounds[r + 1]] for r in range(rooms)]

    def batch(
        self, rooms: np.ndarray, per_level: int, rng: np.random.Generator, with_seen: bool = False
    ) -> tuple[Tensor, ...]:
        """Up to ``per_level`` pairs of each level about ``rooms``: (batch position of the room, tokens, answers),
        and with ``with_seen`` the step by which each pair's objects were seen."""
        position, tokens, answers, seen_by = [], [], [], []
        for lv in self.levels:
            pairs = np.concatenate([self.by_room[lv][r] for r in rooms])
            if pairs.size == 0:
                continue
            pick = pairs if pairs.size <= per_level else rng.choice(pairs, per_level, replace=False)
            pick_t = torch.from_numpy(pick)
            room_of = self.qset.room[lv][pick_t].numpy()
            position.append(torch.from_numpy(np.searchsorted(rooms, room_of)))
            tokens.append(self.qset.tokens[lv][pick_t])
            answers.append(self.qset.answers[lv][pick_t])
            if with_seen:
                assert self.qset.seen_by is not None
                seen_by.append(self.qset.seen_by[lv][pick_t])
        if with_seen:
            return torch.cat(position), torch.cat(tokens), torch.cat(answers), torch.cat(seen_by)
        return torch.cat(position), torch.cat(tokens), torch.cat(answers)


@torch.no_grad()
def curve_point(
    model: EpisodeReader,
    probe: QAProbe,
    test: Episodes,
    test_q: QuestionSet,
    env_cfg: EnvConfig,
    rooms: int,
    blind: bool,
    per_level: int = 400,
) -> dict[str, float]:
    """Held-out accuracy on (at most ``per_level``) pairs of the first ``rooms`` test rooms: per level and
    level-averaged."""
    model.eval()
    states = state_set(model, test, env_cfg, blind, count=rooms)
    model.train()
    out: dict[str, float] = {}
    for lv in test_q.answers:
        keep = torch.nonzero(test_q.room[lv] < rooms).squeeze(1)[:per_level]
        if keep.numel() == 0:
            continue
        out[lv] = float(np.mean(score(probe, states, test_q, lv, keep, zero=False)))
    out["mean"] = float(np.mean(list(out.values()))) if out else float("nan")
    return out


#: The levels whose answer is an attribute of one object of the room, and that attribute.
BINDING_LEVELS = {"color": "color", "shape": "shape"}


@torch.no_grad()
def binding_errors(
    probe: QAProbe,
    states: StateSet,
    qset: QuestionSet,
    rooms: Sequence[Sequence[Any]],
    vocab: Sequence[str],
    chunk: int = 512,
) -> dict[str, dict[str, float | int]]:
    """Of each attribute level's wrong answers, how many name the attribute of *another* object of the room.

    A network that remembers which colours a room held but not which object had which guesses among them: its
    wrong colour answers are then nearly all another object's colour, and its accuracy near ``E[1/k]`` (k objects
    a room; ``guess_among_room``).  Wrong answers absent from the room are perception (or memory) failures.
    ``vocab``: the answer vocabulary's entries in id order."""
    out: dict[str, dict[str, float | int]] = {}
    for level, attribute in BINDING_LEVELS.items():
        if level not in qset.answers or len(qset.answers[level]) == 0:
            continue
        rows = qset.room[level]
        preds = []
        for part in torch.arange(len(rows)).split(chunk):
            state = (states.h[rows[part]].transpose(0, 1), states.c[rows[part]].transpose(0, 1))
            preds.append(probe(state, qset.tokens[level][part]).argmax(-1))
        pred = torch.cat(preds)
        wrong = torch.nonzero(pred != qset.answers[level]).squeeze(1).tolist()
        other = sum(any(getattr(obj, attribute) == vocab[int(pred[i])] for obj in rooms[int(rows[i])]) for i in wrong)
        sizes = np.array([len(rooms[int(r)]) for r in rows])
        out[level] = {
            "n": len(rows),
            "wrong": len(wrong),
            "another_object": int(other),
            "share": other / len(wrong) if wrong else 0.0,
            "accuracy": 1 - len(wrong) / len(rows),
            "guess_among_room": float((1 / sizes).mean()),
        }
    return out


# ----------------------------------------------------------------------------- resuming
class ResumeError(ValueError):
    """A resume file that is missing, unreadable, or written by a run with another config."""


@dataclass
class Progress:
    """Everything a run has done that its config and seed do not fix: what a resume file holds."""

    update: int
    curve: list[dict[str, Any]]
    losses: list[float]
    seconds: float
    """Training seconds spent before this process (collection excluded)."""


def save_resume(
    path: Path,
    cfg: SupervisedConfig,
    modules: dict[str, nn.Module],
    opt: torch.optim.Optimizer,
    rng: np.random.Generator,
    progress: Progress,
) -> None:
    """Write the run's state (``modules`` by name, Adam, the RNGs, the progress) to ``path`` in one atomic
    replace (safetensors, JSON metadata; no pickle)."""
    tensors = {f"{name}/{k}": v.detach().contiguous() for name, m in modules.items() for k, v in m.state_dict().items()}
    opt_state = opt.state_dict()
    opt_tensors, opt_rest = tensor_dict(opt_state["state"], "optimizer/")
    tensors |= opt_tensors
    tensors["rng/torch"] = torch.get_rng_state()
    metadata = {
        "format": RESUME_FORMAT,
        "config": json.dumps(asdict(cfg)),
        "optimizer_param_groups": json.dumps(opt_state["param_groups"]),
        "optimizer_other_state": json.dumps(opt_rest),
        "rng_numpy": json.dumps(rng.bit_generator.state),
        "progress": json.dumps(asdict(progress)),
    }
    atomic_write(path, safetensors.torch.save(tensors, metadata=metadata))


def load_resume(
    path: Path,
    cfg: SupervisedConfig,
    modules: dict[str, nn.Module],
    opt: torch.optim.Optimizer,
    rng: np.random.Generator,
) -> Progress:
    """Restore what :func:`save_resume` wrote into ``modules``, ``opt`` and ``rng``; returns the progress.

    The saved config must equal ``cfg`` but for ``updates`` (a finished run can be extended), else a
    :class:`ResumeError` names the differing fields: a resume never silently mixes two runs.
    """
    tensors, metadata = read_tagged_safetensors(
        path, RESUME_FORMAT, ResumeError, missing="no resume file here: run without --resume to start"
    )
    try:
        saved = json.loads(metadata["config"])
        progress = Progress(**json.loads(metadata["progress"]))
        rng_state = json.loads(metadata["rng_numpy"])
    except (KeyError, TypeError, json.JSONDecodeError) as e:
        raise ResumeError(f"{path}: malformed metadata ({type(e).__name__}: {e})") from e
    ours = asdict(cfg)
    differ = sorted(k for k in set(saved) | set(ours) if k != "updates" and saved.get(k) != ours.get(k))
    if differ:
        detail = ", ".join(f"{k}: saved {saved.get(k)!r}, now {ours.get(k)!r}" for k in differ)
        raise ResumeError(f"{path} was written by a run with another config ({detail}); resume with the same flags")
    if progress.update > cfg.updates:
        raise ResumeError(f"{path} is at update {progress.update}, past --updates {cfg.updates}: ask for more")
    try:
        for name, module in modules.items():
            prefix = f"{name}/"
            module.load_state_dict({k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)})
        opt.load_state_dict(read_optimizer_state(tensors, metadata, path))
        rng.bit_generator.state = rng_state
        torch.set_rng_state(tensors["rng/torch"])
    except (KeyError, RuntimeError, ValueError, TypeError) as e:
        raise ResumeError(f"{path}: does not fit this network ({type(e).__name__}: {e})") from e
    return progress


def _replay_metrics(path: Path, upto: int) -> list[str]:
    """The rows of a metrics file up to update ``upto`` (rows a killed run wrote after its last resume point
    are dropped, so that the resumed run's rows do not repeat them)."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line)["update"] <= upto:
                rows.append(line)
        except (json.JSONDecodeError, KeyError, TypeError):
            break  # a line cut short by the kill: nothing after it was kept either
    return rows


# ----------------------------------------------------------------------------- the run
def run_data(
    cfg: SupervisedConfig, env_cfg: EnvConfig, qcfg: QuestionConfig, episode_cache: str | Path | None = None
) -> tuple[Episodes, Episodes, QuestionSet, QuestionSet, np.random.Generator]:
    """A run's training and test episodes and their questions, as :func:`run` draws them (so that a run's saved
    weights can be scored again on the same questions), and the generator the training goes on drawing from."""
    train_seeds = eval_seeds(cfg.seed, SUPERVISED_BLOCK, cfg.train_episodes)
    # The oracle conditions on the training frames' object maps; the memory weights weigh their pixels.
    maps = bool(cfg.oracle_condition or cfg.object_weight or cfg.remembered_weight)
    train = cached_episodes(
        episode_cache, env_cfg, train_seeds, cfg.seed, "train rooms", visibility=True, object_maps=maps
    )
    test_seeds = eval_seeds(cfg.seed, SUPERVISED_BLOCK + 1, cfg.test_episodes)
    test = cached_episodes(
        episode_cache, env_cfg, test_seeds, cfg.seed, "test rooms", visibility=True, object_maps=True
    )  # object maps: the prediction check's object and room pixels
    rng = np.random.default_rng([cfg.seed, 0])
    steps = env_cfg.episode_steps
    train_q = build_questions(train.objects, qcfg, LEVELS, rng, seen_step=train.seen_step, never=steps)
    test_rng = np.random.default_rng([cfg.seed, 1])
    test_q = build_questions(
        test.objects, qcfg, LEVELS, test_rng, seen_step=test.seen_step, never=steps, pixels=test.pixels
    )
    return train, test, train_q, test_q, rng


def run(
    cfg: SupervisedConfig,
    out: str | Path | None = None,
    resume: bool = False,
    checkpoint_seconds: float = 300.0,
    episode_cache: str | Path | None = None,
) -> dict[str, Any]:
    """Collect, train end to end, score; returns the report (and writes it with the curve under ``out``).

    With ``out``, the run's state is saved there every ``checkpoint_seconds`` and at the last update;
    ``resume`` continues from it (see :func:`load_resume`).  With ``episode_cache`` the explorer's episodes are
    kept in (and read back from) that folder (:func:`~lab.diagnostics.episodes.cached_episodes`).
    """
    start = time.perf_counter()
    folder = Path(out) if out is not None else None
    if resume and folder is None:
        raise ValueError("resume needs the run's folder (out)")
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    model, env_cfg = build_model(cfg)
    qcfg = QuestionConfig.for_env(env_cfg)
    train, test, train_q, test_q, rng = run_data(cfg, env_cfg, qcfg, episode_cache)
    levels = [lv for lv in LEVELS if lv in train_q.answers and lv in test_q.answers]
    if not levels:
        raise ValueError("no level has both training and test questions: collect more episodes")
    pairs = PairIndex(train_q, cfg.train_episodes)
    probe = build_probe(model, qcfg, cfg)
    head = build_head(cfg, env_cfg)
    modules: dict[str, nn.Module] = {"model": model, "probe": probe} | ({"head": head} if head is not None else {})
    pretrained = None
    if cfg.encoder_pretrain_updates and not resume:  # a resumed run loads the pretrained weights from its file
        pretrained = pretrain_encoder(
            model.agent,
            env_cfg,
            train,
            test,
            cfg.encoder_pretrain_updates,
            seed=cfg.seed,
            joint=cfg.encoder_pretrain_joint,
        )
    if cfg.freeze_encoder:
        freeze_encoder(model.agent)
    if cfg.freeze_core:
        for p in model.agent.core.parameters():
            p.requires_grad_(False)
    agent_lr = cfg.learning_rate if cfg.agent_learning_rate is None else cfg.agent_learning_rate
    groups = [{"params": [p for p in model.parameters() if p.requires_grad], "lr": agent_lr}]
    own_head = head is not None and cfg.head_learning_rate is not None
    groups += [{"params": list(m.parameters())} for name, m in modules.items() if name != "model"]
    if own_head:  # the head's group (the last) at its own rate, and clipped apart from the others (below)
        groups[-1]["lr"] = cfg.head_learning_rate
    opt = torch.optim.Adam(groups, lr=cfg.learning_rate)
    progress = Progress(update=0, curve=[], losses=[], seconds=0.0)
    if resume:
        progress = load_resume(folder / RESUME_FILE, cfg, modules, opt, rng)  # type: ignore[operator]
    if cfg.freeze_encoder and not cfg.blind and cfg.memory == "lstm" and cfg.objective == "qa":
        # the frozen (pretrained or resumed) encoder gives the same embeddings at every update: computed once
        train, test = embed_episodes(model, train), embed_episodes(model, test)
    curve, losses = progress.curve, progress.losses
    metrics = None
    if folder is not None:
        kept = _replay_metrics(folder / "metrics.jsonl", progress.update) if resume else []
        metrics = (folder / "metrics.jsonl").open("w")
        metrics.writelines(line + "\n" for line in kept)
    train_start, last_save = time.perf_counter(), time.perf_counter()
    model.train()
    fixed: StateSet | None = None  # probe_after: the final network's states of every training room
    simcore_seconds = None
    if cfg.probe_after:
        if resume:
            raise ResumeError("probe_after runs do not resume: run again without --resume")
        if head is not None:
            simcore_seconds = pretrain_simcore(model, head, train, cfg, metrics)
        model.eval()
        fixed = state_set(model, train, env_cfg, cfg.blind)

    def next_batch() -> QABatch:
        rooms = np.sort(rng.choice(cfg.train_episodes, cfg.rooms_per_update, replace=False))
        if fixed is not None:  # the probe on the trained (or frozen) network's states, computed once
            position, tokens, answers = pairs.batch(rooms, cfg.pairs_per_level, rng)
            rows = torch.from_numpy(rooms)
            h, c = fixed.h[rows].transpose(0, 1), fixed.c[rows].transpose(0, 1)  # [layers, B, hidden]
            return QABatch((h[:, position], c[:, position]), tokens, answers)
        if cfg.dense:
            return dense_batch(model, train, pairs, rooms, cfg, rng)
        position, tokens, answers = pairs.batch(rooms, cfg.pairs_per_level, rng)
        if cfg.objective == "qa":
            h, c = final_states(model, train, torch.from_numpy(rooms), cfg.blind)
            return QABatch((h[:, position], c[:, position]), tokens, answers)
        if cfg.objective == "frozen":  # the control: the network keeps its initial weights
            with torch.no_grad():
                h, c = final_states(model, train, torch.from_numpy(rooms), cfg.blind)
            return QABatch((h[:, position], c[:, position]), tokens, answers)
        # the predictive loss trains the network; the probe reads its state detached
        objective, h, c, extra = predictive_loss(model, head, train, rooms, cfg.object_weight, cfg.remembered_weight)
        return QABatch((h.detach()[:, position], c.detach()[:, position]), tokens, answers, objective, extra)

    def evaluate(update: int) -> dict[str, float]:
        point = curve_point(model, probe, test, test_q, env_cfg, cfg.curve_rooms, cfg.blind)
        curve.append({"update": update, "loss": float(np.mean(losses[-cfg.eval_every :])), **point})
        return point

    def after_update(update: int, batch: QABatch, point: dict[str, Any] | None) -> None:
        nonlocal last_save
        row: dict[str, Any] = {"update": update, "loss": losses[-1], **(batch.info or {})}
        if point is not None:
            row["heldout"] = point
        if metrics is not None:
            metrics.write(json.dumps(row) + "\n")
            metrics.flush()
        now = time.perf_counter()
        if folder is not None and (now - last_save >= checkpoint_seconds or update == cfg.updates):
            spent = progress.seconds + now - train_start
            save_resume(folder / RESUME_FILE, cfg, modules, opt, rng, Progress(update, curve, losses, spent))
            last_save = now

    try:
        train_qa(
            probe,
            next_batch,
            opt,
            cfg.updates,
            clip_norm=40.0,
            clip_apart=list(head.parameters()) if own_head else None,  # type: ignore[union-attr]
            start=progress.update,
            losses=losses,
            eval_every=cfg.eval_every,
            evaluate=evaluate,
            after_update=after_update,
        )
    finally:
        if metrics is not None:
            metrics.close()
    model.eval()
    probe.eval()
    test_states = state_set(model, test, env_cfg, cfg.blind)
    pcfg = PosthocConfig(eval_per_level=cfg.eval_per_level, seed=cfg.seed, control=False, compositional=False)
    report = score_levels({"probe": (probe, False)}, train_q, test_states, test_q, levels, pcfg, qcfg)
    result: dict[str, Any] = {"overall": report.pop("overall"), **report}
    result["binding"] = binding_errors(probe, test_states, test_q, test.objects, vocabulary(qcfg.count_values).entries)
    result |= {
        "skipped_levels": [lv for lv in LEVELS if lv not in levels],
        "explorer_return": {"train": float(train.returns.mean()), "test": float(test.returns.mean())},
        "curve": curve,
        "final_loss": float(np.mean(losses[-max(1, len(losses) // 10) :])),
        "env_config": env_cfg.to_dict(),
        "config": asdict(cfg),
        "seconds": round(time.perf_counter() - start, 1),
        "train_seconds": round(progress.seconds + time.perf_counter() - train_start, 1),
        "resumed_at_update": progress.update if resume else None,
        "simcore_seconds": None if simcore_seconds is None else round(simcore_seconds, 1),
        "encoder_pretrain": pretrained,
    }
    if isinstance(head, SimCoreAuxLoss):
        from lab.diagnostics.prediction import PredictionConfig, measure, summarise

        head.eval()
        check = PredictionConfig(episodes=min(64, cfg.test_episodes), batch=min(16, max(2, cfg.test_episodes)))
        result["prediction"] = summarise(measure(model.agent, head, test.first(check.episodes), check))
        result["geco"] = {"kappa": head.simcore.cfg.kappa, "lambda": float(head.simcore.geco_log_multiplier.exp())}
    if folder is not None:
        for name, module in modules.items():  # model, probe and (simcore) head .safetensors
            state = {k: v.contiguous() for k, v in module.state_dict().items()}
            safetensors.torch.save_file(state, folder / f"{name}.safetensors")
        (folder / "result.json").write_text(json.dumps(result, indent=1) + "\n")
        if curve:
            plot_curve(result, folder / "curve.png")
    return result


def plot_curve(result: dict[str, Any], path: str | Path) -> Path:
    """Training loss and held-out accuracy (level-averaged and per level) against updates, beside the ceiling."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = result["curve"]
    x = [p["update"] for p in curve]
    fig, (ax_loss, ax_acc) = plt.subplots(1, 2, figsize=(11.5, 3.8), constrained_layout=True)
    ax_loss.plot(x, [p["loss"] for p in curve], marker="o")
    ax_loss.set(xlabel="update", ylabel="QA cross-entropy (train)", title="loss")
    for lv in LEVELS:
        if lv in curve[0]:
            ax_acc.plot(x, [p.get(lv, np.nan) for p in curve], lw=0.8, alpha=0.6, label=lv)
    ax_acc.plot(x, [p["mean"] for p in curve], color="k", lw=2, label="level mean")
    ceilings = [result[lv]["ceiling"] for lv in LEVELS if lv in result]
    ax_acc.axhline(float(np.mean(ceilings)), color="k", ls="--", lw=1, label="question-only (level mean)")
    ax_acc.set(xlabel="update", ylabel="held-out top-1", title="held-out accuracy", ylim=(0, 1))
    ax_acc.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))  # beside: lines stay visible
    config = result["config"]
    mode = ("blind" if config["blind"] else "frames") + f", memory {config['memory']}"
    if config.get("objective", "qa") == "simcore":
        kappa = result["geco"]["kappa"]
        title = f"probe on a network trained by SimCore alone (kappa {kappa}), scripted-explorer episodes"
    elif config.get("objective") == "cpca":
        title = "probe on a network trained by CPC|A alone, scripted-explorer episodes"
    elif config.get("objective") == "colour":
        title = "probe on a network trained by colour-content prediction alone, scripted-explorer episodes"
    elif config.get("objective") == "frames":
        source = config.get("frame_source") or "simulation"
        title = f"probe on a network trained by a deterministic frame decoder ({source}) alone, explorer episodes"
    else:
        title = f"end-to-end QA on scripted-explorer episodes ({mode})"
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def format_report(result: dict[str, Any]) -> str:
    """A human-readable table of the final report."""
    lines = [
        f"{'level':<18} {'accuracy':>8}  {'95% CI':<15} {'n':>6} {'ceiling':>8} {'ceil(emp)':>9} {'seen':>6} {'n':>5}"
    ]
    for name in [lv for lv in LEVELS if lv in result] + ["overall"]:
        r = result[name]
        lo, hi = r["ci95"]
        seen = r.get("seen", {"accuracy": None, "n": 0})
        seen_acc = "   n/a" if seen["accuracy"] is None else f"{seen['accuracy']:>6.3f}"
        lines.append(
            f"{name:<18} {r['accuracy']:>8.3f}  [{lo:.3f}, {hi:.3f}] {r['n']:>6} {r['ceiling']:>8.3f} "
            f"{r['ceiling_empirical']:>9.3f} {seen_acc} {seen['n']:>5}"
        )
    for name in [lv for lv in ("color", "shape") if lv in result] + ["overall"]:
        bins = result[name].get("seen", {}).get("by_recency")
        if bins:
            cells = ", ".join(
                f"{b} {'n/a' if v['accuracy'] is None else format(v['accuracy'], '.3f')} (n {v['n']})"
                for b, v in bins.items()
            )
            lines.append(f"{name} seen, by steps since last in view: {cells}")
    if "prediction" in result:
        p = result["prediction"]["overall"]
        lo, hi = p["state_gain_ci95"]
        lines.append(
            f"SimCore head (kappa {result['geco']['kappa']}, lambda {result['geco']['lambda']:.3g}): per-pixel MSE "
            f"posterior {p['posterior']:.5f}, prior {p['prior']:.5f}, other room's state {p['prior_other_room']:.5f}, "
            f"mean frame {p['mean_frame']:.5f}; state gain {p['state_gain']:.5f} [{lo:.5f}, {hi:.5f}]"
        )
        if "posterior_object" in p:
            lines.append(
                f"  object pixels ({p['object_share']:.1%} of the values): posterior {p['posterior_object']:.5f}, "
                f"prior {p['prior_object']:.5f}; room pixels: posterior {p['posterior_room']:.5f}, "
                f"prior {p['prior_room']:.5f}; KL {p['kl']:.1f} nats"
            )
    for level, b in result.get("binding", {}).items():
        lines.append(
            f"{level}: {b['wrong']} of {b['n']} answers wrong, {b['share']:.0%} of them another object's {level} in "
            f"the room (accuracy {b['accuracy']:.3f}; guessing among the room's objects {b['guess_among_room']:.3f})"
        )
    if result.get("encoder_pretrain"):
        pre = result["encoder_pretrain"]
        lines.append(
            f"encoder pretrained {pre['updates']} updates on {pre['train_frames']} frames: held-out most visible "
            f"object colour {pre['held_out']['color']:.3f}, shape {pre['held_out']['shape']:.3f}"
        )
    lines.append(
        f"{result['config']['train_episodes']} train / {result['config']['test_episodes']} test rooms, "
        f"{result['config']['updates']} updates, explorer return {result['explorer_return']['train']:.2f}, "
        f"{result['seconds']} s"
    )
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line: a flag per :class:`SupervisedConfig` field, then the run's folder and threads."""
    p = argparse.ArgumentParser(
        prog="python -m lab.diagnostics.supervised",
        description="Train the agent network and a QA probe end to end by the QA loss alone, on scripted-explorer "
        "episodes, and score it on held-out rooms: what the architecture can learn to answer without RL.",
    )
    config_arguments(
        p,
        SupervisedConfig,
        flags={"env_preset": "--room", "train_preset": "--preset", "learning_rate": "--lr"},
        options={
            "memory": {"choices": MEMORIES},
            "objective": {"choices": OBJECTIVES},
            "env_preset": {"choices": sorted(ENV_PRESETS)},
            "train_preset": {"choices": sorted(TRAIN_PRESETS)},
        },
    )
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its resume file")
    p.add_argument("--checkpoint-minutes", type=float, default=5.0, help="minutes between resume files (default 5)")
    p.add_argument("--out", default=None, help="folder for metrics.jsonl, curve.png, result.json and the weights")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument(
        "--episode-cache",
        default=None,
        help="folder to keep the explorer's episodes in and read them back from (same rooms and seeds: same episodes)",
    )
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.diagnostics.supervised [--objective qa|simcore|frozen] [--out DIR] ...``."""
    args = parse_args(argv)
    try:
        cfg = replace_arguments(SupervisedConfig(), args)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    if args.resume and args.out is None:
        raise SystemExit("error: --resume needs --out, the folder of the run to continue")
    torch.set_num_threads(args.threads)
    try:
        result = run(
            cfg,
            args.out,
            resume=args.resume,
            checkpoint_seconds=60 * args.checkpoint_minutes,
            episode_cache=args.episode_cache,
        )
    except ResumeError as e:
        raise SystemExit(f"error: {e}") from None
    print(json.dumps(result) if args.json else format_report(result))


if __name__ == "__main__":
    main()

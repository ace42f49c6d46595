"""Typed configuration of training (paper, Appendix A "Network architectures and Training setup" and its table).

One frozen dataclass per component: :class:`ImpalaConfig` (the learner),
:class:`ActorConfig` (the actor processes), :class:`AuxiliaryConfig` (how the auxiliary
losses are weighted) and :class:`TrainConfig` (a whole run, holding the
:class:`~agents.nets.NetConfig` of the agent and the configs of its heads:
:class:`~agents.predictive.simulation.SimulationConfig`, :class:`~agents.predictive.cpca.CpcConfig`,
:class:`~agents.predictive.simcore.SimCoreConfig`, :class:`~agents.probe.ProbeConfig`).  The two
presets, ``paper`` and ``cpu``, sit side by side in :data:`PRESETS`; a comment marks every
value that is not the paper's table (or that the table does not give).  ``cpu_small`` is ``cpu``
in the small room with SimCore's loss in nats per frame, the setting whose SimCore agent's
state holds colour (docs/notes/2026-12-15-simcore-nats-per-frame.md).  ``python -m agents.train`` turns every
leaf field into a ``--section.field`` flag whose help is the field's docstring
(:func:`env.cli.config_arguments` with ``dotted``, the helper every tool's command line uses), except the
:data:`DERIVED_FIELDS` that :class:`TrainConfig` sets from the network, the room and the agent kind.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal

from agents.nets import LEGACY_NET_FIELDS, NetConfig
from agents.predictive.cpca import CpcConfig
from agents.predictive.simcore import SimCoreConfig
from agents.predictive.simulation import SimulationConfig
from agents.probe import ProbeConfig
from env.actions import NUM_ACTIONS
from env.config import PRESETS as ENV_PRESETS
from env.questions.config import QuestionConfig
from env.questions.vocab import MAX_QUESTION_TOKENS, vocabulary

AgentKind = Literal["lstm", "cpca", "simcore", "question_only", "nosg"]
AGENT_KINDS: tuple[str, ...] = typing.get_args(AgentKind)


@dataclass(frozen=True)
class ImpalaConfig:
    """The IMPALA learner (Espeholt et al. 2018): unrolls, V-trace losses and the Adam step."""

    unroll_length: int = 50
    """Steps T per unroll; actors write T + 1 frames, the last repeated as the next unroll's first."""
    batch_size: int = 32
    """Unrolls B per learner update (each update consumes T x B frames)."""
    discount: float = 0.99
    """Discount gamma; cut to zero across episode boundaries (truncation included)."""
    baseline_cost: float = 0.5
    """Weight of the baseline (value) loss in the total."""
    entropy_cost: float = 3e-4
    """Weight of the entropy regulariser in the total."""
    learning_rate: float = 1e-4
    """Adam's learning rate (the losses are sums over T x B, as in torchbeast)."""
    adam_betas: tuple[float, float] = (0.9, 0.95)
    """Adam's (beta1, beta2)."""
    adam_eps: float = 1e-8
    """Adam's epsilon."""
    grad_norm_clip: float = 40.0
    """Largest global gradient norm; larger gradients are rescaled to it."""
    clip_rewards: bool = False
    """Clip rewards to [-1, 1] before V-trace (Atari habit; the room's visit rewards are already small)."""

    def __post_init__(self) -> None:
        for name in ("unroll_length", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"ImpalaConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.discount <= 1.0:
            raise ValueError(f"ImpalaConfig.discount must be in [0, 1], got {self.discount}")
        if self.learning_rate <= 0 or self.grad_norm_clip <= 0 or self.adam_eps <= 0:
            raise ValueError("ImpalaConfig.learning_rate, grad_norm_clip and adam_eps must be > 0")
        if len(self.adam_betas) != 2 or not all(0.0 <= b < 1.0 for b in self.adam_betas):
            raise ValueError(f"ImpalaConfig.adam_betas must be two values in [0, 1), got {self.adam_betas}")


@dataclass(frozen=True)
class ActorConfig:
    """The actors: processes of this machine (monobeast / Sample Factory style) with shared-memory rollout buffers,
    or Ray actors (:mod:`agents.training.ray_actors`)."""

    num_actors: int = 2
    """Actor processes, each stepping its own envs with batched inference over them."""
    envs_per_actor: int = 8
    """Environments stepped by each actor; one forward pass serves all of them."""
    num_buffers: int = 64
    """Shared-memory rollout slots of one env's unroll each; at least batch_size + num_actors * envs_per_actor (the
    process backend's; Ray actors send their unrolls instead)."""
    batch_timeout_seconds: float = 300.0
    """Longest wait for a batch before the learner gives up on its actors (a clear error, not a hang)."""
    backend: Literal["process", "ray"] = "process"
    """Where the actors run: ``process``, processes of this machine sharing memory with the learner; ``ray``, Ray
    actors of a local or joined cluster sending unrolls as numpy (``pip install -e .[cluster]``)."""
    ray_address: str | None = None
    """The Ray cluster to join (``auto``, or the head's ``host:port``); None: a local one sized to this machine."""

    def __post_init__(self) -> None:
        if self.backend not in ("process", "ray"):
            raise ValueError(f"ActorConfig.backend must be 'process' or 'ray', got {self.backend!r}")
        for name in ("num_actors", "envs_per_actor", "num_buffers"):
            if getattr(self, name) < 1:
                raise ValueError(f"ActorConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_timeout_seconds <= 0:
            raise ValueError(f"ActorConfig.batch_timeout_seconds must be > 0, got {self.batch_timeout_seconds}")


@dataclass(frozen=True)
class AuxiliaryConfig:
    """How the auxiliary heads' losses enter the learner's total (the paper gives no weights).

    The IMPALA terms are sums over the T x B steps of a batch, while the heads report means
    (CPC|A: binary cross-entropy per prediction; SimCore: GECO's Lagrangian per modelled pixel
    value; QA: cross-entropy per question asked).  The learner adds ``cost x T x B x mean``, so
    every cost is a weight per frame, on the scale of the IMPALA terms and independent of T and B.
    At cost 1, on rendered rollouts of the ``cpu`` preset at initialisation, the gradient norms on
    the encoder and core are: IMPALA 3.2, CPC|A 3.1, normalised SimCore 2.4 / 1.3 / 1.4 at lambda
    1 / 1e2 / 1e4 (unnormalised: 5 / 140 / 1.3e4, which the norm clip of 40 would turn into a
    near-zero RL gradient).  The QA probe has its own clip unless it trains the agent (``nosg``).
    Those are figures at initialisation; on a trained run they drift apart: ``python -m lab.diagnostics.gradients``
    measures every term's gradient on the encoder and core of a run's own unrolls
    (docs/notes/2026-12-15-which-loss-moves-the-state.md).  ``simcore_cost`` = the modelled values per frame
    (``SimCoreConfig.target_values``, 1,296 for ``cpu10_small``) with ``simcore_normalise=False`` makes SimCore's
    loss per frame the KL in nats plus lambda times the frame's summed squared error: nats per frame when
    lambda = 1 / (2 sigma^2), the units in which the paper sums its losses.
    """

    cpca_cost: float = 1.0
    """Weight per frame of CPC|A's mean binary cross-entropy (about 1.4 at chance)."""
    simcore_cost: float = 1.0
    """Weight per frame of SimCore's loss, GECO's Lagrangian divided by 1 + lambda when simcore_normalise."""
    simcore_normalise: bool = True
    """Use ``(KL + lambda C) / (1 + lambda)``: GECO still sets the KL/reconstruction balance, but its multiplier
    (which grows to ~1e4) no longer scales SimCore's gradient on the agent, nor the global gradient-norm clip."""
    qa_cost: float = 1.0
    """Weight per frame of the QA probe's mean cross-entropy (for ``nosg`` the weight of the supervised oracle)."""
    qa_steps_per_trajectory: int = 4
    """Steps drawn per trajectory (distinct, uniform over the T new steps) for the QA loss; >= T uses every step."""
    qa_seen_steps: bool = True
    """Ask the online probe only at steps where the question's objects were seen so far (each had
    :data:`env.questions.seen.SEEN_PIXELS` visible pixels in some frame of the episode): the actors' rooms then
    track visibility (one segmentation render more per step).  False: uniform over the T new steps."""
    qa_seen_every: int = 4
    """With ``qa_seen_steps``, the actors' rooms render their segmentation every this many steps
    (``EnvConfig.visibility_every``): the seen flag lags by at most 3 steps at a quarter of the render cost
    (a render every step made the actors 1.6x slower end to end).  Scoring (``agents.evaluate``, the post-hoc
    probe) renders every step whatever this is."""
    qa_extra_questions: int = 0
    """The probe's many-questions-per-episode mode: K more questions of each episode's room (answer-balanced,
    level-uniform; :class:`env.questions.wrapper.QuestionWrapper`), all asked at ``qa_extra_steps_per_trajectory``
    steps of each trajectory beside the episode's own question.  0: the paper's one question per episode."""
    qa_extra_steps_per_trajectory: int = 1
    """Steps drawn per trajectory (uniform over the T new steps) at which the K extra questions are asked."""
    qa_learning_rate: float | None = None
    """Adam's rate for the probe's own parameters; None: the agent's (``ImpalaConfig.learning_rate``).  For
    ``nosg`` the QA gradient still reaches the agent's parameters at the agent's rate."""
    simcore_learning_rate: float | None = None
    """Not in the paper: Adam's rate for SimCore's head (simulation network and ConvDRAW) in a parameter group of
    its own (``simcore``), whose gradient norm is clipped apart from the agent's; SimCore's gradient still reaches
    the agent's parameters at the agent's rate.  None: the head in the agent's group, at its rate, under its clip."""

    def __post_init__(self) -> None:
        for name in ("cpca_cost", "simcore_cost", "qa_cost"):
            if getattr(self, name) < 0:
                raise ValueError(f"AuxiliaryConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.qa_steps_per_trajectory < 1:
            steps = self.qa_steps_per_trajectory
            raise ValueError(f"AuxiliaryConfig.qa_steps_per_trajectory must be >= 1, got {steps}")
        if self.qa_learning_rate is not None and not self.qa_learning_rate > 0:
            raise ValueError(f"AuxiliaryConfig.qa_learning_rate must be > 0 or None, got {self.qa_learning_rate}")
        if self.simcore_learning_rate is not None and not self.simcore_learning_rate > 0:
            rate = self.simcore_learning_rate
            raise ValueError(f"AuxiliaryConfig.simcore_learning_rate must be > 0 or None, got {rate}")
        if self.qa_seen_every < 1:
            every = self.qa_seen_every
            raise ValueError(f"AuxiliaryConfig.qa_seen_every must be >= 1 (steps between renders), got {every}")
        if self.qa_extra_questions < 0 or self.qa_extra_steps_per_trajectory < 1:
            raise ValueError(
                "AuxiliaryConfig.qa_extra_questions must be >= 0 and qa_extra_steps_per_trajectory >= 1, got "
                f"{self.qa_extra_questions} and {self.qa_extra_steps_per_trajectory}"
            )


# Fields of the heads' configs that TrainConfig derives (from the net, the room and the agent kind): no flags.
DERIVED_FIELDS: tuple[str, ...] = (
    "simulation.num_actions",
    "simulation.layers",
    "simulation.hidden",
    "cpca.state_dim",
    "cpca.embedding_dim",
    "simcore.state_dim",
    "simcore.frame_height",
    "simcore.frame_width",
    "probe.vocab_size",
    "probe.pad_id",
    "probe.max_question_tokens",
    "probe.decoder_layers",
    "probe.decoder_hidden",
    "probe.stop_gradient",
)

TRAIN_FLAGS: dict[str, str] = {"env_preset": "--room", "out_dir": "--out", "total_frames": "--frames"}
"""The fields of :class:`TrainConfig` whose ``python -m agents.train`` flag is not ``--field`` (``--room NAME``:
rooms are ``--room`` in every tool, training presets ``--preset``)."""


@dataclass(frozen=True)
class TrainConfig:
    """A training run: which agent, which room, the networks, the learner, the actors and the budget."""

    agent: AgentKind = "lstm"
    """Agent kind; ``question_only`` sees zeroed frames (the mask is applied in the model's input path)."""
    env_preset: str = "paper"
    """Name of the room preset in :data:`env.config.PRESETS`."""
    questions: bool = True
    """Wrap the room in QuestionWrapper: rollouts keep each episode's question and answer, never shown to the policy."""
    net: NetConfig = field(default_factory=NetConfig)
    """Sizes of the agent's networks."""
    impala: ImpalaConfig = field(default_factory=ImpalaConfig)
    """The learner's hyper-parameters."""
    actor: ActorConfig = field(default_factory=ActorConfig)
    """The actor processes."""
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    """The predictive agents' simulation network and its overshoots (``cpca`` and ``simcore``)."""
    cpca: CpcConfig = field(default_factory=CpcConfig)
    """The CPC|A discriminator and its negatives (``cpca``)."""
    simcore: SimCoreConfig = field(default_factory=SimCoreConfig)
    """SimCore's ConvDRAW and GECO (``simcore``)."""
    probe: ProbeConfig = field(default_factory=ProbeConfig)
    """The QA probe, trained online whenever ``questions`` is set."""
    auxiliary: AuxiliaryConfig = field(default_factory=AuxiliaryConfig)
    """Weights of the auxiliary losses and the steps the QA loss is evaluated on."""
    total_frames: int = 1_000_000_000
    """Stop once the learner has consumed this many frames (T x B per update)."""
    checkpoint_every_seconds: float = 180.0
    """Wall-clock seconds between checkpoints (one is also written at the end)."""
    seed: int = 0
    """Seed of the model's initialisation, the learner and (offset per env) the actors' rooms."""
    out_dir: str = "runs/default"
    """Run folder: metrics.jsonl, TensorBoard events, checkpoints/."""
    learner_threads: int = 1
    """torch threads of the learner process (the actors use one each)."""
    device: str = "cpu"
    """The learner's torch device: ``cpu``, ``cuda`` (``cuda:N``), or ``auto`` (CUDA when available, else CPU);
    the actors act on CPU either way."""
    encoder_init: str | None = None
    """Not in the paper: a safetensors file of a perceiving encoder's weights (``encoder.*``,
    ``embedding_norm.*``) loaded into the agent after it is built, before training (and into the ``untrained``
    reader of the post-hoc probe, which is the run's initial weights); None: the seed's random weights."""
    freeze_encoder: bool = False
    """Not in the paper: keep the encoder and its embedding LayerNorm out of Adam, so that only the core, the heads
    and the auxiliary losses train (with ``encoder_init``: every agent perceives alike and the probes compare what
    each core keeps of it)."""

    def __post_init__(self) -> None:
        if self.agent not in AGENT_KINDS:
            raise ValueError(f"TrainConfig.agent must be one of {AGENT_KINDS}, got {self.agent!r}")
        if self.env_preset not in ENV_PRESETS:
            raise ValueError(f"unknown env preset {self.env_preset!r}; choose one of {sorted(ENV_PRESETS)}")
        envs = self.actor.num_actors * self.actor.envs_per_actor
        if self.actor.num_buffers < self.impala.batch_size + envs:
            raise ValueError(
                f"ActorConfig.num_buffers ({self.actor.num_buffers}) must be at least batch_size + num_actors * "
                f"envs_per_actor ({self.impala.batch_size} + {envs}), or actors and learner can deadlock"
            )
        if self.total_frames < 0 or self.checkpoint_every_seconds <= 0 or self.learner_threads < 1:
            raise ValueError("total_frames must be >= 0, checkpoint_every_seconds > 0, learner_threads >= 1")
        if self.encoder_init is not None and not self.encoder_init.endswith(".safetensors"):
            raise ValueError(f"TrainConfig.encoder_init must name a .safetensors file, got {self.encoder_init!r}")
        if self.device not in ("cpu", "cuda", "auto") and not re.fullmatch(r"cuda:\d+", self.device):
            raise ValueError(f"TrainConfig.device must be cpu, cuda, cuda:N or auto, got {self.device!r}")
        if self.agent == "nosg" and not self.questions:
            raise ValueError("the nosg agent is trained by the QA loss: it needs questions=True")
        self._derive_head_configs()

    def _derive_head_configs(self) -> None:
        """Set the :data:`DERIVED_FIELDS`: the heads read the agent's state, its embeddings and the room's frames."""
        env_cfg = ENV_PRESETS[self.env_preset]
        net = self.net
        simulation = replace(self.simulation, num_actions=NUM_ACTIONS, layers=net.lstm_layers, hidden=net.lstm_size)
        derived = {
            "simulation": simulation,
            "cpca": replace(self.cpca, state_dim=simulation.hidden, embedding_dim=net.embedding_size),
            "simcore": replace(
                self.simcore, state_dim=simulation.hidden, frame_height=env_cfg.height, frame_width=env_cfg.width
            ),
            "probe": replace(
                self.probe,
                vocab_size=len(vocabulary(QuestionConfig.for_env(env_cfg).count_values)),
                pad_id=0,
                max_question_tokens=MAX_QUESTION_TOKENS,
                decoder_layers=net.lstm_layers,
                decoder_hidden=net.lstm_size,
                stop_gradient=self.agent != "nosg",
            ),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field (nested sections as dicts)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """The config of :meth:`to_dict` (lists accepted for tuples); unknown fields raise a ``ValueError``."""
        return _from_dict(cls, d)


PRESETS: dict[str, TrainConfig] = {
    # The paper's Appendix A.  Values the table does not give are marked "not in the table".
    "paper": TrainConfig(
        env_preset="paper",  # 96x72 frames, 900-step episodes, 2-20 objects
        net=NetConfig(),  # the 6-block ResNet, 500-d embedding, 2 x 256 LSTM, 200-unit heads
        impala=ImpalaConfig(
            unroll_length=50,
            batch_size=32,  # not in the table (IMPALA's DMLab batch size)
            baseline_cost=0.5,  # not in the table (torchbeast)
            adam_eps=1e-8,  # not in the table (PyTorch's default)
            grad_norm_clip=40.0,  # not in the table (torchbeast)
        ),
        actor=ActorConfig(num_actors=8, envs_per_actor=8, num_buffers=192),  # not in the paper ("N actors")
        simulation=SimulationConfig(overshoot=16, simulations_per_trajectory=6, evaluations_per_overshoot=2),
        cpca=CpcConfig(
            hidden=512,  # the Appendix text's 512, not the table's 64 (see CpcConfig)
            num_negatives=4,  # not in the paper
            negatives="batch",  # the Appendix text: "random time points in the same batch of trajectories"
        ),
        simcore=SimCoreConfig(
            draw_steps=8,
            kappa=0.0015,
            target_downsample=1,  # full resolution
            latent_downsample=4,  # not in the table (Gregor et al. 2019's ConvDRAW): a 24x18 latent grid
            hidden_channels=64,  # not in the table
            geco_step_size=1.0,  # not in the table (see SimCoreConfig)
        ),
        probe=ProbeConfig(
            decoding_steps=12,
            mlp_hidden=(256, 256),  # the Appendix text's two layers of 256, not the table's 200 (see ProbeConfig)
        ),
        auxiliary=AuxiliaryConfig(
            cpca_cost=1.0,  # not in the paper
            simcore_cost=1.0,  # not in the paper
            simcore_normalise=True,  # not in the paper (GECO's plain Lagrangian is simcore_normalise=False)
            qa_cost=1.0,  # not in the paper
            qa_steps_per_trajectory=50,  # "loss over the episode's steps": every step of the unroll
        ),
        total_frames=1_000_000_000,  # not in the paper
        device="auto",  # the learner on a GPU where there is one
    ),
    # 2-core machines: one actor process beside the learner, the cheap conv encoder, the small room.
    "cpu": TrainConfig(
        # 48x36 frames, a 5x5 m room, 2-6 larger objects, 100-step episodes, 10 of the 50 shapes.  Runs before
        # the first (checkpoints/*_cpu) used env preset "cpu", all 50 shapes; their configs keep it.  On the
        # oracle the probe learnt the 10-way colour selections in a few thousand updates but not the 50-way shape
        # ones (docs/notes/2026-12-14-ten-shapes-probe-check.md).
        env_preset="cpu10",
        # paper: ResNet (~30 frames/s on 2 cores); conv (32, 64, 64) instead.  Not in the paper: a LayerNorm on the
        # frame embedding; without it the frame enters the core at ~0.01 per unit and the trained agents' final
        # states barely differ between rooms (docs/notes/2026-12-14-collapsed-state.md).
        net=NetConfig(encoder="conv", embedding_norm=True, embedding_relu=False),
        impala=ImpalaConfig(
            unroll_length=50,
            batch_size=32,  # not in the table; one actor's 32 unrolls, ~1.2 s per update on one core
        ),
        # Not in the paper: one core steps 32 rooms (one batched forward per step), the other learns.
        actor=ActorConfig(num_actors=1, envs_per_actor=32, num_buffers=96),
        simulation=SimulationConfig(
            overshoot=4,  # paper: 16; short horizons first (the pilot), 16 once they learn
            simulations_per_trajectory=6,
            evaluations_per_overshoot=2,
        ),
        cpca=CpcConfig(hidden=512, num_negatives=4, negatives="batch"),  # as paper (~40 ms per B=16 batch)
        simcore=SimCoreConfig(
            draw_steps=8,
            kappa=0.0015,
            target_downsample=2,  # paper: 1; frames modelled at 24x18 (lab/benchmarks/heads.py)
            latent_downsample=3,  # paper: 4; an 8x6 latent grid, ~0.3 s per B=16 batch on one core
            hidden_channels=16,  # paper: 64; the finer 12x9 grid costs twice as much
            geco_step_size=1.0,
        ),
        probe=ProbeConfig(decoding_steps=12, mlp_hidden=(256, 256)),  # as paper
        auxiliary=AuxiliaryConfig(
            cpca_cost=1.0,
            simcore_cost=1.0,
            simcore_normalise=True,
            qa_cost=1.0,
            # paper: every step, ~1 s per B=32 update on one core; 4 steps (128 states) ~0.09 s.  Question and
            # answer are fixed within an episode, so more steps of one trajectory add little supervision.
            qa_steps_per_trajectory=4,
            # Not in the paper: 12 more questions of the room per episode, asked at one step per trajectory
            # (~0.2 s per update), and the probe at Adam 1e-3 instead of the agent's 1e-4.  At 1e-4 and one
            # question per episode the online probe stayed at the question-only ceiling through every run (a
            # few thousand updates; the oracle check needs ~3e-3 and thousands of updates, README).
            qa_extra_questions=12,
            qa_learning_rate=1e-3,
        ),
        total_frames=5_000_000,  # not in the paper; about 1.5 hours at ~1,000 frames/s, ~3,000 updates
    ),
}


def _cpu_small() -> TrainConfig:
    """``cpu`` in the small room, with SimCore's loss in nats per frame.

    See docs/notes/2026-12-15-simcore-nats-per-frame.md."""
    cpu = replace(
        PRESETS["cpu"],
        # 4x4 m L-shaped room, 2-3 objects at scale 1.1, 50-step episodes, 10 shapes (env/config.py).
        env_preset="cpu10_small",
        # Not in the paper: GECO's multiplier capped at 10.  Uncapped, kappa 0.0015 is out of reach, lambda grows
        # to ~1e4 and the ConvDRAW's posterior carries the frame instead of the state (lab.diagnostics.prediction).
        simcore=replace(PRESETS["cpu"].simcore, lambda_max=10.0),
        total_frames=1_500_000,  # ~35 min at ~700 frames/s
    )
    # SimCore's Lagrangian summed over the frame's modelled values, not divided by 1 + lambda: the KL in nats plus
    # lambda times the frame's summed squared error, the units in which the paper sums its losses.  At the ``cpu``
    # weights (per value, normalised) its gradient on the state fell to 1/1,100 of the value loss's
    # (lab.diagnostics.gradients).  The cost follows this room's frame (1,296 values); it is not recomputed when
    # ``env_preset`` is overridden.
    return replace(
        cpu,
        auxiliary=replace(cpu.auxiliary, simcore_cost=float(cpu.simcore.target_values), simcore_normalise=False),
    )


PRESETS["cpu_small"] = _cpu_small()

# ``cpu_small`` in the room of ten shapes a frame tells apart, with the network checked before training: Kaiming
# initialisation, standardised pixels, no ReLU before the embedding's LayerNorm, forget-gate bias 1 (NetConfig's
# defaults), and a pooled conv head (global average and max), so that an object reads the same wherever it is in
# view.  On single frames this encoder reads shape at the ceiling lab.diagnostics.perception measures.
PRESETS["cpu_distinct"] = replace(
    PRESETS["cpu_small"],
    env_preset="distinct_small",
    net=replace(PRESETS["cpu_small"].net, conv_head="pool"),
)


# ``cpu_distinct`` with the one change that issue 31's offline runs found keeps SimCore's state from forgetting faster
# than random weights (docs/results/simcore_memory): the core's forget-gate bias at 3 (sigmoid(3) = 0.95 of the cell
# kept a step).  At 1, 400 SimCore updates lowered layer 0's mean forget gate from 0.72 to 0.64 and every variant
# tried (overshoot 16, GECO cap 100 or lambda 1, a spatial conditioning map, the ConvDRAW's own Adam group) read
# objects last seen 5+ steps ago 5-10 points worse than the frozen network; at 3 the gate stays at 0.93 and
# SimCore's state beats the frozen network of the same bias, paired over rooms: colour 5+ +3.9 points [+0.5, +7.5],
# all questions 5+ +2.2 [+0.8, +3.6] (bias 3 alone, ``sc400_fb3``; a second seed +2.7 [-1.6, +6.7] and +0.8
# [-1.1, +2.5]); the combination of the other changes with bias
# 3 was no better (+1.6 [+0.2, +3.1]), so they are left out to keep the comparison with ``cpu_distinct`` to one
# change.  Not yet trained with RL, and the later offline runs weaken the case for it: a third seed reversed the
# gain (colour 5+ -4.2 [-8.0, -0.3]; the three seeds pooled +1.0 [-1.1, +3.1]), and with this preset's own head
# (GECO capped at 10, nats per frame; the runs above used the offline default ``cpu`` head, uncapped) seed 0 gained
# +0.8 points on colour 5+ (docs/notes/2026-12-24-forget-bias-seeds.md).
PRESETS["cpu_distinct_memory"] = replace(
    PRESETS["cpu_distinct"],
    net=replace(PRESETS["cpu_distinct"].net, core_forget_bias=3.0),
)


# ``cpu_distinct_memory`` with a likelihood that must model the objects, and the paper's overshoot of 16 (issue 31,
# round 4, docs/results/simcore_memory items 20-28): SimCore's squared error on coloured pixels (chroma >= 0.15, from
# the frame alone; ~3% of the pixels, 71% of the object pixels, no false positive) counts 11 times a grey pixel's
# (``simcore.chroma_weight``).  Offline, with exactly this head and 400 SimCore updates, the detached state reads
# colour on objects last seen 5+ steps ago better than the frozen network of the same bias and seed, paired over
# rooms, three seeds pooled: +7.2 points [+5.1, +9.4] (all questions 5+ +2.9 [+2.1, +3.8]; shape level); the
# unweighted head at overshoot 16 gains +1.5 [-2.4, +5.3] (docs/notes/2026-12-24-object-weighted-simcore.md).  The
# weight gains as much at overshoot 4 (one seed); 16 is kept as the paper's and as tested over three seeds.  CPC|A
# shares the simulation network, so it predicts 16 steps ahead here too (untested offline).  Trained with RL (SimCore
# seed 0, 3M frames), its state reads seen colour above the untrained network's, paired on its episodes
# (docs/results/cpu_distinct_objects, docs/notes/2026-12-24-objects-preset-rl.md); shape stays below it.
PRESETS["cpu_distinct_objects"] = replace(
    PRESETS["cpu_distinct_memory"],
    simulation=replace(PRESETS["cpu_distinct_memory"].simulation, overshoot=16),
    simcore=replace(PRESETS["cpu_distinct_memory"].simcore, chroma_weight=10.0),
)


# ``cpu_distinct_objects`` with a perceiving encoder given and kept fixed (issue 31, perception first,
# docs/notes/2026-12-25-perception-first.md).  Not in the paper, which trains the encoder end to end: no loss tried
# teaches this encoder shape in an RL run's budget (docs/notes/2026-12-25-shape-search-pixel-losses.md), so every
# agent's probe read shape at random weights' level and the paper's question, what each core keeps of what it sees,
# could not be asked.  The encoder here was taught the colour and shape of the most visible object by privileged
# labels (500 updates on the scripted explorer's frames, lab.diagnostics.encoder_pretrain; held-out colour 0.96,
# shape 0.79) and exported by lab/experiments/perception_first/export_encoder.py.  Offline, on that frozen encoder,
# SimCore's loss (this preset's head) trained the core to hold objects last seen 5+ steps ago better than the same
# core at its initial weights, paired over rooms, three seeds pooled: colour +9.4 points [+7.0, +11.9], shape +1.7
# [-0.9, +4.1] (seed 0 +6.2, seeds 1-2 -1.0, -0.5); CPC|A, two seeds, -1.2 and -2.0 (1,500 updates;
# docs/results/simcore_memory/paired.json).  Trained with RL (SimCore seed 0, 1M frames) its core forgot faster
# than the untrained one on its episodes (docs/results/cpu_distinct_perceiving).  Every agent kind (LSTM, CPC|A,
# No-SG, question-only) trains from the same encoder, so the comparison between them is of their cores.
PRESETS["cpu_distinct_perceiving"] = replace(
    PRESETS["cpu_distinct_objects"],
    encoder_init="checkpoints/encoders/distinct_small_pre500.safetensors",
    freeze_encoder=True,
)


def preset(name: str, **overrides: Any) -> TrainConfig:
    """A named preset with top-level fields replaced; unknown names raise a ``ValueError``."""
    if name not in PRESETS:
        raise ValueError(f"unknown training preset {name!r}; choose one of {sorted(PRESETS)}")
    return replace(PRESETS[name], **overrides)


def _from_dict(cls: type, d: Any) -> Any:
    if not isinstance(d, dict):
        raise ValueError(f"{cls.__name__} must be a JSON object, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls) if f.init}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {unknown}; known: {sorted(known)}")
    if cls is NetConfig:  # a config saved before a field existed meant the network as it was then
        d = {**LEGACY_NET_FIELDS, **d}
    kwargs = {}
    for name, value in d.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            value = _from_dict(hint, value)
        elif typing.get_origin(hint) is tuple:
            if not isinstance(value, list | tuple):
                raise ValueError(f"{cls.__name__}.{name} must be a list, got {value!r}")
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)

"""Typed configuration of training (paper, Appendix A "Network architectures and Training setup" and its table).

One frozen dataclass per component: :class:`ImpalaConfig` (the learner),
:class:`ActorConfig` (the actor processes) and :class:`TrainConfig` (a whole run, holding
the :class:`~agents.nets.NetConfig` of the agent).  The two presets, ``paper`` and
``cpu``, sit side by side in :data:`PRESETS`; a comment marks every value that is not the
paper's table (or that the table does not give).  :func:`add_arguments` and
:func:`apply_arguments` turn every leaf field into a ``--section.field`` command-line flag
whose help is the field's docstring.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import typing
from dataclasses import asdict, dataclass, field, fields, replace
from functools import cache
from typing import Any, Literal

from agents.nets import NetConfig
from env.config import PRESETS as ENV_PRESETS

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
    """The actor processes (monobeast / Sample Factory style) and their shared-memory rollout buffers."""

    num_actors: int = 2
    """Actor processes, each stepping its own envs with batched inference over them."""
    envs_per_actor: int = 8
    """Environments stepped by each actor; one forward pass serves all of them."""
    num_buffers: int = 64
    """Shared-memory rollout slots of one env's unroll each; at least batch_size + num_actors * envs_per_actor."""
    batch_timeout_seconds: float = 300.0
    """Longest wait for a batch before the learner gives up on its actors (a clear error, not a hang)."""

    def __post_init__(self) -> None:
        for name in ("num_actors", "envs_per_actor", "num_buffers"):
            if getattr(self, name) < 1:
                raise ValueError(f"ActorConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_timeout_seconds <= 0:
            raise ValueError(f"ActorConfig.batch_timeout_seconds must be > 0, got {self.batch_timeout_seconds}")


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
        total_frames=1_000_000_000,  # not in the paper
    ),
    # 2-core machines: one actor process beside the learner, the cheap conv encoder, the small room.
    "cpu": TrainConfig(
        env_preset="cpu",  # 48x36 frames, a 5x5 m room, 2-6 larger objects, 100-step episodes
        net=NetConfig(encoder="conv"),  # paper: ResNet (~30 frames/s on 2 cores); conv (32, 64, 64) instead
        impala=ImpalaConfig(
            unroll_length=50,
            batch_size=32,  # not in the table; one actor's 32 unrolls, ~1.2 s per update on one core
        ),
        # Not in the paper: one core steps 32 rooms (one batched forward per step), the other learns.
        actor=ActorConfig(num_actors=1, envs_per_actor=32, num_buffers=96),
        total_frames=5_000_000,  # not in the paper; about 1.5 hours at ~1,000 frames/s, ~3,000 updates
    ),
}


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


# ----------------------------------------------------------------------------- command line
@cache
def field_docs(cls: type) -> dict[str, str]:
    """The one-line docstring under each field of a dataclass, read from its source."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                docs[node.target.id] = str(after.value.value).strip()
    return docs


def _leaf_fields(cls: type, prefix: str = "") -> list[tuple[str, Any, str]]:
    """(dotted name, type hint, docstring) of every non-dataclass field, nested sections flattened."""
    hints, docs, out = typing.get_type_hints(cls), field_docs(cls), []
    for f in fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out += _leaf_fields(hint, f"{prefix}{f.name}.")
        else:
            out.append((prefix + f.name, hint, docs.get(f.name, "")))
    return out


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def add_arguments(parser: argparse.ArgumentParser, skip: tuple[str, ...] = ()) -> None:
    """Add a ``--section.field`` flag per leaf field of :class:`TrainConfig` but ``skip``; unset flags stay None."""
    group = parser.add_argument_group("config fields (default: the preset's value)")
    for name, hint, doc in _leaf_fields(TrainConfig):
        if name in skip:
            continue
        kwargs: dict[str, Any] = {"default": None, "help": doc.replace("%", "%%")}
        if typing.get_origin(hint) is Literal:
            kwargs["choices"] = typing.get_args(hint)
        elif typing.get_origin(hint) is tuple:
            kwargs.update(nargs="+", type=typing.get_args(hint)[0])
        else:
            kwargs["type"] = _parse_bool if hint is bool else hint
        group.add_argument(f"--{name}", dest=f"cfg.{name}", metavar=name.split(".")[-1].upper(), **kwargs)


def apply_arguments(cfg: TrainConfig, args: argparse.Namespace) -> TrainConfig:
    """``cfg`` with every flag of :func:`add_arguments` that was given replaced."""
    data = cfg.to_dict()
    for key, value in vars(args).items():
        if key.startswith("cfg.") and value is not None:
            *sections, name = key[len("cfg.") :].split(".")
            target = data
            for section in sections:
                target = target[section]
            target[name] = list(value) if isinstance(value, list) else value
    return TrainConfig.from_dict(data)

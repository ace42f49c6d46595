"""The agents a server's sessions run and the QA probes that read their state (paper, Section 4).

Agents are built at start-up and shared by every session: each :class:`InspectedAgent` holds
the acting network (from a checkpoint, or untrained from the preset's config), a QA probe on
its LSTM state (the checkpoint's trained probe where it has one), the room config and the
question vocabulary.  Inference only, under ``torch.inference_mode``; the modules are never
changed after loading, so session threads may call them at once.

:func:`load_agents` builds the server's registry: the main agent (``--checkpoint`` or
``--agent``) first, then the agents of compare mode (``--compare``, else every exported agent
under ``checkpoints/``, else untrained ``lstm``, ``cpca`` and ``simcore`` agents).  Sessions
pick an agent by its registry name only, so no request can make the server read a path.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from agents.auxiliary import SimCoreAuxLoss, make_auxiliary_losses
from agents.checkpoint import MODEL_FILE, CheckpointError
from agents.config import AGENT_KINDS
from agents.config import preset as train_preset
from agents.loading import load_agent, load_simcore_head
from agents.nets import CoreState, LSTMAgent, make_agent
from agents.probe import QAProbe
from agents.probing.saved_probe import load_probe
from agents.probing.served import LevelAnswers, served_probabilities
from agents.probing.temperature import Temperatures, online_temperatures, posthoc_temperatures, question_level
from app.accuracy import POSTHOC_DIR, Accuracy, online_accuracy, posthoc_accuracy
from app.settings import ServerSettings
from env.config import EnvConfig
from env.config import preset as env_preset
from env.questions.config import QuestionConfig
from env.questions.vocab import Vocabulary, vocabulary

log = logging.getLogger(__name__)
DEFAULT_COMPARE_KINDS = ("lstm", "cpca", "simcore")
"""Untrained agents offered for compare mode while no exported agent exists."""
ProbeKind = Literal["online", "posthoc"]
PROBE_KINDS: tuple[ProbeKind, ...] = ("online", "posthoc")
"""The probe trained beside the agent, and one trained after it on its frozen states (where there is one)."""


@dataclass
class InspectedAgent:
    """The shared, read-only models of one agent of a server."""

    kind: str
    """Agent kind (``lstm``, ``simcore``, ...)."""
    model: LSTMAgent
    """The acting network."""
    probe: QAProbe
    """The QA decoder reading ``model``'s recurrent state."""
    env_config: EnvConfig
    """The room the agent acts in."""
    qcfg: QuestionConfig
    """Question settings of that room (near/far distances, counts)."""
    vocab: Vocabulary
    """Question words and answers, shared with the probe."""
    trained: bool
    """True when the agent's weights came from a checkpoint."""
    probe_trained: bool
    """True when the probe's weights came from a checkpoint."""
    source: str
    """Where the weights came from, for people: "untrained (cpu preset)" or "checkpoint <name>" (never a path)."""
    name: str = ""
    """Name in the server's registry (``GET /api/agents``); the kind when left empty."""
    folder: Path | None = None
    """The checkpoint folder (server side only: no reply carries it)."""
    accuracy: Accuracy | None = None
    """The online probe's measured accuracy (:mod:`app.accuracy`); read from ``folder`` when left None."""
    posthoc_probe: QAProbe | None = None
    """A probe trained post hoc on the frozen agent's states, where the checkpoint has one."""
    posthoc: Accuracy | None = None
    """Its measured accuracy."""
    temperatures: Temperatures = field(default_factory=Temperatures)
    """The online probe's temperatures (:mod:`agents.probing.temperature`): its logits are divided by the one of
    the question's level."""
    posthoc_temperatures: Temperatures = field(default_factory=Temperatures)
    """The post-hoc probe's."""
    generative: SimCoreAuxLoss | None = None
    """A SimCore agent's generative model (simulation network + ConvDRAW), which the imagination view draws from;
    None for agents without one (or an export that keeps no ``head.safetensors``)."""
    answer_sets: LevelAnswers = field(init=False, repr=False)
    """The answers a question of each level can have in the agent's rooms (the served softmax's masks)."""
    _answer_ids: torch.Tensor = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.name = self.name or self.kind
        self.answer_sets = LevelAnswers(self.vocab, self.qcfg)
        self._answer_ids = self.answer_sets.columns
        if self.accuracy is None:
            folder = self.folder if self.probe_trained else None
            self.accuracy = online_accuracy(folder, self.qcfg, self.temperatures)

    def probe_for(self, kind: ProbeKind = "online") -> QAProbe:
        """The probe of ``kind``; ``ValueError`` for a post-hoc probe the agent does not have."""
        if kind == "online":
            return self.probe
        if kind == "posthoc" and self.posthoc_probe is not None:
            return self.posthoc_probe
        raise ValueError(f"agent {self.name!r} has no {kind} probe; choose one of {', '.join(self.probe_kinds)}")

    def temperatures_for(self, kind: ProbeKind = "online") -> Temperatures:
        """The temperatures the probe of ``kind`` answers at (all 1: not calibrated)."""
        self.probe_for(kind)  # the same error for a probe the agent does not have
        return self.temperatures if kind == "online" else self.posthoc_temperatures

    def question_levels(self, question_ids: torch.Tensor) -> list[str | None]:
        """The template level each question ``[Q, tokens]`` reads as (None: no template question)."""
        return [question_level(self.vocab.decode(row.tolist())) for row in question_ids]

    def level_answers(self, level: str | None) -> torch.Tensor:
        """``[answers]`` bool: the answers a question of ``level`` can have in this agent's rooms (every answer for
        no template question): the answers of the episode sampler's balanced distribution of the level."""
        return self.answer_sets.allowed(level)

    def served_probabilities(self, logits: torch.Tensor, levels: list[str | None], kind: ProbeKind = "online"):
        """What the page's bars show for answer logits ``[Q, answers]`` of questions of ``levels``: the softmax of the
        logits divided by each question's level's temperature, over the answers its level can have where the
        probe's calibration says so (:attr:`agents.probing.temperature.Temperatures.answer_mask`), else over all:
        :func:`agents.probing.served.served_probabilities`, which ``agents.evaluate`` and ``agents.probe calibrate``
        score too."""
        return served_probabilities(logits, levels, self.temperatures_for(kind), self.answer_sets)

    @property
    def probe_kinds(self) -> tuple[ProbeKind, ...]:
        return PROBE_KINDS if self.posthoc_probe is not None else ("online",)

    @torch.inference_mode()
    def answer(
        self, state: CoreState, question_ids: np.ndarray, k: int = 5, probe: ProbeKind = "online"
    ) -> list[tuple[str, float]]:
        """Top-``k`` (answer, probability) for one question on a state ``[layers, 1, hidden]``.

        The probe's softmax is over the answer entries (:meth:`served_probabilities`: at its level's temperature,
        and over the level's own answers where its calibration masks).
        """
        probs = self.answer_probabilities(state, np.asarray(question_ids).reshape(1, -1), probe)[0]
        top = torch.topk(probs, min(k, len(probs)))
        return [(self.vocab.answers[int(i)], float(p)) for p, i in zip(top.values, top.indices, strict=True)]

    @torch.inference_mode()
    def answer_probabilities_of_states(
        self, state: CoreState, question_ids: np.ndarray, probe: ProbeKind = "online"
    ) -> torch.Tensor:
        """Each answer's probability ``[B, answers]`` for one question ``[tokens]`` on B states ``[layers, B,
        hidden]`` (as :meth:`answer_probabilities`, batched over states instead of questions)."""
        q = torch.as_tensor(np.asarray(question_ids), dtype=torch.long).view(1, -1)
        batch = state.h.shape[1]
        logits = self.probe_for(probe)((state.h.contiguous(), state.c.contiguous()), q.expand(batch, -1))  # [B, V]
        # What the page's bars show (the level's temperature and answer mask), for each state.
        return self.served_probabilities(logits[:, self._answer_ids], self.question_levels(q) * batch, probe)

    @torch.inference_mode()
    def answer_probabilities(self, state: CoreState, question_ids: np.ndarray, probe: ProbeKind = "online"):
        """Each answer's probability ``[Q, answers]`` for ``Q`` questions ``[Q, tokens]`` on one state, in one pass:
        the softmax of the probe's answer logits divided by the temperature of the question's level (its calibration
        on held-out rooms)."""
        q = torch.as_tensor(question_ids, dtype=torch.long).view(len(question_ids), -1)
        logits = self.answer_logits(state, q, probe)  # [Q, answers]
        t = self.temperatures_for(probe)
        if not (t.levels or t.answer_mask):  # one temperature: no need to read the questions' levels
            return torch.softmax(logits / t.default, dim=-1)
        return self.served_probabilities(logits, self.question_levels(q), probe)

    @torch.inference_mode()
    def answer_logits(self, state: CoreState, question_ids: np.ndarray | torch.Tensor, probe: ProbeKind = "online"):
        """The probe's logits ``[Q, answers]`` of the answer entries (in ``vocab.answers``' order) for ``Q``
        questions on one state, before any temperature."""
        q = torch.as_tensor(question_ids, dtype=torch.long).view(len(question_ids), -1)
        h = state.h.expand(-1, len(q), -1).contiguous()  # [layers, Q, hidden]
        c = state.c.expand(-1, len(q), -1).contiguous()
        return self.probe_for(probe)((h, c), q)[:, self._answer_ids]  # [Q, V] -> [Q, answers]

    @torch.inference_mode()
    def probabilities_over_states(
        self, states: list[CoreState], question_ids: np.ndarray, probe: ProbeKind = "online"
    ) -> torch.Tensor:
        """Each answer's probability ``[N, answers]`` for one question on ``N`` states (each ``[layers, 1, hidden]``),
        in one pass, as :meth:`answer_probabilities` gives them one state at a time."""
        q = torch.as_tensor(np.asarray(question_ids), dtype=torch.long).view(1, -1).expand(len(states), -1)
        h = torch.cat([s.h for s in states], dim=1)  # [layers, N, hidden]
        c = torch.cat([s.c for s in states], dim=1)
        logits = self.probe_for(probe)((h, c), q.contiguous())[:, self._answer_ids]  # [N, answers]
        return self.served_probabilities(logits, self.question_levels(q[:1]) * len(states), probe)

    def describe(self) -> dict[str, object]:
        """A JSON summary for the API and the page (names only: no path on the server's disk)."""
        accuracy = self.accuracy.describe()
        posthoc = None if self.posthoc is None else {**self.posthoc.describe(), **self.posthoc_temperatures.to_json()}
        return {
            "name": self.name,
            "kind": self.kind,
            "trained": self.trained,
            "probe_trained": self.probe_trained,
            "untrained": not self.trained,
            "source": self.source,
            "frame": [self.env_config.width, self.env_config.height],
            "episode_steps": self.env_config.episode_steps,
            "room": room_id(self.env_config),
            "shapes": len(self.env_config.shape_kinds),
            "probe_accuracy": accuracy["probe_accuracy"],
            "question_only": accuracy["question_only"],
            "accuracy_n": accuracy["n"],
            "accuracy_source": accuracy["source"],
            **self.temperatures.to_json(),
            "calibration": accuracy["calibration"],
            "calibration_source": accuracy["calibration_source"],
            "by_recency": accuracy["by_recency"],
            "by_recency_source": accuracy["by_recency_source"],
            "probes": list(self.probe_kinds),
            "posthoc": posthoc,
            "imagination": self.generative is not None,
        }


def room_id(env_cfg: EnvConfig) -> str:
    """A short stable id of a room config (agents with the same id act in the same rooms)."""
    text = json.dumps(env_cfg.to_dict(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def _finish(kind: str, model: LSTMAgent, probe: QAProbe, env_cfg: EnvConfig, **flags: object) -> InspectedAgent:
    model.eval()
    probe.eval()
    qcfg = QuestionConfig.for_env(env_cfg)
    return InspectedAgent(
        kind=kind,
        model=model,
        probe=probe,
        env_config=env_cfg,
        qcfg=qcfg,
        vocab=vocabulary(qcfg.count_values),
        **flags,  # type: ignore[arg-type]
    )


def untrained_agent(
    kind: str, preset: str, seed: int | None = None, name: str = "", room: str | None = None
) -> InspectedAgent:
    """An untrained agent of ``kind`` with the network and probe of the training ``preset``, in the ``room`` preset
    (default: the training preset's room), with an untrained probe (seeded when ``seed``)."""
    if kind not in AGENT_KINDS:
        raise ValueError(f"unknown agent kind {kind!r}; choose one of {', '.join(AGENT_KINDS)}")
    cfg = train_preset(preset)
    if room is not None:  # the derived fields (the probe's vocabulary, SimCore's frame size) follow the room
        cfg = replace(cfg, env_preset=room)
    env_cfg = env_preset(cfg.env_preset)
    if seed is not None:
        torch.manual_seed(seed)
    model = make_agent(kind, cfg.net, env_cfg.height, env_cfg.width)  # type: ignore[arg-type]
    probe = QAProbe(cfg.probe)  # the preset's probe, sized for its vocabulary and the agent's LSTM
    generative = make_auxiliary_losses(cfg, model)[0].eval() if kind == "simcore" else None
    return _finish(
        kind,
        model,
        probe,
        env_cfg,
        trained=False,
        probe_trained=False,
        source=f"untrained ({preset} preset)",
        name=name,
        generative=generative,
    )


def checkpoint_agent(path: str | Path, name: str = "") -> InspectedAgent:
    """The agent of a checkpoint (a training checkpoint or an exported folder); :class:`CheckpointError` if unusable.

    The probe's weights are the checkpoint's ``probe_state`` (an export's ``probe.safetensors`` or a
    training checkpoint's QA loss state) when it has one; otherwise the probe is untrained and
    ``probe_trained`` is False.  Each trained probe answers at its temperature where one was fitted
    (:mod:`agents.probing.temperature`), else at 1.  Everything is read through safetensors and JSON only
    (:func:`agents.loading.load_agent`).
    """
    loaded = load_agent(path, probe="any")
    assert loaded.probe is not None
    folder = Path(loaded.checkpoint.folder)
    posthoc, posthoc_probe, posthoc_t = None, None, Temperatures()
    if (folder / POSTHOC_DIR).is_dir():  # ``agents.probe run --out <checkpoint>/posthoc`` saved one here
        posthoc_probe = load_probe(folder / POSTHOC_DIR)
        posthoc_t = posthoc_temperatures(folder / POSTHOC_DIR)
        posthoc = posthoc_accuracy(folder / POSTHOC_DIR, QuestionConfig.for_env(loaded.env_cfg), posthoc_t)
    return _finish(
        loaded.checkpoint.config.agent,
        loaded.model,
        loaded.probe,
        loaded.env_cfg,
        trained=True,
        probe_trained=loaded.probe_trained,
        source=f"checkpoint {checkpoint_name(folder)}",
        name=name or checkpoint_name(folder),
        folder=folder,
        posthoc_probe=posthoc_probe,
        posthoc=posthoc,
        temperatures=online_temperatures(folder) if loaded.probe_trained else Temperatures(),
        posthoc_temperatures=posthoc_t,
        generative=load_simcore_head(loaded),
    )


def checkpoint_name(folder: Path) -> str:
    """A registry name for a checkpoint folder: its name, or ``<run>@<updates>`` for a run's numbered checkpoint."""
    folder = Path(folder)
    if folder.name.isdigit() and folder.parent.name == "checkpoints":
        return f"{folder.parent.parent.name}@{int(folder.name)}"
    return folder.name


def load_inspected_agent(settings: ServerSettings) -> InspectedAgent:
    """The main agent: the checkpoint's, or an untrained one of the preset (seeded by ``settings.seed``)."""
    if settings.checkpoint is not None:
        return checkpoint_agent(settings.checkpoint)
    return untrained_agent(settings.agent, settings.preset, settings.seed, room=settings.room)


def exported_agents(folder: str | Path) -> list[Path]:
    """The agent folders directly under ``folder`` (each with a ``model.safetensors``), sorted by name."""
    root = Path(folder)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / MODEL_FILE).is_file())


def load_agents(settings: ServerSettings) -> dict[str, InspectedAgent]:
    """The registry of a server, name -> agent: the main agent first, then the compare-mode agents.

    Compare agents are ``settings.compare`` (agent kinds, untrained, or checkpoint paths), else
    every exported agent under ``settings.checkpoints_dir``, else :data:`DEFAULT_COMPARE_KINDS`
    untrained.  An agent already in the registry under the same name is not loaded twice.  Raises
    :class:`CheckpointError` naming the path for a checkpoint that cannot be used, except for an export
    found under ``checkpoints_dir``: a broken one is skipped with a warning (one bad folder must not stop
    the server).
    """
    main = load_inspected_agent(settings)
    registry = {main.name: main}
    discovered = not settings.compare
    specs: list[str | Path] = list(settings.compare) or list(exported_agents(settings.checkpoints_dir))
    if not specs:
        specs = list(DEFAULT_COMPARE_KINDS)
    for i, spec in enumerate(specs, start=1):
        if isinstance(spec, str) and spec in AGENT_KINDS:
            if spec in registry:
                continue
            # Offset seeds: untrained agents of different kinds must not share their initial weights.
            seed = None if settings.seed is None else settings.seed + i
            agent = untrained_agent(spec, settings.preset, seed, room=settings.room)
        else:
            if not Path(spec).exists():
                raise CheckpointError(
                    f"compare agent {str(spec)!r} is neither an agent kind ({', '.join(AGENT_KINDS)}) "
                    "nor an existing checkpoint folder or model.safetensors file"
                )
            try:
                agent = checkpoint_agent(spec)
            except CheckpointError as e:
                if not discovered:
                    raise
                log.warning("skipping the export %s for compare mode: %s", spec, e)
                continue
            if os.path.realpath(agent.folder) in {os.path.realpath(a.folder) for a in registry.values() if a.folder}:
                continue  # the main agent's own checkpoint, named by another path
        name, n = agent.name, 2
        while agent.name in registry:
            agent.name, n = f"{name}-{n}", n + 1
        registry[agent.name] = agent
    return registry

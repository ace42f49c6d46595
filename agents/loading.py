"""One loader of trained agents for every consumer: evaluation, the post-hoc probe, the diagnostics and the app.

:func:`load_agent` reads a checkpoint (a training checkpoint folder, its ``model.safetensors``, a run
folder or an exported serving folder) through :func:`agents.checkpoint.load_checkpoint`, builds the
agent its config names, loads its weights and, when asked, the QA probe trained online beside it.
Anything that does not fit raises :class:`~agents.checkpoint.CheckpointError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from agents.auxiliary import SimCoreAuxLoss, make_auxiliary_losses
from agents.checkpoint import (
    HEAD_FILE,
    PREDICTIVE_AGENTS,
    PROBE_FILE,
    STATE_FILE,
    Checkpoint,
    CheckpointError,
    load_checkpoint,
)
from agents.config import TrainConfig
from agents.nets import LSTMAgent, freeze_encoder, load_encoder, make_agent
from agents.probe import QAProbe
from env.config import EnvConfig
from env.questions.config import QuestionConfig
from env.questions.vocab import vocabulary

ProbeLoading = Literal["none", "trained", "any"]
"""``"none"``: no probe; ``"trained"``: the checkpoint's trained probe, a :class:`CheckpointError` where it has
none; ``"any"``: the trained probe where the checkpoint has one, else an untrained probe of the run's config."""


@dataclass
class LoadedAgent:
    """An agent's acting network, its QA probe when asked for, and the checkpoint they came from."""

    model: LSTMAgent
    """The agent, in eval mode."""
    env_cfg: EnvConfig
    """The room it was trained in."""
    checkpoint: Checkpoint
    """Everything read from the checkpoint folder."""
    probe: QAProbe | None = None
    """The QA probe on the agent's state, in eval mode; None when loaded with ``probe="none"``."""
    probe_trained: bool = False
    """True when ``probe``'s weights came from the checkpoint."""


def initial_agent(cfg: TrainConfig, env_cfg: EnvConfig) -> LSTMAgent:
    """The network a run of ``cfg`` starts from: ``torch.manual_seed(cfg.seed)``, :func:`make_agent`, then the
    weights of ``cfg.encoder_init`` in its encoder (if set), frozen if ``cfg.freeze_encoder``.  Training
    (:func:`agents.training.train.build_run`) and the post-hoc probe's ``untrained`` reader both start here."""
    import torch

    torch.manual_seed(cfg.seed)
    model = make_agent(cfg.agent, cfg.net, env_cfg.height, env_cfg.width)
    if cfg.encoder_init is not None:
        path = Path(cfg.encoder_init)
        if not path.is_absolute() and not path.exists():  # a preset's file, kept in the repository
            path = Path(__file__).resolve().parents[1] / path
        load_encoder(model, path)
    if cfg.freeze_encoder:
        freeze_encoder(model)
    return model


def load_agent(checkpoint_path: str | Path, probe: ProbeLoading = "none") -> LoadedAgent:
    """The agent of a checkpoint and, as ``probe`` says (:data:`ProbeLoading`), its QA probe; CheckpointError if bad."""
    ckpt = load_checkpoint(checkpoint_path)
    try:
        env_cfg = EnvConfig.from_dict(ckpt.env_config)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{ckpt.folder}: unreadable env config ({e})") from e
    cfg = ckpt.config
    model = make_agent(cfg.agent, cfg.net, env_cfg.height, env_cfg.width)
    try:
        model.load_state_dict(ckpt.model_state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{ckpt.folder}: weights do not fit a {cfg.agent} agent of the run's config ({e})") from e
    model.eval()
    loaded = LoadedAgent(model, env_cfg, ckpt)
    if probe != "none":
        loaded.probe, loaded.probe_trained = _load_probe(ckpt, env_cfg, required=probe == "trained")
    return loaded


def load_simcore_head(loaded: LoadedAgent) -> SimCoreAuxLoss | None:
    """A SimCore agent's generative model (the simulation network and ConvDRAW, with GECO's state) as its run built
    it, in eval mode; None for another kind of agent or an export that keeps no head (written before heads were
    exported).  :class:`CheckpointError` where the head's weights do not fit the run's config."""
    ckpt = loaded.checkpoint
    if ckpt.config.agent != "simcore" or ckpt.head_state is None:
        return None
    head = make_auxiliary_losses(ckpt.config, loaded.model)[0]
    assert isinstance(head, SimCoreAuxLoss)
    try:
        head.load_state_dict(ckpt.head_state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{ckpt.folder / HEAD_FILE}: the SimCore head does not fit the run's config ({e})") from e
    return head.eval()


def _load_probe(ckpt: Checkpoint, env_cfg: EnvConfig, required: bool) -> tuple[QAProbe, bool]:
    """The checkpoint's QA probe and whether its weights were there (they must be when ``required``)."""
    probe_file = ckpt.folder / (PROBE_FILE if ckpt.exported else STATE_FILE)
    if required and not ckpt.config.questions:
        raise CheckpointError(f"{probe_file}: the run trained without questions, so it holds no QA probe state")
    probe_cfg = ckpt.config.probe
    expected_vocab = len(vocabulary(QuestionConfig.for_env(env_cfg).count_values))
    if probe_cfg.vocab_size != expected_vocab:
        raise CheckpointError(
            f"{ckpt.folder}: its probe has {probe_cfg.vocab_size} vocabulary entries, the room's questions "
            f"need {expected_vocab}; the checkpoint does not match this code's question suite"
        )
    probe = QAProbe(probe_cfg)
    if not ckpt.probe_state:
        if required:
            # The probe is the run's last auxiliary loss: after the predictive agents' head, else the only one.
            index = 1 if ckpt.config.agent in PREDICTIVE_AGENTS else 0
            where = "" if ckpt.exported else f" (aux/{index}/probe.*)"
            raise CheckpointError(f"{probe_file}: no QA probe state{where} in the checkpoint")
        return probe.eval(), False
    try:
        probe.load_state_dict(ckpt.probe_state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{probe_file}: weights do not fit the run's QA probe ({e})") from e
    return probe.eval(), True

"""One loader of trained agents for every consumer: evaluation, the post-hoc probe, the diagnostics and the app."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from agents.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from agents.nets import LSTMAgent, make_agent
from env.config import EnvConfig


@dataclass
class LoadedPolicy:
    """An agent's acting network and the room config of the checkpoint it came from."""

    model: LSTMAgent
    """The agent, in eval mode."""
    env_cfg: EnvConfig
    """The room it was trained in."""
    checkpoint: Checkpoint
    """Everything read from the checkpoint folder."""


def load_policy(checkpoint_path: str | Path) -> LoadedPolicy:
    """The agent of a checkpoint (training or exported folder, run folder or .safetensors); CheckpointError if bad."""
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
    return LoadedPolicy(model, env_cfg, ckpt)

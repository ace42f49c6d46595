"""A network checked before it is trained: the agent's figures at initialisation, on real frames of its room.

    python -m lab.diagnostics.health --preset cpu_distinct [--legacy] [--episodes 16] [--json]

On scripted-explorer episodes of the preset's room, at the preset's initial weights (seed 0): the frame
encoder's output (before any LayerNorm) per unit, its mean magnitude and its spread across frames, the units
that never change (dead), the spread after the LayerNorm; the gradient of the core's final state with respect
to the embedding of the frame 9, 19 and 49 steps before the last, relative to the last frame's (how far back
the memory reaches at init); the probe's initial loss against ln V (a uniform answer); the policy's entropy
against ln A.  ``--legacy`` measures the network as it was before these checks (``LEGACY_NET_FIELDS``: PyTorch's
initialisation, raw pixels, a ReLU before the LayerNorm, forget bias 0; the probe's answer layer at gain 3).
``tests/lab/diagnostics/test_health.py`` pins each figure.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from agents.config import PRESETS as TRAIN_PRESETS
from agents.config import preset as train_preset
from agents.nets import LEGACY_NET_FIELDS, make_agent
from agents.probe import QAProbe, qa_loss
from env.cli import config_arguments, parse_config
from env.config import preset as env_preset


@dataclass(frozen=True)
class HealthConfig:
    """Which network is measured, and on how many frames."""

    preset: str = "cpu_distinct"
    """Training preset whose network and room are used."""
    legacy: bool = False
    """The network as it was before the checks."""
    episodes: int = 16
    """Explorer episodes whose frames are used."""
    seed: int = 0
    """Seed of the weights and the explorer."""


def measure(preset_name: str, legacy: bool = False, episodes: int = 16, seed: int = 0) -> dict[str, Any]:
    """The figures at initialisation (module docstring) of ``preset_name``'s network, or of its legacy form."""
    from lab.diagnostics.episodes import collect_episodes

    cfg = train_preset(preset_name)
    net = replace(cfg.net, **LEGACY_NET_FIELDS) if legacy else cfg.net
    probe_cfg = replace(cfg.probe, answer_gain=0.0) if legacy else cfg.probe
    room = env_preset(cfg.env_preset)
    data = collect_episodes(room, list(range(episodes)), explorer_seed=seed, desc="frames")
    frames = torch.from_numpy(np.ascontiguousarray(data.frames.swapaxes(0, 1)))  # [T, N, H, W, 3]
    torch.manual_seed(seed)
    model = make_agent("lstm", net, room.height, room.width)
    with torch.no_grad():
        pre = model.frame_features(frames)
        post = model.encode(frames).flatten(0, 1)
    steps, batch = frames.shape[:2]
    embeddings = model.encode(frames).detach().requires_grad_(True)
    notdone = torch.ones(steps, batch, dtype=torch.bool)
    notdone[0] = False
    zeros = torch.zeros(steps, batch)
    inputs = model.core_inputs(embeddings, zeros.long(), zeros, notdone)
    final = model.core(inputs, notdone, model.initial_state(batch)).final_state
    (final.h.sum() + final.c.sum()).backward()
    norms = embeddings.grad.norm(dim=(1, 2))
    reach = {str(k): float(norms[steps - 1 - k] / norms[steps - 1]) for k in (9, 19, 49) if k < steps}
    with torch.no_grad():
        logits = model(frames, zeros.long(), zeros, notdone).logits
        entropy = float(torch.distributions.Categorical(logits=logits).entropy().mean())
    torch.manual_seed(seed)
    probe = QAProbe(probe_cfg)
    h = torch.randn(probe_cfg.decoder_layers, 256, probe_cfg.decoder_hidden).tanh()
    c = torch.randn(probe_cfg.decoder_layers, 256, probe_cfg.decoder_hidden)
    questions = torch.randint(1, probe_cfg.vocab_size, (256, 8))
    answers = torch.randint(0, probe_cfg.vocab_size, (256,))
    with torch.no_grad():
        probe_loss = float(qa_loss(probe((h, c), questions), answers))
    return {
        "preset": preset_name,
        "network": "legacy" if legacy else "checked",
        "frames": int(steps * batch),
        "embedding_mean_abs": float(pre.abs().mean()),
        "embedding_spread_across_frames": float(pre.std(0).mean()),
        "embedding_dead_units": float((pre.std(0) < 1e-6).float().mean()),
        "embedding_spread_after_norm": float(post.std(0).mean()),
        "final_state_gradient_k_steps_back": reach,
        "probe_initial_loss": probe_loss,
        "ln_V": math.log(probe_cfg.vocab_size),
        "policy_entropy": entropy,
        "ln_A": math.log(model.num_actions),
    }


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.diagnostics.health``: print the initial figures of a preset's network."""
    parser = argparse.ArgumentParser(prog="python -m lab.diagnostics.health", description=__doc__.split("\n\n")[0])
    config_arguments(parser, HealthConfig, options={"preset": {"choices": sorted(TRAIN_PRESETS)}}, title="the network")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    cfg, args = parse_config(parser, HealthConfig(), argv)
    torch.set_num_threads(1)
    result = measure(cfg.preset, cfg.legacy, cfg.episodes, cfg.seed)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    for key, value in result.items():
        print(f"{key:<36} {value:.4g}" if isinstance(value, float) else f"{key:<36} {value}")


if __name__ == "__main__":
    main()

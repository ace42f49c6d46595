"""Export an offline run's encoder as a file ``agents.train`` can start from (``--encoder-init``).

    python -m lab.experiments.perception_first.export_encoder runs/simcore_memory/pre500_frozen_fb3 \
        --out checkpoints/encoders/distinct_small_pre500.safetensors

The run's ``model.safetensors`` (a :mod:`lab.diagnostics.supervised` run, its agent under ``agent.``) gives the
encoder's and its embedding LayerNorm's weights; they are checked to load into a fresh agent of ``--preset``, and
written with what taught them as the file's metadata (the run, its command, the pretraining's held-out accuracy).
The encoder of ``pre500_frozen_fb3`` was taught colour and shape by privileged labels (500 updates,
:mod:`lab.diagnostics.encoder_pretrain`): an agent that starts from it is a deviation from the paper, which trains
its encoder end to end (docs/notes/2026-12-25-perception-first.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import safetensors.torch

from agents.config import preset
from agents.nets import ENCODER_KEYS, load_encoder, make_agent
from env.config import preset as env_preset

PREFIX = "agent."


def export(run: Path, out: Path, train_preset: str) -> dict[str, str]:
    """Write ``run``'s encoder to ``out``; returns the metadata written beside the weights."""
    weights_file = run / "model.safetensors"
    if not weights_file.is_file():
        raise FileNotFoundError(f"{weights_file}: no such file (is {run} a lab.diagnostics.supervised run folder?)")
    weights = safetensors.torch.load_file(weights_file)
    encoder = {
        k[len(PREFIX) :]: v.contiguous() for k, v in weights.items() if k[len(PREFIX) :].startswith(ENCODER_KEYS)
    }
    if not encoder:
        raise ValueError(f"{weights_file} holds no {PREFIX}encoder.* weights")
    result = json.loads((run / "result.json").read_text()) if (run / "result.json").is_file() else {}
    cfg = preset(train_preset)
    env_cfg = env_preset(cfg.env_preset)
    seen = result.get("env_config", {})
    room = dataclasses.asdict(env_cfg)
    differ = [k for k in ("width", "height", "shapes") if k in seen and json.loads(json.dumps(room[k])) != seen[k]]
    if differ:  # an encoder taught on other frames or shapes would perceive a room it never saw
        raise ValueError(f"{run} saw frames unlike preset {train_preset}'s room {cfg.env_preset!r}: {differ} differ")
    metadata = {
        "source_run": run.as_posix(),
        "command": (run / "command.txt").read_text().strip() if (run / "command.txt").is_file() else "",
        "encoder_pretrain": json.dumps(result.get("encoder_pretrain")),
        "fits_preset": train_preset,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    safetensors.torch.save_file(encoder, out, metadata=metadata)
    load_encoder(make_agent(cfg.agent, cfg.net, env_cfg.height, env_cfg.width), out)  # it fits the preset's agent
    return metadata


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a lab.diagnostics.supervised run folder (with model.safetensors)")
    p.add_argument("--out", type=Path, required=True, help="the .safetensors file to write")
    p.add_argument("--preset", default="cpu_distinct_objects", help="the training preset the encoder must fit")
    args = p.parse_args(argv)
    meta = export(args.run, args.out, args.preset)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e3:.0f} kB): encoder of {meta['source_run']}")


if __name__ == "__main__":
    main()

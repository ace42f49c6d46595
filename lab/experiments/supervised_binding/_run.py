"""A finished ``lab.diagnostics.supervised`` run, loaded back: its config, network, probe and room."""

import json
from pathlib import Path

import safetensors.torch

from env.questions import QuestionConfig
from lab.diagnostics.supervised import SupervisedConfig, build_model, build_probe


def load_run(run_dir: str | Path):
    """``(cfg, model, probe, env_cfg, qcfg)`` of the run in ``run_dir``, in eval mode."""
    run_dir = Path(run_dir)
    cfg = SupervisedConfig(**json.loads((run_dir / "result.json").read_text())["config"])
    model, env_cfg = build_model(cfg)
    model.load_state_dict(safetensors.torch.load_file(run_dir / "model.safetensors"))
    qcfg = QuestionConfig.for_env(env_cfg)
    probe = build_probe(model, qcfg, cfg)
    probe.load_state_dict(safetensors.torch.load_file(run_dir / "probe.safetensors"))
    return cfg, model.eval(), probe.eval(), env_cfg, qcfg

"""A finished ``lab.diagnostics.supervised`` run, loaded back: its config, network, probe and room."""

from pathlib import Path

import safetensors.torch

from env.questions import QuestionConfig
from lab.diagnostics.supervised import build_probe, load_network


def load_run(run_dir: str | Path):
    """``(cfg, model, probe, env_cfg, qcfg)`` of the run in ``run_dir``, in eval mode."""
    run_dir = Path(run_dir)
    cfg, model, env_cfg = load_network(run_dir)
    qcfg = QuestionConfig.for_env(env_cfg)
    probe = build_probe(model, qcfg, cfg)
    probe.load_state_dict(safetensors.torch.load_file(run_dir / "probe.safetensors"))
    return cfg, model.eval(), probe.eval(), env_cfg, qcfg

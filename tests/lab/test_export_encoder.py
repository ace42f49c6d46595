"""lab/experiments/perception_first/export_encoder.py: an offline run's encoder becomes a file training starts from."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import safetensors.torch
import torch

from agents.config import preset
from agents.nets import encoder_state, load_encoder, make_agent
from env.config import preset as env_preset
from lab.experiments.perception_first import export_encoder


def _run_folder(tmp_path: Path, shapes: list[str] | None = None) -> tuple[Path, dict[str, torch.Tensor]]:
    cfg = preset("cpu_distinct_objects")
    env_cfg = env_preset(cfg.env_preset)
    torch.manual_seed(3)
    agent = make_agent("lstm", cfg.net, env_cfg.height, env_cfg.width)
    run = tmp_path / "run"
    run.mkdir()
    safetensors.torch.save_file(
        {f"agent.{k}": v.contiguous() for k, v in agent.state_dict().items()}, run / "model.safetensors"
    )
    room = {"width": env_cfg.width, "height": env_cfg.height, "shapes": shapes or list(env_cfg.shapes)}
    result = {"env_config": room, "encoder_pretrain": {"updates": 500, "held_out": {"shape": 0.79}}}
    (run / "result.json").write_text(json.dumps(result))
    (run / "command.txt").write_text("python -m lab.diagnostics.supervised ...\n")
    return run, encoder_state(agent)


def test_the_exported_encoder_loads_into_a_fresh_agent_of_the_preset(tmp_path: Path) -> None:
    run, weights = _run_folder(tmp_path)
    out = tmp_path / "enc.safetensors"
    meta = export_encoder.export(run, out, "cpu_distinct_objects")
    assert json.loads(meta["encoder_pretrain"])["updates"] == 500 and meta["source_run"] == run.as_posix()
    cfg = preset("cpu_distinct_objects")
    env_cfg = env_preset(cfg.env_preset)
    torch.manual_seed(0)
    fresh = make_agent("simcore", cfg.net, env_cfg.height, env_cfg.width)
    assert load_encoder(fresh, out)["fits_preset"] == "cpu_distinct_objects"
    assert all(torch.equal(fresh.state_dict()[k], v) for k, v in weights.items())


def test_an_encoder_of_another_room_or_folder_is_refused(tmp_path: Path) -> None:
    run, _ = _run_folder(tmp_path, shapes=["cube"])
    with pytest.raises(ValueError, match="shapes"):
        export_encoder.export(run, tmp_path / "enc.safetensors", "cpu_distinct_objects")
    with pytest.raises(FileNotFoundError, match="model.safetensors"):
        export_encoder.export(tmp_path, tmp_path / "enc.safetensors", "cpu_distinct_objects")

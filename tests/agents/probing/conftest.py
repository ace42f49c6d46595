"""Fixtures shared by the probing tests."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from agents.checkpoint import load_checkpoint
from agents.probe import QAProbe
from agents.probing.saved_probe import save_probe
from agents.training.train import build_run, save
from tests.agents.helpers import small_config


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    """A run folder with one checkpoint of an untrained tiny lstm run with questions, and a post-hoc probe.

    (test_posthoc.py has its own ``run_dir``, module-scoped and without the probe.)"""
    out = tmp_path / "run"
    save(build_run(small_config("lstm", out), resume=False))
    folder = load_checkpoint(out).folder
    torch.manual_seed(3)
    save_probe(folder / "posthoc", QAProbe(replace(load_checkpoint(out).config.probe, init_gain=6.0)), {})
    return out

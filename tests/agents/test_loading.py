"""agents.loading: the one checkpoint loader that evaluation, the post-hoc probe, the diagnostics and the app share."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from agents import loading
from agents.checkpoint import MODEL_FILE, PROBE_FILE, CheckpointError, load_checkpoint
from agents.loading import load_agent
from agents.probing import evaluate, posthoc
from app import agent as app_agent
from env.config import EnvConfig
from lab.diagnostics import prediction, readout, supervised

EXPORTED = Path(__file__).resolve().parents[2] / "checkpoints" / "lstm_cpu_distinct"

pytestmark = pytest.mark.usefixtures("one_thread")


def assert_same_weights(module: torch.nn.Module, state: dict[str, torch.Tensor]) -> None:
    got = module.state_dict()
    assert got.keys() == state.keys()
    for name, value in state.items():
        assert torch.equal(got[name], value), name


@pytest.fixture(scope="module")
def loaded() -> loading.LoadedAgent:
    return load_agent(EXPORTED, probe="trained")


def test_the_loader_reads_an_exported_agent_and_its_probe(loaded: loading.LoadedAgent) -> None:
    ckpt = load_checkpoint(EXPORTED)
    assert loaded.checkpoint.folder == ckpt.folder and loaded.env_cfg == EnvConfig.from_dict(ckpt.env_config)
    assert not loaded.model.training and loaded.probe is not None and not loaded.probe.training
    assert loaded.probe_trained
    assert_same_weights(loaded.model, ckpt.model_state)
    assert ckpt.probe_state is not None
    assert_same_weights(loaded.probe, ckpt.probe_state)
    assert load_agent(EXPORTED).probe is None  # probe="none": the agent alone


def test_evaluation_posthoc_the_diagnostics_and_the_app_use_the_loader(loaded: loading.LoadedAgent) -> None:
    for consumer in (evaluate, posthoc, readout, prediction, supervised, app_agent):
        assert consumer.load_agent is loading.load_agent, consumer.__name__
    served = app_agent.checkpoint_agent(EXPORTED)
    assert served.trained and served.probe_trained and served.kind == loaded.checkpoint.config.agent
    assert_same_weights(served.model, loaded.model.state_dict())
    assert loaded.probe is not None
    assert_same_weights(served.probe, loaded.probe.state_dict())


def test_a_checkpoint_without_its_probe_file(tmp_path: Path) -> None:
    folder = tmp_path / "no-probe"
    shutil.copytree(EXPORTED, folder)
    (folder / PROBE_FILE).unlink()
    with pytest.raises(CheckpointError, match="no QA probe state"):
        load_agent(folder, probe="trained")
    untrained = load_agent(folder, probe="any")  # what the app serves: an untrained probe
    assert untrained.probe is not None and not untrained.probe_trained
    assert not app_agent.checkpoint_agent(folder).probe_trained


@pytest.mark.parametrize("file", [MODEL_FILE, PROBE_FILE])
def test_a_truncated_file_is_a_checkpoint_error_for_every_consumer(tmp_path: Path, file: str) -> None:
    folder = tmp_path / "truncated"
    shutil.copytree(EXPORTED, folder)
    data = (folder / file).read_bytes()
    (folder / file).write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=file):
        load_agent(folder, probe="trained")
    with pytest.raises(CheckpointError, match=file):
        app_agent.checkpoint_agent(folder)
    with pytest.raises(CheckpointError, match=file):
        evaluate.evaluate(folder, 1, seed=0, levels=("color",))

"""A perceiving encoder given to training (``encoder_init``) and kept fixed (``freeze_encoder``): it loads into
the agent and into the post-hoc probe's ``untrained`` reader, stays out of Adam, and bad files say what is wrong."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import safetensors.torch
import torch

from agents.config import ImpalaConfig, TrainConfig
from agents.loading import initial_agent
from agents.nets import ENCODER_KEYS, LSTMAgent, encoder_state, load_encoder
from agents.training.learner import learn_step, make_optimizer, parameter_groups
from env.config import preset as env_preset
from tests.agents.helpers import TINY_NET, B, T, random_batch, small_config


def _encoder_file(tmp_path: Path, seed: int = 7) -> tuple[Path, dict[str, torch.Tensor]]:
    torch.manual_seed(seed)
    donor = LSTMAgent(TINY_NET, 36, 48)
    path = tmp_path / "encoder.safetensors"
    weights = encoder_state(donor)
    safetensors.torch.save_file(weights, path, metadata={"source_run": "donor"})
    return path, weights


def test_an_encoder_file_loads_into_the_encoder_and_nothing_else(tmp_path: Path) -> None:
    path, weights = _encoder_file(tmp_path)
    assert weights and all(k.startswith(ENCODER_KEYS) for k in weights)
    torch.manual_seed(0)
    agent = LSTMAgent(TINY_NET, 36, 48)
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    assert load_encoder(agent, path) == {"source_run": "donor"}
    after = agent.state_dict()
    assert any(not torch.equal(before[k], weights[k]) for k in weights)  # the donor's encoder is another's
    for k in after:
        if k in weights:
            assert torch.equal(after[k], weights[k]), k
        else:
            assert torch.equal(after[k], before[k]), k  # the core and the heads keep their own weights


def test_a_bad_encoder_file_says_what_is_wrong(tmp_path: Path) -> None:
    agent = LSTMAgent(TINY_NET, 36, 48)
    with pytest.raises(FileNotFoundError, match="encoder_init"):
        load_encoder(agent, tmp_path / "missing.safetensors")
    path, weights = _encoder_file(tmp_path)
    wider = LSTMAgent(replace(TINY_NET, embedding_size=32), 36, 48)
    with pytest.raises(ValueError, match="shapes differ"):
        load_encoder(wider, path)
    partial = tmp_path / "partial.safetensors"
    safetensors.torch.save_file(dict(list(weights.items())[1:]), partial)  # one tensor left out
    with pytest.raises(ValueError, match="missing"):
        load_encoder(agent, partial)
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="not a readable safetensors file"):
        load_encoder(agent, truncated)
    with pytest.raises(ValueError, match="encoder_init"):
        TrainConfig(encoder_init="encoder.pt")


def test_a_frozen_encoder_stays_out_of_adam_and_keeps_its_weights(tmp_path: Path) -> None:
    path, weights = _encoder_file(tmp_path)
    cfg = replace(small_config("lstm"), encoder_init=str(path), freeze_encoder=True)
    env_cfg = env_preset(cfg.env_preset)
    model = initial_agent(replace(cfg, net=TINY_NET), env_cfg)
    plain = initial_agent(replace(cfg, encoder_init=None, freeze_encoder=False), env_cfg)
    for k, v in model.state_dict().items():  # the seed's weights but for the encoder, which is the file's
        assert torch.equal(v, weights[k] if k in weights else plain.state_dict()[k]), k
    frozen = {id(p) for n, p in model.named_parameters() if n.startswith(ENCODER_KEYS)}
    assert frozen and not any(id(p) in frozen for g in parameter_groups(model, []) for p in g["params"])
    impala = ImpalaConfig(unroll_length=T, batch_size=B, learning_rate=1e-2)
    optimizer = make_optimizer(model, [], impala)
    core_before = model.core.lstm.weight_ih_l0.detach().clone()
    for seed in range(3):
        learn_step(model, [], optimizer, random_batch(seed=seed), impala)
    for k, v in model.state_dict().items():
        if k in weights:
            assert torch.equal(v, weights[k]), k
    assert not torch.equal(model.core.lstm.weight_ih_l0, core_before)  # the rest trains


def test_a_run_starts_from_the_file_and_the_untrained_reader_does_too(tmp_path: Path) -> None:
    """``build_run`` loads and freezes the encoder (and resumes so); the post-hoc probe's ``untrained`` reader is
    the run's initial network, encoder_init included, not the seed's random encoder."""
    from agents.probing.posthoc import untrained_like
    from agents.training.train import build_run, save

    path, weights = _encoder_file(tmp_path)
    cfg = replace(small_config("lstm", out=tmp_path / "run"), encoder_init=str(path), freeze_encoder=True)
    state = build_run(cfg, resume=False)
    expected = {k: v.clone() for k, v in state.model.state_dict().items()}
    assert all(torch.equal(expected[k], v) for k, v in weights.items())
    assert not any(p.requires_grad for n, p in state.model.named_parameters() if n.startswith(ENCODER_KEYS))
    with torch.no_grad():  # the run trained on: every weight moved from where it started
        for p in state.model.parameters():
            p.add_(1.0)
    save(state)
    resumed = build_run(cfg, resume=True)
    assert not any(p.requires_grad for n, p in resumed.model.named_parameters() if n.startswith(ENCODER_KEYS))
    assert len(resumed.optimizer.param_groups[0]["params"]) == len(state.optimizer.param_groups[0]["params"])
    reader = untrained_like(cfg.out_dir)
    for k, v in reader.state_dict().items():
        assert torch.equal(v, expected[k]), k

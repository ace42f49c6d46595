"""Probe validation (issue 4): the oracle and zero-state controls run, report sane figures, and differ."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.probe import ProbeConfig
from agents.probe_validation import SLOT_FEATURES, encode_objects, encoding_size, validate
from env.config import preset
from env.questions import LEVELS
from env.scene import sample_scene

SMALL = ProbeConfig(decoder_hidden=64, decoding_steps=3, mlp_hidden=(64,))


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny tensors: one thread avoids OpenMP spinning against whatever else shares the cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_encoding_has_documented_size_and_layout():
    cfg = preset("cpu")
    assert SLOT_FEATURES == 50 + 10 + 2
    assert encoding_size(cfg.max_objects) == cfg.max_objects * 62
    objects = sample_scene(np.random.default_rng(0), cfg, None, 3).objects
    enc = encode_objects(objects, cfg).reshape(cfg.max_objects, SLOT_FEATURES)
    assert enc.shape == (cfg.max_objects, SLOT_FEATURES)
    assert (enc[:3, :50].sum(1) == 1).all() and (enc[:3, 50:60].sum(1) == 1).all()
    assert (np.abs(enc[:3, 60:]) <= 1).all()
    assert (enc[3:] == 0).all()


@pytest.mark.parametrize("kind", ["oracle", "zero"])
def test_tiny_run_reports_every_level_in_unit_interval(kind):
    result = validate(kind, rooms=40, test_rooms=15, updates=3, batch=16, probe_cfg=SMALL, eval_per_level=50)
    assert result["kind"] == kind
    assert set(result["levels"]) <= set(LEVELS) and len(result["levels"]) >= 5
    for entry in [*result["levels"].values(), result["overall"]]:
        for key in ("accuracy", "ceiling_analytic", "ceiling_empirical"):
            assert 0.0 <= entry[key] <= 1.0


def test_oracle_beats_zero_state_on_color():
    kwargs = dict(rooms=300, test_rooms=60, updates=300, batch=64, lr=3e-3, levels=("color",), probe_cfg=SMALL)
    oracle = validate("oracle", **kwargs)["levels"]["color"]["accuracy"]
    zero = validate("zero", **kwargs)["levels"]["color"]["accuracy"]
    assert oracle > zero + 0.08, (oracle, zero)


def test_unknown_kind_is_rejected():
    with pytest.raises(ValueError, match="kind"):
        validate("agent", rooms=2, updates=0)

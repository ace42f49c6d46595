"""Probe validation (issue 4): the oracle's encoding holds the facts the questions ask, the controls run and
report every level, and the oracle state beats the question-only ceiling on a small problem."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from agents.probe import ProbeConfig, QAProbe, set_forget_bias
from env.catalog import COLORS
from env.config import preset
from env.questions import LEVELS, QuestionConfig
from env.questions.generate import footprint_gap
from env.scene import ObjectSpec, sample_scene
from env.shapes import SHAPES
from lab.diagnostics.probe_validation import (
    OracleEncoder,
    ValidationConfig,
    format_report,
    main,
    near_pairs,
    object_ids,
    presence_code,
    validate,
)

SMALL = ProbeConfig(decoder_hidden=64, decoding_steps=3, mlp_hidden=(64,))
# The hybrid oracle's (50 + 10) x 6 count units need a cell of at least 360 units: 2 layers of 192.
WIDE = ProbeConfig(decoder_hidden=192, decoding_steps=3, mlp_hidden=(64,))
CPU = preset("cpu")
QCFG = QuestionConfig.for_env(CPU)


pytestmark = pytest.mark.usefixtures("one_thread")


def _obj(shape: str, color: str, x: float, y: float = 1.0) -> ObjectSpec:
    return ObjectSpec(shape, color, "medium", (x, y), 0.0, 0.2)


def _encode(encoder: OracleEncoder, objects: list[ObjectSpec]) -> tuple[torch.Tensor, torch.Tensor]:
    ids = torch.from_numpy(object_ids(objects, CPU.max_objects)).unsqueeze(0)
    near = torch.from_numpy(near_pairs(objects, CPU.max_objects, QCFG)).unsqueeze(0)
    return encoder(ids, near)


def test_object_ids_layout_and_padding():
    objects = sample_scene(np.random.default_rng(0), CPU, None, 3).objects
    ids = object_ids(objects, CPU.max_objects)
    assert ids.shape == (2, CPU.max_objects)
    assert [SHAPES[i] for i in ids[0, :3]] == [o.shape for o in objects]
    assert [COLORS[i] for i in ids[1, :3]] == [o.color for o in objects]
    assert (ids[:, 3:] == -1).all()
    with pytest.raises(ValueError, match="max_objects"):
        object_ids(objects, 2)


def test_near_pairs_follow_the_suites_footprint_gap():
    objects = sample_scene(np.random.default_rng(3), CPU, None, CPU.max_objects).objects
    near = near_pairs(objects, CPU.max_objects, QCFG)
    for i, a in enumerate(objects):
        for j, b in enumerate(objects):
            assert near[i, j] == (i != j and footprint_gap(a, b) <= QCFG.near_distance)
    assert (near == near.T).all() and 0 < near.sum() < len(objects) * (len(objects) - 1)


def test_encoder_state_shapes_bounds_and_permutation_invariance():
    torch.manual_seed(0)
    encoder = OracleEncoder(layers=2, hidden=16, cell_scale=30.0)
    objects = list(sample_scene(np.random.default_rng(1), CPU, None, 5).objects)
    h, c = _encode(encoder, objects)
    assert h.shape == c.shape == (2, 1, 16)
    assert h.abs().max() <= 1 and c.abs().max() > 1  # h is an LSTM output, the cell is scaled up
    h2, c2 = _encode(encoder, [objects[k] for k in (3, 0, 4, 2, 1)])
    torch.testing.assert_close(h2, h, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(c2, c, rtol=1e-4, atol=1e-4)


def test_encoder_binds_colour_to_shape_and_neighbours():
    """A bag of shapes plus a bag of colours would give the same state for each pair of rooms below."""
    torch.manual_seed(0)
    encoder = OracleEncoder(layers=2, hidden=16, cell_scale=1.0)
    h1, _ = _encode(encoder, [_obj("chair", "red", 1.0), _obj("bed", "blue", 3.5)])
    h2, _ = _encode(encoder, [_obj("chair", "blue", 1.0), _obj("bed", "red", 3.5)])
    assert (h1 - h2).abs().max() > 0.1
    far = [_obj("chair", "red", 1.0), _obj("bed", "blue", 3.5), _obj("vase", "red", 1.0, 3.5)]
    close = [_obj("chair", "red", 1.0), _obj("bed", "blue", 3.5), _obj("vase", "red", 3.5, 1.6)]
    assert near_pairs(far, CPU.max_objects, QCFG)[1, 2] == 0 and near_pairs(close, CPU.max_objects, QCFG)[1, 2] == 1
    assert (_encode(encoder, far)[0] - _encode(encoder, close)[0]).abs().max() > 0.1


def test_set_forget_bias_sets_only_the_forget_gates():
    probe = QAProbe(SMALL)
    before = {n: p.detach().clone() for n, p in probe.decoder.named_parameters()}
    set_forget_bias(probe, 2.5)
    hidden = SMALL.decoder_hidden
    for layer in range(SMALL.decoder_layers):
        ih, hh = (getattr(probe.decoder, f"bias_{k}_l{layer}") for k in ("ih", "hh"))
        torch.testing.assert_close(ih[hidden : 2 * hidden] + hh[hidden : 2 * hidden], torch.full((hidden,), 2.5))
        for name, p in ((f"bias_ih_l{layer}", ih), (f"bias_hh_l{layer}", hh)):
            keep = torch.cat([p[:hidden], p[2 * hidden :]])
            torch.testing.assert_close(keep, torch.cat([before[name][:hidden], before[name][2 * hidden :]]))


def test_presence_code_is_a_count_thermometer_per_shape_and_colour():
    room = [_obj("chair", "red", 1.0), _obj("chair", "blue", 2.0), _obj("bed", "red", 3.5)]
    ids = torch.from_numpy(object_ids(room, CPU.max_objects)).unsqueeze(0)
    code = presence_code(ids, levels=3).view(len(SHAPES) + len(COLORS), 3)
    expected = torch.zeros_like(code)
    expected[SHAPES.index("chair"), :2] = 1  # two chairs: "at least 1" and "at least 2"
    expected[SHAPES.index("bed"), :1] = 1
    expected[len(SHAPES) + COLORS.index("red"), :2] = 1
    expected[len(SHAPES) + COLORS.index("blue"), :1] = 1
    torch.testing.assert_close(code, expected)  # padding slots (-1) count for nothing


def test_hybrid_encoder_puts_the_count_units_in_the_cell_and_keeps_the_learned_rest():
    torch.manual_seed(0)
    room = list(sample_scene(np.random.default_rng(2), CPU, None, 4).objects)
    hybrid = OracleEncoder(layers=2, hidden=192, cell_scale=1.0, code="hybrid", levels=CPU.max_objects)
    learned = OracleEncoder(layers=2, hidden=192, cell_scale=1.0, code="learned")
    learned.load_state_dict(hybrid.state_dict())
    (h, c), (h0, c0) = _encode(hybrid, room), _encode(learned, room)
    torch.testing.assert_close(h, h0)
    flat, flat0 = c.permute(1, 0, 2).reshape(1, -1), c0.permute(1, 0, 2).reshape(1, -1)
    units = hybrid.fixed_units
    assert units == (len(SHAPES) + len(COLORS)) * CPU.max_objects
    ids = torch.from_numpy(object_ids(room, CPU.max_objects)).unsqueeze(0)
    torch.testing.assert_close(flat[:, -units:], presence_code(ids, CPU.max_objects))
    torch.testing.assert_close(flat[:, :-units], flat0[:, :-units])
    with pytest.raises(ValueError, match="do not fit"):
        OracleEncoder(layers=2, hidden=64, cell_scale=1.0, code="hybrid")
    with pytest.raises(ValueError, match="oracle code"):
        OracleEncoder(layers=2, hidden=64, cell_scale=1.0, code="fixed")
    with pytest.raises(ValueError, match="oracle_code"):
        ValidationConfig(oracle_code="fixed")


TINY = dict(rooms=40, test_rooms=15, updates=3, batch=16, eval_per_level=50, min_pairs=8)


@pytest.mark.parametrize(
    "kind,probe_cfg,code", [("oracle", WIDE, "hybrid"), ("oracle", SMALL, "learned"), ("zero", SMALL, "hybrid")]
)
def test_tiny_run_reports_every_level_in_unit_interval(kind, probe_cfg, code):
    result = validate(kind, probe_cfg=probe_cfg, oracle_code=code, **TINY)
    assert result["kind"] == kind
    # min_pairs tops every level up (count_shape included), so none is absent.
    assert list(result["levels"]) == list(LEVELS) and result["absent"] == []
    assert result["levels"]["count_shape"]["episode_pairs"] > 0
    for entry in [*result["levels"].values(), result["overall"]]:
        for key in ("accuracy", "ceiling_analytic", "ceiling_empirical"):
            assert 0.0 <= entry[key] <= 1.0
    assert "count_shape" in format_report(result)


def test_oracle_state_is_learnable_on_a_small_problem():
    """Small probe, colour questions, 1500 updates (about 15 s): the oracle clears the question-only ceilings.

    Fresh test rooms, so memorising the training rooms would not do; at this budget the probe has learnt
    which colours a room holds rather than which shape has which (the full run's report says how far it
    gets).
    """
    kwargs = dict(rooms=1000, test_rooms=60, updates=1500, batch=64, levels=("color",), min_pairs=0)
    color = validate("oracle", probe_cfg=SMALL, cell_scale=4.0, oracle_code="learned", **kwargs)["levels"]["color"]
    assert color["accuracy"] > max(color["ceiling_empirical"], color["ceiling_analytic"]) + 0.05, color


def test_decoding_steps_override_reaches_the_probe():
    result = validate("zero", probe_cfg=SMALL, decoding_steps=1, **TINY)
    assert result["config"]["probe"]["decoding_steps"] == 1 and result["config"]["decoding_steps"] == 1
    assert validate("zero", probe_cfg=SMALL, **TINY)["config"]["probe"]["decoding_steps"] == SMALL.decoding_steps
    with pytest.raises(ValueError, match="decoding_steps"):
        ValidationConfig(decoding_steps=0)


def test_cli_json_round_trips_through_from(tmp_path, capsys):
    args = ["--kind", "zero", "--json", "--rooms", "20", "--test-rooms", "8", "--updates", "2", "--batch", "8"]
    main([*args, "--min-pairs", "0", "--levels", "color,shape", "--forget-bias", "1.5"])
    result = json.loads(capsys.readouterr().out)
    assert result["config"]["levels"] == ["color", "shape"] and result["config"]["forget_bias"] == 1.5
    path = tmp_path / "report.json"
    path.write_text(json.dumps(result))
    main(["--from", str(path)])
    assert capsys.readouterr().out == format_report(result) + "\n"
    for bad in ("", "{}"):  # a report still being written, or another command's JSON
        path.write_text(bad)
        with pytest.raises(SystemExit) as exit_info:
            main(["--from", str(path)])
        assert exit_info.value.code == 2 and "is not a saved --json report" in capsys.readouterr().err


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="kind"):
        validate("agent", rooms=2, updates=0)
    with pytest.raises(ValueError, match="unknown levels"):
        ValidationConfig(levels=("colour",))
    with pytest.raises(ValueError, match="rooms"):
        ValidationConfig(rooms=0)

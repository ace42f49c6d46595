"""The perception diagnostic (lab.diagnostics.perception): its labelled views, shifts, network and report."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from agents.config import preset
from env.catalog import COLORS
from env.config import preset as env_preset
from env.room_env import RoomEnv
from lab.diagnostics import perception

pytestmark = pytest.mark.usefixtures("one_thread")

ROOM = env_preset("cpu10_small")
FAST = perception.PerceptionConfig(minutes=0.05, test_rooms=2, views_per_room=6, batch_size=8, eval_every_seconds=1)


def test_views_are_labelled_with_their_largest_object() -> None:
    room = RoomEnv(ROOM)
    try:
        frames, colours, shapes, pixels = perception.room_frames(room, 5, (0, 0, 5), FAST)
        assert len(frames) > 0 and frames.dtype == np.uint8 and frames.shape[1:] == (ROOM.height, ROOM.width, 3)
        assert (pixels >= FAST.min_pixels).all()
        names = {(o.color, o.shape) for o in room.physics.objects}
        for c, s in zip(colours, shapes, strict=True):
            assert (COLORS[c], ROOM.shape_kinds[s]) in names
        again = perception.room_frames(room, 5, (0, 0, 5), FAST)
        assert np.array_equal(again[0], frames)  # seeded: the same views
    finally:
        room.close()


def test_shifts_move_the_frame_and_keep_its_pixels() -> None:
    frames = torch.randint(0, 256, (4, 9, 11, 3), dtype=torch.uint8)
    assert torch.equal(perception.shift_frames(frames, 0, torch.Generator()), frames)
    shifted = perception.shift_frames(frames, 2, torch.Generator().manual_seed(0))
    assert shifted.shape == frames.shape and shifted.dtype == torch.uint8
    for i in range(4):  # each frame is its own crop of the edge-padded original
        padded = torch.nn.functional.pad(frames[i].permute(2, 0, 1).float(), (2,) * 4, mode="replicate")
        crops = [padded[:, y : y + 9, x : x + 11] for y in range(5) for x in range(5)]
        assert any(torch.equal(shifted[i].permute(2, 0, 1).float(), c) for c in crops)


def test_the_pooled_head_reads_the_same_object_anywhere_in_view() -> None:
    from dataclasses import replace

    net = replace(preset("cpu_small").net, conv_head="pool")
    model = perception.FrameReader(net, 64, 64, shapes=10).eval()
    frame = torch.full((1, 64, 64, 3), 90, dtype=torch.uint8)
    a, b = frame.clone(), frame.clone()
    a[0, 16:24, 16:24] = 250  # the same square at two places on the stride-8 grid, away from the borders
    b[0, 32:40, 32:40] = 250
    with torch.no_grad():
        assert torch.allclose(model(a)[1], model(b)[1], atol=1e-4)


def test_wilson_interval_and_confusion() -> None:
    lo, hi = perception.wilson(80, 100)
    assert lo < 0.8 < hi and 0.70 < lo and hi < 0.87
    c = perception.confusion(np.array([0, 1, 1, 2]), np.array([0, 1, 2, 2]), ["a", "b", "c"])
    assert c["matrix"] == [[1, 0, 0], [0, 1, 0], [0, 1, 1]]
    assert c["most_confused"][0] == {"pair": ["b", "c"], "errors": 1} and c["per_class"]["c"] == 0.5


def test_a_short_measurement_reports_held_out_accuracy(tmp_path, capsys) -> None:
    out, png = tmp_path / "p.json", tmp_path / "p.png"
    args = ["--preset", "cpu_small", "--minutes", "0.05", "--test-rooms", "2", "--views-per-room", "6"]
    args += ["--eval-every-seconds", "0.5"]  # the curve's lines are written as it trains
    perception.main([*args, "--batch-size", "8", "--out", str(out), "--png", str(png), "--json"])
    result = json.loads(out.read_text())
    assert 0 <= result["color"]["accuracy"] <= 1 and result["shape"]["n"] > 0
    assert result["updates"] >= 1 and result["frames_generated"] > 0 and png.stat().st_size > 1000
    assert len(result["confusion"]["matrix"]) == len(ROOM.shape_kinds)
    printed = capsys.readouterr()
    assert json.loads(printed.out)["shape"] == result["shape"]  # stdout is the JSON alone, so it can be piped
    assert " min: colour " in printed.err


def test_bad_arguments_say_what_to_fix() -> None:
    with pytest.raises(SystemExit, match="exactly one of --checkpoint"):
        perception.main(["--minutes", "1"])
    with pytest.raises(ValueError, match="minutes"):
        perception.PerceptionConfig(minutes=0)

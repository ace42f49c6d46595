"""Editing an object of a running episode in place, and rebuilding a running episode's room from its pose.

``RoomPhysics.replace_object`` rewrites one slot's geoms (another colour, another shape) keeping the object's
pose; a shape that does not fit is refused and leaves the room exactly as it was.  ``RoomPhysics.set_pose`` puts a
second room where a running episode's stands, so both render the same frame.
"""

from __future__ import annotations

import numpy as np
import pytest

from env.config import preset
from env.room_env import RoomEnv
from tests.helpers import face, obj, set_scene


@pytest.fixture(scope="module")
def room():
    e = RoomEnv(preset("distinct_small"))
    yield e
    e.close()


def frame(e: RoomEnv) -> np.ndarray:
    p = e.physics
    return e.renderer.rgb(p.data, p.ego_camera, e.cfg.width, e.cfg.height)


def test_a_new_colour_is_seen_and_nothing_else_moves(room):
    set_scene(room, [obj("football", "red", (2.0, 1.0), env=room), obj("plate", "blue", (1.0, 3.0), env=room)])
    face(room, 0, 1.2)
    before, pose = frame(room), room.physics.object_poses().copy()
    spec = room.physics.replace_object(0, color="green")
    assert (spec.shape, spec.color) == ("football", "green") and room.physics.objects[1].color == "blue"
    np.testing.assert_allclose(room.physics.object_poses(), pose, atol=1e-12)
    after = frame(room)
    assert not np.array_equal(before, after)
    green = after[..., 1].astype(int) - after[..., 0].astype(int)
    assert (green > 60).sum() > 20  # the ball in view is green now


def test_a_new_shape_keeps_the_footprint_centre_and_one_that_does_not_fit_is_refused(room):
    set_scene(room, [obj("football", "red", (2.0, 1.0), size="small", env=room)], agent_xy=(2.0, 1.57), yaw=-90.0)
    p = room.physics
    centre = p.fp_centre[0].copy()
    spec = p.replace_object(0, shape="tape dispenser")
    assert spec.shape == "tape dispenser" and spec.color == "red"
    np.testing.assert_allclose(p.fp_centre[0], centre, atol=1e-9)
    geoms = p.slot_geoms[0]
    types, rgba, before = p.model.geom_type[geoms].copy(), p.model.geom_rgba[geoms].copy(), frame(room)
    with pytest.raises(ValueError, match="does not fit"):
        p.replace_object(
            0, shape="dining table"
        )  # the agent stands 0.57 m away: it fits the dispenser (0.35 + 0.2), not the table (0.39 + 0.2)
    assert p.objects[0].shape == "tape dispenser"
    np.testing.assert_array_equal(p.model.geom_type[geoms], types)
    np.testing.assert_array_equal(p.model.geom_rgba[geoms], rgba)
    np.testing.assert_array_equal(frame(room), before)
    with pytest.raises(ValueError, match="unknown color"):
        p.replace_object(0, color="chartreuse")
    with pytest.raises(ValueError, match="no object 3"):
        p.replace_object(3, color="red")


def test_a_second_room_set_to_the_pose_renders_the_same_frame(room):
    set_scene(room, [obj("keyboard", "yellow", (1.0, 1.0), env=room), obj("plate", "pink", (2.5, 1.2), env=room)])
    for action in (1, 5, 5, 9, 1, 8):  # forward, look right twice, grab, forward, look down: the keyboard is held
        room.step(action)
    p = room.physics
    copy = RoomEnv(room.cfg)
    try:
        set_scene(copy, list(p.objects), agent_xy=tuple(p.position), yaw=p.yaw)
        copy.physics.set_pose(p.position, p.yaw, p.pitch, p.object_poses(), -1 if p.held is None else p.held.slot)
        np.testing.assert_array_equal(frame(copy), frame(room))
        np.testing.assert_allclose(copy.physics.object_poses(), p.object_poses(), atol=1e-9)
    finally:
        copy.close()

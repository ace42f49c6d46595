"""Exploration reward (visits and their refresh), occlusion, grabbing and manipulation, visibility."""

from __future__ import annotations

import numpy as np
import pytest

from env.actions import ACTIONS
from env.config import preset
from env.render import backend_error
from env.scene import circle_fits
from env.task import visit_condition
from tests.helpers import face, obj, set_scene, teleport

NOOP, GRAB = ACTIONS.index("NOOP"), ACTIONS.index("GRAB")


def two_objects(make_env):
    e = make_env(preset("cpu"))
    objs = [obj("cube block", "red", (1.2, 1.2), env=e), obj("chair", "blue", (3.8, 1.2), env=e)]
    set_scene(e, objs, agent_xy=(2.5, 2.8), yaw=90.0)  # looking at the far wall: nothing visited
    return e


def test_visit_pays_once_then_refreshes_after_all_objects(make_env):
    e = two_objects(make_env)
    assert not visit_condition(e.physics).any()
    face(e, 0, 1.0)
    _, r, *_ = e.step(NOOP)
    assert r == 1.0  # first visit of A
    _, r, *_ = e.step(NOOP)
    assert r == 0.0  # staying at A pays nothing
    teleport(e, (2.5, 2.8), 90.0)
    e.step(NOOP)
    face(e, 0, 1.0)
    _, r, *_ = e.step(NOOP)
    assert r == 0.0  # coming back to A before B is visited pays nothing
    face(e, 1, 1.0, from_angle=90.0)
    r = e.step(NOOP)[1]
    assert r == 1.0 and e.task.rounds == 1 and not e.task.rewarded.any()  # B done: rewards refresh
    face(e, 0, 1.0)
    _, r, *_ = e.step(NOOP)
    assert r == 1.0  # A pays again in the new round


def test_no_visit_when_far_or_not_in_view(make_env):
    e = two_objects(make_env)
    # Beyond visit distance, in plain view (from inside the room, looking along +y at the cube).
    face(e, 0, e.cfg.visit_distance + 0.4 + e.physics.fp_radius[0] + e.cfg.agent.radius, from_angle=90.0)
    assert circle_fits(e.cfg.room, e.physics.position, e.cfg.agent.radius)
    assert not visit_condition(e.physics)[0]
    assert e.physics.ray(e.physics.camera_pos, e.physics.object_centres()[0] - e.physics.camera_pos)[0] == 0
    face(e, 0, 1.0)
    assert visit_condition(e.physics)[0]
    e.physics.yaw += 120.0  # turn away
    e.physics.sync()
    assert not visit_condition(e.physics)[0]


def test_an_object_behind_another_is_not_visited(make_env):
    e = make_env(preset("cpu", visit_distance=2.0))
    cube = obj("cube block", "red", (1.0, 1.2), env=e, size="small")
    wardrobe = obj("wardrobe", "blue", (1.9, 1.2), env=e, size="large")
    set_scene(e, [cube, wardrobe], agent_xy=(3.5, 2.5))
    face(e, 1, 1.0, from_angle=0.0)  # look at the cube through the wardrobe
    seen = visit_condition(e.physics)
    assert seen[1] and not seen[0]
    pose = (e.physics.position.copy(), e.physics.yaw, e.physics.pitch)
    set_scene(e, [cube], agent_xy=(3.5, 2.5))
    teleport(e, *pose)
    assert visit_condition(e.physics)[0]  # without the wardrobe the cube is visited


def test_grab_move_release_moves_the_object(make_env):
    e = make_env(preset("cpu"))
    set_scene(e, [obj("cube block", "red", (2.5, 1.2), env=e)], agent_xy=(1.0, 3.0))
    face(e, 0, 0.9)
    start = e.physics.fp_centre[0].copy()
    _, _, _, _, info = e.step(GRAB)
    assert info["held"] == 0
    for _ in range(10):
        _, _, _, _, info = e.step(ACTIONS.index("GRAB+LOOK_LEFT"))
    for _ in range(5):
        e.step(ACTIONS.index("GRAB+MOVE_BACKWARD"))
    held_pos = e.physics.obj_pos[0].copy()
    _, _, _, _, info = e.step(NOOP)  # releasing drops it
    assert info["held"] == -1
    moved = np.hypot(*(e.physics.fp_centre[0] - start))
    assert moved > 0.3
    corners = e.physics.obj_corners_local[0] @ e.physics.obj_rot[0].T + e.physics.obj_pos[0]
    assert corners[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # on the floor
    assert e.physics.obj_pos[0][2] <= held_pos[2]
    assert info["objects"][0].position == pytest.approx(tuple(e.physics.fp_centre[0]))


def test_spin_and_push_manipulate_a_held_object(make_env):
    e = make_env(preset("cpu"))
    set_scene(e, [obj("chair", "red", (2.5, 1.2), env=e)], agent_xy=(1.0, 3.0))
    face(e, 0, 0.9)
    e.step(GRAB)
    rot0 = e.physics.obj_rot[0].copy()
    e.step(ACTIONS.index("GRAB+SPIN_OBJECT_RIGHT"))
    assert not np.allclose(e.physics.obj_rot[0], rot0)
    cam = e.physics.camera_pos
    d0 = np.linalg.norm(e.physics.object_centres()[0] - cam)
    for _ in range(3):
        e.step(ACTIONS.index("GRAB+PUSH_OBJECT_AWAY"))
    d1 = np.linalg.norm(e.physics.object_centres()[0] - cam)
    assert d1 == pytest.approx(d0 + 3 * e.cfg.agent.hold_step, abs=1e-6)
    for _ in range(100):
        e.step(ACTIONS.index("GRAB+PULL_OBJECT_CLOSE"))
    d2 = np.linalg.norm(e.physics.object_centres()[0] - cam)
    assert d2 >= e.cfg.agent.hold_min - 1e-6


def test_grab_needs_an_object_within_reach(make_env):
    e = make_env(preset("cpu"))
    set_scene(e, [obj("cube block", "red", (4.0, 1.2), env=e)], agent_xy=(1.0, 3.0))
    face(e, 0, e.cfg.agent.reach + 1.0)
    _, _, _, _, info = e.step(GRAB)
    assert info["held"] == -1


def test_segmentation_counts_visible_pixels(make_env):
    e = make_env(preset("cpu", track_visibility=True))
    set_scene(e, [obj("cube block", "red", (2.5, 1.2), env=e), obj("chair", "blue", (1.0, 3.0), env=e)])
    face(e, 0, 1.2)
    _, _, _, _, info = e.step(NOOP)
    px = info["visible_pixels"]
    assert px.shape == (e.cfg.max_objects,)
    assert px[0] > 50 and px[1] == 0 and px[2:].sum() == 0


def test_visibility_every_renders_the_segmentation_every_k_steps(make_env):
    k = 3
    e = make_env(preset("cpu", track_visibility=True, visibility_every=k))
    every = make_env(preset("cpu", track_visibility=True))
    renders = []
    real = e.renderer.segmentation
    e.renderer.segmentation = lambda *a: renders.append(e.steps) or real(*a)
    _, info = e.reset(seed=3)
    _, ref = every.reset(seed=3)
    rng = np.random.default_rng(0)
    best, best_ref = info["visible_pixels"].copy(), ref["visible_pixels"].copy()
    assert np.array_equal(best, best_ref)  # the first frame is always counted
    for t in range(1, 13):
        a = int(rng.integers(8))
        _, _, _, _, info = e.step(a)
        _, _, _, _, ref = every.step(a)
        if t % k == 0:  # a render step counts what the every-step room counts
            assert np.array_equal(info["visible_pixels"], ref["visible_pixels"])
        np.maximum(best, info["visible_pixels"], out=best)
        np.maximum(best_ref, ref["visible_pixels"], out=best_ref)
        assert np.all(best <= best_ref)  # a stale count never claims more than was seen
    assert renders == [0, 3, 6, 9, 12]
    with pytest.raises(ValueError, match="visibility_every"):
        preset("cpu", visibility_every=0)


def test_backend_error_names_what_was_tried(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "nonsense")
    err = backend_error(RuntimeError("boom"))
    msg = str(err)
    assert "MUJOCO_GL=nonsense" in msg and "boom" in msg
    assert "egl" in msg and ("work here" in msg or "install" in msg)


@pytest.mark.parametrize("size", ["small", "large"])
def test_every_shape_can_be_visited_from_every_side(make_env, size):
    import env

    e = make_env(preset("paper"))
    for shape in env.SHAPES:
        set_scene(e, [obj(shape, "red", (4.5, 2.2), size=size, env=e, yaw=17.0)], agent_xy=(1.0, 1.0))
        for k in range(8):
            face(e, 0, e.physics.fp_radius[0] + e.cfg.agent.radius + 0.4, from_angle=k * 45.0)
            assert visit_condition(e.physics)[0], f"a {size} {shape} is not visited from {k * 45} degrees"


def test_a_held_object_cannot_be_carried_into_another(make_env):
    e = make_env(preset("cpu"))
    set_scene(e, [obj("cube block", "red", (2.0, 1.2), env=e), obj("chair", "blue", (3.6, 1.2), env=e)], (1.0, 3.0))
    face(e, 0, 0.9)
    e.step(GRAB)
    for _ in range(40):
        e.step(ACTIONS.index("GRAB+MOVE_FORWARD"))
    p = e.physics
    gap = np.hypot(*(p.fp_centre[0] - p.fp_centre[1])) - p.fp_radius[0] - p.fp_radius[1]
    assert gap >= -1e-9
    e.step(NOOP)
    gap = np.hypot(*(p.fp_centre[0] - p.fp_centre[1])) - p.fp_radius[0] - p.fp_radius[1]
    assert gap >= -1e-9  # and it is dropped clear of it too


def test_pulling_close_never_puts_the_camera_inside_the_object(make_env):
    e = make_env(preset("cpu"))
    set_scene(e, [obj("cuboid block", "red", (2.5, 1.2), env=e, size="large")], agent_xy=(1.0, 3.0))
    face(e, 0, 1.2)
    e.step(GRAB)
    for _ in range(60):
        e.step(ACTIONS.index("GRAB+PULL_OBJECT_CLOSE"))
    p = e.physics
    dist = np.linalg.norm(p.object_centres()[0] - p.camera_pos)
    assert dist >= p.obj_bound_radius[0] + e.cfg.agent.hold_min - 1e-6
    _, _, _, _, info = e.step(ACTIONS.index("GRAB"))
    assert (e.render() is None) and info["held"] == 0

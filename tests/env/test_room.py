"""The room: compiles, spaces, determinism, walls, bad input, the vector form."""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import env
from env.actions import ACTIONS
from env.config import EnvConfig, RoomConfig, preset
from env.room import build_model, max_parts
from env.scene import PlacementError, circle_fits, sample_scene
from env.vector import make_vector_env
from tests.helpers import obj, set_scene, teleport


@pytest.mark.parametrize("name", ["paper", "cpu"])
def test_room_compiles_with_all_slots(name):
    cfg = preset(name)
    model = build_model(cfg)
    walls = sum(1 for i in range(model.ngeom) if model.geom(i).name.startswith("wall"))
    assert walls == 6  # the L has six sides
    slots = sum(1 for i in range(model.ngeom) if model.geom(i).name.startswith("obj"))
    assert slots == cfg.max_objects * max_parts()


def test_catalogue_and_actions_are_exported():
    assert len(env.SHAPES) == 50 and len(set(env.SHAPES)) == 50
    assert env.COLORS == [
        "aquamarine",
        "blue",
        "green",
        "magenta",
        "orange",
        "purple",
        "pink",
        "red",
        "white",
        "yellow",
    ]
    assert env.SIZES == ["small", "medium", "large"]
    assert len(env.ACTIONS) == 26 and env.ACTIONS[0] == "NOOP" and env.ACTIONS[13] == "GRAB+MOVE_LEFT"


def test_observations_match_the_space(make_env):
    e = make_env(preset("paper"))
    obs, info = e.reset(seed=3)
    assert e.observation_space.contains(obs)
    assert obs["rgb"].shape == (72, 96, 3) and obs["rgb"].dtype == np.uint8
    assert obs["rgb"].std() > 5  # something is drawn, not a blank frame
    for a in range(len(ACTIONS)):
        obs, r, term, trunc, info = e.step(a)
        assert e.observation_space.contains(obs)
        assert np.isfinite(info["agent_position"]).all() and math.isfinite(r)
        assert not term


def test_gymnasium_checker_and_registration():
    e = gym.make(env.ENV_ID, config=preset("cpu"))
    check_env(e.unwrapped, skip_render_check=True)
    e.close()


def test_same_seed_same_room_and_frames(make_env):
    a, b = make_env(), make_env()
    oa, ia = a.reset(seed=11)
    ob, ib = b.reset(seed=11)
    assert ia["objects"] == ib["objects"]
    np.testing.assert_array_equal(oa["rgb"], ob["rgb"])
    rng = np.random.default_rng(0)
    for act in rng.integers(26, size=60):
        oa, *_ = a.step(int(act))
        ob, *_ = b.step(int(act))
        np.testing.assert_array_equal(oa["rgb"], ob["rgb"])
    _, ic = b.reset(seed=12)
    assert ic["objects"] != ia["objects"]


def test_episode_length_and_action_repeat(make_env):
    e = make_env(preset("cpu", episode_steps=7, action_repeat=3))
    e.reset(seed=0)
    teleport(e, (1.0, 1.0), 0.0)
    for i in range(7):
        _, _, _, trunc, _ = e.step(ACTIONS.index("LOOK_LEFT"))
        assert trunc == (i == 6)
    expected = (7 * 3 * e.cfg.agent.turn_step + 180) % 360 - 180
    assert e.physics.yaw == pytest.approx(expected)


@pytest.mark.parametrize("yaw", [0.0, 90.0, 180.0, -90.0, 45.0])
def test_agent_cannot_leave_the_room(make_env, yaw):
    e = make_env()
    set_scene(e, [], agent_xy=(1.0, 1.0), yaw=yaw)
    for _ in range(200):
        e.step(ACTIONS.index("MOVE_FORWARD"))
        e.step(ACTIONS.index("MOVE_RIGHT"))
        assert circle_fits(e.cfg.room, e.physics.position, e.cfg.agent.radius - 1e-9)


def test_agent_cannot_cross_the_inner_corner(make_env):
    e = make_env()
    room = e.cfg.room
    # Start in the top-left arm and walk right, towards the wall made by the cut.
    y = room.depth - room.cut_depth / 2
    set_scene(e, [], agent_xy=(1.0, y), yaw=0.0)
    for _ in range(200):
        e.step(ACTIONS.index("MOVE_FORWARD"))
    x_wall = room.width - room.cut_width
    assert e.physics.position[0] <= x_wall - e.cfg.agent.radius + 1e-9


def test_agent_stops_at_objects(make_env):
    e = make_env()
    o = obj("cube block", "red", (3.0, 1.0), env=e)
    set_scene(e, [o], agent_xy=(1.0, 1.0), yaw=0.0)
    for _ in range(100):
        e.step(ACTIONS.index("MOVE_FORWARD"))
    gap = np.hypot(*(e.physics.fp_centre[0] - e.physics.position)) - e.physics.fp_radius[0]
    assert gap == pytest.approx(e.cfg.agent.radius, abs=e.cfg.agent.move_step)
    assert gap >= e.cfg.agent.radius - 1e-9


def test_top_down_map_marks_the_agent(make_env):
    e = make_env(preset("cpu", map_size=128))
    set_scene(e, [], agent_xy=(1.0, 1.0))
    for _ in range(10):
        e.step(ACTIONS.index("MOVE_FORWARD"))
    m = e.render_map()
    assert m.shape == (128, 128, 3)
    from env.mapview import world_to_map

    col, row = world_to_map(e.cfg, e.physics.position).round().astype(int)
    patch = m[row - 3 : row + 4, col - 3 : col + 4].reshape(-1, 3)
    assert (patch == 255).all(axis=1).any()  # the white arrowhead


def test_constraint_hook_is_honoured_and_bounded():
    cfg = preset("cpu")
    rng = np.random.default_rng(0)
    for _ in range(5):
        scene = sample_scene(rng, cfg, constraint=lambda objs: any(o.color == "red" for o in objs))
        assert any(o.color == "red" for o in scene.objects)
    with pytest.raises(PlacementError, match="20 failed the constraint"):
        sample_scene(rng, replace(cfg, max_placement_tries=20), constraint=lambda objs: False)


def test_bad_configurations_raise_clear_errors(make_env):
    with pytest.raises(ValueError, match="offscreen buffer"):
        EnvConfig(width=4096, height=3072)
    with pytest.raises(ValueError, match="do not fit"):
        make_env(EnvConfig(room=RoomConfig(width=3, depth=3, cut_width=1, cut_depth=1), max_objects=20))
    with pytest.raises(ValueError, match="L cut"):
        RoomConfig(width=4, depth=4, cut_width=5)
    with pytest.raises(ValueError, match="unknown preset"):
        preset("gpu")
    with pytest.raises(ValueError, match="radius must be > 0"):
        preset("cpu", agent={"radius": -0.2})
    with pytest.raises(ValueError, match="hold_min"):
        preset("cpu", agent={"hold_min": 2.0})
    with pytest.raises(ValueError, match="visit_fov_fraction"):
        preset("cpu", visit_fov_fraction=-1)
    with pytest.raises(ValueError, match="map_size"):
        preset("cpu", map_size=0)
    assert preset("cpu", room={"width": 6.0}).room.width == 6.0
    with pytest.raises(ValueError, match="unknown EnvConfig fields"):
        EnvConfig.from_dict({"widht": 96})
    e = make_env()
    for bad in [("unicorn", "red"), ("chair", "teal")]:
        with pytest.raises(ValueError, match="unknown (shape|color)"):
            set_scene(e, [obj("chair", "red", (2, 1), env=e).__class__(bad[0], bad[1], "medium", (2, 1), 0, 0.3)])
    e.reset(seed=0)
    for bad in (26, -1, 2.5, 3.0, True, "forward", None):
        with pytest.raises(ValueError, match="action must be an integer"):
            e.step(bad)


def test_config_round_trips_through_dict():
    cfg = preset("cpu")
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


def test_vector_env_steps_in_parallel():
    cfg = preset("cpu")
    venv = make_vector_env(cfg, 2)
    try:
        obs, _ = venv.reset(seed=[1, 2])
        assert obs["rgb"].shape == (2, cfg.height, cfg.width, 3)
        for _ in range(5):
            obs, rew, term, trunc, _ = venv.step(venv.action_space.sample())
        assert rew.shape == (2,) and obs["rgb"].dtype == np.uint8
        assert not np.array_equal(obs["rgb"][0], obs["rgb"][1])
    finally:
        venv.close()


def test_bench_reports_steps_per_second():
    from lab.benchmarks.room import bench_one, markdown_table

    out = bench_one(preset("cpu"), seconds=0.3, fixed=False)
    assert out["steps_per_second"] > 0 and out["us_render"] > 0
    fake = {
        "paper_96x72_20_objects": out,
        "cpu_resolution_20_objects": out,
        "cpu_preset": out,
        "cpu_resolution": "48x36",
        "processes": 2,
        "steps_per_second_all_cores_96x72": 1.0,
    }
    assert markdown_table(fake).count("\n|") == 5


def test_demo_writes_its_files(tmp_path):
    from env.demo import run

    summary = run(tmp_path, seed=1, steps=20, room="cpu")
    assert summary["steps"] == 20
    assert (tmp_path / "ego.gif").stat().st_size > 0 and (tmp_path / "map.png").stat().st_size > 0


def test_nothing_near_the_camera_is_clipped(make_env):
    e = make_env(preset("paper"))  # 20 slots: the model's extent must not push the near plane out
    set_scene(e, [obj("chair", "red", (2.0, 1.2), env=e)], agent_xy=(1.0, 3.0))
    teleport(e, (1.0, e.cfg.agent.radius + 0.1), -90.0, 0.0)  # a wall 0.3 m ahead
    frame = e.renderer.rgb(e.physics.data, e.physics.ego_camera, e.cfg.width, e.cfg.height)
    assert (frame.sum(axis=-1) > 0).all()  # the wall fills the frame: no blank pixels
    from tests.helpers import face

    face(e, 0, 0.5)
    assert e.physics.visible_pixels(e.segmentation())[0] > 200


def test_two_rooms_in_one_thread_render_independently(make_env):
    a = make_env(preset("paper"))
    b = make_env(preset("cpu"))
    c = make_env(preset("cpu", width=64, height=48))
    fresh = make_env(preset("paper"))
    oa, _ = a.reset(seed=5)
    b.reset(seed=5)
    ofresh, _ = fresh.reset(seed=5)
    np.testing.assert_array_equal(oa["rgb"], ofresh["rgb"])
    c.close()
    for act in (1, 5, 1, 7):
        oa, *_ = a.step(act)
        b.step(act)
        ofresh, *_ = fresh.step(act)
        np.testing.assert_array_equal(oa["rgb"], ofresh["rgb"])


def test_given_scenes_are_validated(make_env):
    from env.scene import ObjectSpec, Scene

    e = make_env()
    with pytest.raises(ValueError, match="outside the room"):
        set_scene(e, [obj("chair", "red", (4.5, 4.5), env=e)])  # in the L's cut corner
    with pytest.raises(ValueError, match="agent's start"):
        e.reset(options={"scene": Scene([], (4.0, 4.0), 0.0)})
    # A caller's footprint radius is recomputed from the catalogue.
    _, info = e.reset(options={"objects": [ObjectSpec("chair", "red", "medium", (2.0, 1.0), 0.0, 0.01)]})
    assert info["objects"][0].radius == pytest.approx(obj("chair", "red", (2.0, 1.0), env=e).radius)
    poses = info["object_poses"]
    assert poses.shape == (e.cfg.max_objects, 7) and poses[0, 3:] @ poses[0, 3:] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="constraint"):
        e.reset(options={"constraint": 5})
    with pytest.raises(ValueError, match="num_objects"):
        e.reset(options={"num_objects": 2.5})

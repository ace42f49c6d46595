"""Spec tests over everything registered: every shape and every colour, and every scene reachable."""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import replace

import numpy as np
import pytest

import env
from env.catalog import COLORS
from env.config import preset
from env.scene import circle_fits, sample_scene
from lab.contact_sheet import render_shape


@pytest.fixture(scope="module")
def spec_env():
    from env.room_env import RoomEnv

    e = RoomEnv(replace(preset("paper"), track_visibility=True))  # the shipped 20-slot model
    yield e
    e.close()


@pytest.mark.parametrize("shape", env.SHAPES)
def test_every_shape_renders_in_front_of_the_camera(spec_env, shape):
    # 1.3 m away in a 96x72 frame, even a slender shape (pencil, racket) covers some pixels when
    # small and a few dozen when large.
    for size, least in (("small", 15), ("large", 40)):
        render_shape(spec_env, shape, "red", size=size)
        px = spec_env.physics.visible_pixels(spec_env.segmentation())[0]
        assert px >= least, f"a {size} {shape} covers only {px} pixels"


def _mean_colour(e, color: str) -> np.ndarray:
    rgb = render_shape(e, "cube block", color, size="medium")
    seg = e.segmentation()
    mask = e.physics.geom_slot[np.clip(seg, 0, None)] == 0
    mask &= seg >= 0
    return rgb[mask].astype(float).mean(axis=0)


def test_colours_are_distinguishable_under_the_room_lighting(spec_env):
    means = {c: _mean_colour(spec_env, c) for c in COLORS}
    room = render_shape(spec_env, "cube block", "red")
    seg = spec_env.segmentation()
    assert (seg >= 0).all()  # every pixel shows a geom: floor, walls, ceiling or the object
    walls = room[spec_env.physics.geom_slot[seg] < 0].astype(float).mean(axis=0)
    for a, b in itertools.combinations(COLORS, 2):
        d = np.linalg.norm(means[a] - means[b])
        assert d > 40, f"{a} and {b} render too alike: {means[a].round()} vs {means[b].round()}"
    for c in COLORS:  # and no object colour looks like the walls and floor
        assert np.linalg.norm(means[c] - walls) > 40, c


def _reachable_cells(cfg, scene, step: float = 0.05):
    """Breadth-first search over a grid of agent positions that collide with nothing."""
    r = cfg.agent.radius
    xs = np.arange(r, cfg.room.width - r + 1e-9, step)
    ys = np.arange(r, cfg.room.depth - r + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx, gy], -1)
    free = circle_fits(cfg.room, pts, r)
    for o in scene.objects:
        free &= np.hypot(gx - o.position[0], gy - o.position[1]) >= o.radius + r
    start = tuple(np.unravel_index(np.argmin(np.hypot(gx - scene.agent_position[0], gy - scene.agent_position[1])),
                                   gx.shape))  # fmt: skip
    assert free[start]
    seen = np.zeros_like(free)
    seen[start] = True
    queue = deque([start])
    while queue:
        i, j = queue.popleft()
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = i + di, j + dj
            if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                queue.append((a, b))
    return pts[seen]


@pytest.mark.parametrize(
    "name,seed", [("paper", 0), ("paper", 1), ("cpu", 2), ("cpu", 3), ("cpu10_small", 4), ("cpu10_small", 5)]
)
def test_every_object_is_reachable(name, seed):
    cfg = preset(name)
    scene = sample_scene(np.random.default_rng(seed), cfg, num_objects=cfg.max_objects)
    cells = _reachable_cells(cfg, scene)
    for o in scene.objects:
        gap = np.hypot(*(cells - np.asarray(o.position)).T) - o.radius - cfg.agent.radius
        assert gap.min() <= cfg.visit_distance, f"{o.shape} at {o.position} cannot be visited"

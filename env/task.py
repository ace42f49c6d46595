"""The exploration task (paper, Section 4 "Learning an exploration policy").

+1.0 the first time the agent visits each object; once every object has been
visited, the rewards are refreshed and each object pays again.

A *visit* of object ``i`` happens at step ``t`` when the visit condition holds at
``t`` and did not hold at ``t - 1`` (so standing still next to an object pays once; an
object already in the visit condition when the episode starts pays only once the agent
has left it and come back).
The visit condition:

* the gap between the agent's body and the object's footprint circle is at most
  ``EnvConfig.visit_distance`` metres,
* the object's centre lies inside ``visit_fov_fraction`` of the camera's horizontal
  and vertical field of view, and
* a ray from the camera to the object hits it first (no wall or other object in
  between): rays aim at the object's centre and at up to 11 points on its parts
  (mesh face centres), so that hollow shapes -- a stool, a table -- count too.
"""

from __future__ import annotations

import math

import numpy as np

from env.physics import RoomPhysics


def visit_condition(physics: RoomPhysics) -> np.ndarray:
    """Which objects the agent is visiting now (n,) bool."""
    cfg = physics.cfg
    n = len(physics.objects)
    out = np.zeros(n, bool)
    if n == 0:
        return out
    gaps = np.hypot(*(physics.fp_centre - physics.position).T) - physics.fp_radius - cfg.agent.radius
    near = np.flatnonzero(gaps <= cfg.visit_distance)
    if near.size == 0:
        return out
    cam, rot = physics.camera_pos, physics.body_rot
    centres = physics.object_centres()
    half_h = math.radians(cfg.hfov) / 2 * cfg.visit_fov_fraction
    half_v = math.radians(cfg.agent.fovy) / 2 * cfg.visit_fov_fraction
    for i in near:
        if physics.held is not None and physics.held.slot == i:
            continue  # carrying an object is not visiting it
        local = rot.T @ (centres[i] - cam)  # (forward, left, up)
        if local[0] <= 0:
            continue
        if abs(math.atan2(local[1], local[0])) > half_h or abs(math.atan2(local[2], local[0])) > half_v:
            continue
        out[i] = any(physics.ray(cam, target - cam)[0] == i for target in physics.visit_targets(i))
    return out


class ExplorationTask:
    """Visit bookkeeping and the reward of one episode."""

    def __init__(self) -> None:
        self.rewarded = np.zeros(0, bool)
        self.previous = np.zeros(0, bool)
        self.visits = 0
        self.rounds = 0

    def reset(self, physics: RoomPhysics) -> None:
        n = len(physics.objects)
        self.rewarded = np.zeros(n, bool)
        self.previous = visit_condition(physics)
        self.visits = 0
        self.rounds = 0

    def reward(self, physics: RoomPhysics) -> float:
        """The reward for the step just taken (and the bookkeeping that goes with it)."""
        now = visit_condition(physics)
        new_visits = now & ~self.previous
        self.previous = now
        paying = new_visits & ~self.rewarded
        self.rewarded |= paying
        self.visits += int(new_visits.sum())
        if self.rewarded.size and self.rewarded.all():
            self.rewarded[:] = False
            self.rounds += 1
        return float(paying.sum())

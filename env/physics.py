"""The room's state and its kinematics: the agent's body, collisions, grabbing and manipulation.

dm_control-style ``Physics``: it owns ``MjModel``/``MjData`` and offers named
accessors.  Motion is kinematic: the agent and the objects are mocap bodies, and
collisions are resolved in the floor plane (the agent is a circle, each object the
circle around its footprint, the walls the L's outline), which is exact for the
room's upright obstacles, deterministic and far cheaper than contact dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from env.actions import ActionSpec
from env.catalog import ACCENT_RGB, COLOR_RGB, SIZE_SCALE, quat_to_mat
from env.config import EnvConfig
from env.room import GROUP_HIDDEN, GROUP_OBJECT, GROUP_ROOM, build_model, max_parts, mesh_name
from env.scene import ObjectSpec, Scene, circle_fits, distance_to_cut, validate_object
from env.shapes import shape_parts

_KIND_TO_TYPE = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
}
_RAY_GROUPS = np.zeros(6, np.uint8)
_RAY_GROUPS[[GROUP_ROOM, GROUP_OBJECT]] = 1


def rot_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _visit_targets(parts: list, scale: float, centre: np.ndarray, most: int = 12) -> np.ndarray:
    """Points of an object (its frame) for line-of-sight rays: the box centre, part centres, mesh face centres.

    Hollow shapes (a stool, a table) have nothing at their box centre, so a ray aimed there alone
    would miss them; any ray that hits the object counts.
    """
    points = [centre]
    for part in parts:
        if part.kind == "mesh" and part.faces:
            v = np.asarray(part.vertices) * scale
            faces = np.asarray(part.faces)
            local = v[faces].mean(axis=1)  # face centroids, part frame
            points.extend(local @ quat_to_mat(np.asarray(part.quat)).T + np.asarray(part.pos) * scale)
        else:
            points.append(np.asarray(part.pos) * scale)
    pts = np.asarray(points)
    if len(pts) > most:  # the centre, then an even spread over the rest
        pts = np.concatenate([pts[:1], pts[1:][np.linspace(0, len(pts) - 2, most - 1).round().astype(int)]])
    return pts


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat).ravel())
    return quat


@dataclass
class Held:
    """A grabbed object's pose in the agent's body frame."""

    slot: int
    rot: np.ndarray  # (3, 3) object rotation relative to the body frame
    pos: np.ndarray  # (3,) object origin relative to the camera, body-frame axes


class RoomPhysics:
    """MuJoCo model and data of the room, plus the agent's and objects' kinematic state."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.cfg = cfg
        self.model = build_model(cfg)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.agent_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "agent")
        self.ego_camera = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "ego")
        self.map_camera = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "top_down")
        n_parts = max_parts()
        self.slot_geoms = np.array(
            [[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"obj{i}_{j}") for j in range(n_parts)]
             for i in range(cfg.max_objects)],
            dtype=np.int64,
        ).reshape(cfg.max_objects, n_parts)  # fmt: skip
        self.slot_mocap = np.array(
            [m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"obj{i}")] for i in range(cfg.max_objects)]
        )
        self.geom_slot = np.full(m.ngeom, -1, np.int64)
        self.geom_slot[self.slot_geoms.ravel()] = np.repeat(np.arange(cfg.max_objects), n_parts)
        self.agent_mocap = m.body_mocapid[self.agent_body]
        # Slot geoms are compiled at their body's origin, so MuJoCo marks them "same frame as the
        # body" and would skip their offsets; they move per episode, so clear that shortcut.
        m.geom_sameframe[self.slot_geoms.ravel()] = 0
        self.objects: list[ObjectSpec] = []
        self._moved: set[int] = set()  # slots whose pose must be copied to MuJoCo at the next sync
        self.held: Held | None = None
        self.position = np.zeros(2)
        self.yaw = 0.0
        self.pitch = 0.0

    # ----------------------------------------------------------------- episode set-up
    def set_scene(self, scene: Scene) -> None:
        """Write a scene's objects into the slots and put the agent at its start."""
        if len(scene.objects) > self.cfg.max_objects:
            raise ValueError(f"{len(scene.objects)} objects but the model has {self.cfg.max_objects} slots")
        for obj in scene.objects:
            validate_object(obj)
        m = self.model
        n = len(scene.objects)
        self.objects = list(scene.objects)
        self.held = None
        self.obj_pos = np.zeros((n, 3))
        self.obj_rot = np.zeros((n, 3, 3))
        self.obj_centre_local = np.zeros((n, 3))
        self.obj_bound_radius = np.zeros(n)
        self.obj_targets_local: list[np.ndarray] = [np.zeros((0, 3))] * n  # points a visit ray may aim at
        self.obj_corners_local: list[np.ndarray] = [np.zeros((0, 3))] * n  # per object: every part's box corners
        self.fp_centre = np.zeros((n, 2))
        self.fp_radius = np.zeros(n)
        for i in range(self.cfg.max_objects):
            geoms = self.slot_geoms[i]
            if i >= n:
                m.geom_group[geoms] = GROUP_HIDDEN
                self.data.mocap_pos[self.slot_mocap[i]] = (-10.0 - i, -10.0, 0.0)
                continue
            self._write_slot(i, scene.objects[i])
        self.position = np.asarray(scene.agent_position, dtype=float)
        self.yaw = float(scene.agent_yaw)
        self.pitch = float(self.cfg.agent.initial_pitch)
        self.sync()

    def _write_slot(self, i: int, obj: ObjectSpec) -> None:
        m = self.model
        scale = SIZE_SCALE[obj.size] * self.cfg.room.object_scale
        parts = shape_parts(obj.shape)
        rgb = COLOR_RGB[obj.color]
        corners = []
        for j, geom in enumerate(self.slot_geoms[i]):
            if j >= len(parts):
                m.geom_group[geom] = GROUP_HIDDEN
                continue
            part = parts[j]
            pos = np.asarray(part.pos) * scale
            quat = np.asarray(part.quat, dtype=float)
            m.geom_type[geom] = _KIND_TO_TYPE[part.kind]
            m.geom_group[geom] = GROUP_OBJECT
            m.geom_rgba[geom] = (*(ACCENT_RGB if part.accent else rgb), 1.0)
            if part.kind == "mesh":
                mesh = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MESH, mesh_name(obj.shape, j, obj.size))
                m.geom_dataid[geom] = mesh
                # MuJoCo re-centres mesh vertices on the mesh frame; compose that offset back in.
                pos = pos + quat_to_mat(quat) @ m.mesh_pos[mesh]
                mquat = np.empty(4)
                mujoco.mju_mulQuat(mquat, quat, m.mesh_quat[mesh])
                quat = mquat
                # Bounds in the mesh's own (re-centred, possibly rotated) frame, where MuJoCo's ray test reads them.
                adr, count = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
                verts = m.mesh_vert[adr : adr + count]
                lo, hi = verts.min(axis=0), verts.max(axis=0)
                aabb = np.concatenate([(lo + hi) / 2, (hi - lo) / 2])
                rbound = float(np.linalg.norm(verts, axis=1).max())
                m.geom_size[geom] = 1.0
            else:
                m.geom_dataid[geom] = -1
                size = np.zeros(3)
                size[: len(part.size)] = np.asarray(part.size) * scale
                m.geom_size[geom] = size
                half = part.local_half_extents() * scale
                aabb, rbound = np.concatenate([np.zeros(3), half]), float(np.linalg.norm(half))
            m.geom_pos[geom] = pos
            m.geom_quat[geom] = quat
            m.geom_aabb[geom] = aabb
            m.geom_rbound[geom] = rbound
            corners.append(part.corners() * scale)
        pts = np.concatenate(corners)
        self.obj_corners_local[i] = pts
        self.obj_centre_local[i] = (pts.min(axis=0) + pts.max(axis=0)) / 2
        self.obj_bound_radius[i] = float(np.linalg.norm(pts - self.obj_centre_local[i], axis=1).max())
        self.obj_targets_local[i] = _visit_targets(parts, scale, self.obj_centre_local[i])
        self.obj_rot[i] = rot_z(obj.yaw)
        self.obj_pos[i] = (obj.position[0], obj.position[1], 0.0)
        self._update_footprint(i)

    def _footprint_at(self, i: int, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """Object ``i``'s footprint circle (centre, radius) and its world corners (k, 3) at a pose."""
        world = self.obj_corners_local[i] @ rot.T + pos
        centre = (pos + rot @ self.obj_centre_local[i])[:2]
        return centre, float(np.hypot(*(world[:, :2] - centre).T).max()), world

    def _update_footprint(self, i: int) -> None:
        centre, radius, _ = self._footprint_at(i, self.obj_pos[i], self.obj_rot[i])
        self.fp_centre[i] = centre
        self.fp_radius[i] = radius
        self._moved.add(i)
        yaw = math.degrees(math.atan2(self.obj_rot[i][1, 0], self.obj_rot[i][0, 0]))
        o = self.objects[i]
        self.objects[i] = ObjectSpec(
            o.shape, o.color, o.size, (float(centre[0]), float(centre[1])), yaw, self.fp_radius[i]
        )

    def set_pose(
        self,
        position: tuple[float, float],
        yaw: float,
        pitch: float,
        object_poses: np.ndarray,
        held: int = -1,
    ) -> None:
        """Put the agent and the scene's objects where a running episode had them: the agent's (x, y), heading and
        pitch (degrees), each object's pose ``(n, 7)`` (:meth:`object_poses`) and the held object's slot (-1: none).

        With :meth:`set_scene` of the episode's objects first, this rebuilds the episode's room as it stood (a copy
        of it, for rendering what it would show under other actions)."""
        n = len(self.objects)
        if len(object_poses) < n:
            raise ValueError(f"{len(object_poses)} object poses for {n} objects")
        for i in range(n):
            self.obj_pos[i] = object_poses[i, :3]
            self.obj_rot[i] = quat_to_mat(np.asarray(object_poses[i, 3:], dtype=float))
            self._update_footprint(i)
        self.position = np.asarray(position, dtype=float).copy()
        self.yaw, self.pitch = float(yaw), float(pitch)
        self.held = None
        if held >= 0:
            rot = self.body_rot
            self.held = Held(held, rot.T @ self.obj_rot[held], rot.T @ (self.obj_pos[held] - self.camera_pos))
        self.sync()

    def replace_object(self, i: int, shape: str | None = None, color: str | None = None) -> ObjectSpec:
        """Give object ``i`` another colour and/or shape where it stands (the slot's geoms are rewritten in place, as a
        new episode rewrites them); returns its new :class:`ObjectSpec`.

        A new shape keeps the object's heading and the centre of its footprint; ``ValueError`` if its footprint
        would then leave the floor or overlap the agent or another object (the room is left as it was), or if the
        object is held (drop it first: its grip was taken on the old shape).
        """
        if not 0 <= i < len(self.objects):
            raise ValueError(f"no object {i}: the room has objects 0..{len(self.objects) - 1}")
        old = self.objects[i]
        new = ObjectSpec(shape or old.shape, color or old.color, old.size, old.position, old.yaw, old.radius)
        validate_object(new)
        if new.shape != old.shape and self.held is not None and self.held.slot == i:
            raise ValueError(f"the {old.color} {old.shape} is held: drop it before changing its shape")
        pos, rot = self.obj_pos[i].copy(), self.obj_rot[i].copy()
        centre = pos + rot @ self.obj_centre_local[i]
        saved = (self.obj_corners_local[i], self.obj_targets_local[i], self.obj_centre_local[i].copy())
        self.objects[i] = new
        self._write_slot(i, new)
        # _write_slot stands the shape upright at the spec's yaw: keep the pose it had, the footprint's centre fixed.
        self.obj_rot[i] = rot
        self.obj_pos[i] = pos
        self.obj_pos[i][:2] += (centre - (pos + rot @ self.obj_centre_local[i]))[:2]
        self._update_footprint(i)
        if new.shape != old.shape and not self._fits_where_it_stands(i):
            self.objects[i] = old
            self._write_slot(i, old)  # put the old shape back exactly
            self.obj_corners_local[i], self.obj_targets_local[i], self.obj_centre_local[i] = saved
            self.obj_rot[i], self.obj_pos[i] = rot, pos
            self._update_footprint(i)
            self.sync()
            raise ValueError(
                f"a {new.size} {new.shape} does not fit where the {old.color} {old.shape} stands (it would leave the "
                "floor or touch the agent or another object)"
            )
        self.sync()
        return self.objects[i]

    def _fits_where_it_stands(self, i: int) -> bool:
        """Object ``i``'s footprint lies on the floor, clear of the agent and of every other object."""
        centre, radius = self.fp_centre[i], float(self.fp_radius[i])
        if not circle_fits(self.cfg.room, centre, radius):
            return False
        if np.hypot(*(centre - self.position)) < radius + self.cfg.agent.radius:
            return False
        others = np.arange(len(self.objects)) != i
        gaps = np.hypot(*(self.fp_centre[others] - centre).T) - self.fp_radius[others] - radius
        return bool((gaps >= 0).all())

    # ----------------------------------------------------------------- named accessors
    @property
    def body_rot(self) -> np.ndarray:
        """The agent's body frame (columns: forward, left, up) including the camera's pitch."""
        return rot_z(self.yaw) @ rot_y(-self.pitch)

    @property
    def camera_pos(self) -> np.ndarray:
        return np.array([self.position[0], self.position[1], self.cfg.agent.eye_height])

    def visit_targets(self, i: int) -> np.ndarray:
        """World points of object ``i`` that a line-of-sight ray may aim at (k, 3)."""
        return self.obj_targets_local[i] @ self.obj_rot[i].T + self.obj_pos[i]

    def object_poses(self) -> np.ndarray:
        """Every slot's 3D pose (max_objects, 7): position of the shape frame's origin, then quaternion (w, x, y, z).

        Unused slots are zeros.  Unlike ``ObjectSpec`` this keeps a lifted or tilted object's full pose.
        """
        out = np.zeros((self.cfg.max_objects, 7))
        for i in range(len(self.objects)):
            out[i, :3] = self.obj_pos[i]
            out[i, 3:] = mat_to_quat(self.obj_rot[i])
        return out

    def object_centres(self) -> np.ndarray:
        """World centres of the objects' bounding boxes (n, 3)."""
        return self.obj_pos + np.einsum("nij,nj->ni", self.obj_rot, self.obj_centre_local)

    def sync(self) -> None:
        """Copy the kinematic state into MuJoCo and update the geoms' and cameras' poses."""
        d = self.data
        d.mocap_pos[self.agent_mocap] = self.camera_pos
        d.mocap_quat[self.agent_mocap] = mat_to_quat(self.body_rot)
        for i in self._moved:
            d.mocap_pos[self.slot_mocap[i]] = self.obj_pos[i]
            d.mocap_quat[self.slot_mocap[i]] = mat_to_quat(self.obj_rot[i])
        self._moved.clear()
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)

    def ray(self, origin: np.ndarray, direction: np.ndarray) -> tuple[int, float]:
        """(slot hit or -1 for walls and nothing, distance) of a ray against the room's geoms."""
        geom = np.zeros(1, np.int32)
        dist = mujoco.mj_ray(self.model, self.data, origin, direction, _RAY_GROUPS, 1, self.agent_body, geom)
        if geom[0] < 0:
            return -1, math.inf
        return int(self.geom_slot[geom[0]]), float(dist)

    # ----------------------------------------------------------------- collisions
    def depths(self, position: np.ndarray, held: Held | None) -> np.ndarray:
        """How deep the agent's body at ``position`` cuts into the walls (entry 0) and each object; <= 0 is free."""
        room, r = self.cfg.room, self.cfg.agent.radius
        x, y = position
        out = np.full(1 + len(self.objects), -np.inf)
        out[0] = max(r - x, r - y, x + r - room.width, y + r - room.depth, r - float(distance_to_cut(room, position)))
        if self.objects:
            out[1:] = r + self.fp_radius - np.hypot(*(self.fp_centre - position).T)
            if held is not None:
                out[1 + held.slot] = -np.inf  # a carried object moves with the body
        return out

    def _held_pose(self, held: Held, position: np.ndarray, body_rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cam = np.array([position[0], position[1], self.cfg.agent.eye_height])
        return cam + body_rot @ held.pos, body_rot @ held.rot

    def _held_fits(self, held: Held, position: np.ndarray, body_rot: np.ndarray) -> bool:
        """A held object stays above the floor, inside the walls, clear of the other objects and of the body."""
        i = held.slot
        centre, radius, world = self._footprint_at(i, *self._held_pose(held, position, body_rot))
        if world[:, 2].min() < -1e-6:
            return False
        if not circle_fits(self.cfg.room, centre, radius):
            return False
        if np.hypot(*(centre - position)) < radius + self.cfg.agent.radius - 1e-9:
            return False
        others = np.arange(len(self.objects)) != i
        gaps = np.hypot(*(self.fp_centre[others] - centre).T) - self.fp_radius[others] - radius
        return bool((gaps >= -1e-9).all())

    def _accept(self, position: np.ndarray, body_rot: np.ndarray) -> bool:
        """A move may not cut deeper into any one obstacle (so it can always back out of an overlap)."""
        if self.held is not None and not self._held_fits(self.held, position, body_rot):
            return False
        before = np.maximum(self.depths(self.position, self.held), 0.0)
        return bool((self.depths(position, self.held) <= before + 1e-9).all())

    # ----------------------------------------------------------------- actions
    def apply(self, spec: ActionSpec) -> None:
        """Advance the kinematic state by one step of an action."""
        a = self.cfg.agent
        if spec.grab and self.held is None:
            self._try_grab()
        elif not spec.grab and self.held is not None:
            self._drop()
        if spec.turn or spec.tilt:
            yaw = self.yaw - spec.turn * a.turn_step
            pitch = float(np.clip(self.pitch + spec.tilt * a.pitch_step, -a.pitch_limit, a.pitch_limit))
            rot = rot_z(yaw) @ rot_y(-pitch)
            if self.held is None or self._held_fits(self.held, self.position, rot):
                self.yaw, self.pitch = (yaw + 180.0) % 360.0 - 180.0, pitch
        if spec.forward or spec.right:
            c, s = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
            step = a.move_step * (spec.forward * np.array([c, s]) + spec.right * np.array([s, -c]))
            rot = self.body_rot
            # Slide along walls and objects: the full step, else each axis alone.
            for delta in (step, step * (1, 0), step * (0, 1)):
                if np.any(delta) and self._accept(self.position + delta, rot):
                    self.position = self.position + delta
                    break
        if self.held is not None and (spec.spin[1] or spec.push):
            self._manipulate(spec)
        if self.held is not None:
            pos, rot = self._held_pose(self.held, self.position, self.body_rot)
            self.obj_pos[self.held.slot], self.obj_rot[self.held.slot] = pos, rot
            self._update_footprint(self.held.slot)

    def _try_grab(self) -> None:
        rot = self.body_rot
        slot, dist = self.ray(self.camera_pos, rot[:, 0].copy())
        if slot < 0 or dist > self.cfg.agent.reach:
            return
        rel_rot = rot.T @ self.obj_rot[slot]
        held = Held(slot, rel_rot, rot.T @ (self.obj_pos[slot] - self.camera_pos))
        # Lift it off the floor (as a hand would), where it fits, so that it can be spun.
        lifted = Held(slot, rel_rot, held.pos + rot.T @ np.array([0.0, 0.0, self.cfg.agent.grab_lift]))
        self.held = lifted if self._held_fits(lifted, self.position, rot) else held

    def _manipulate(self, spec: ActionSpec) -> None:
        held, a = self.held, self.cfg.agent
        assert held is not None
        local_c = self.obj_centre_local[held.slot]
        centre = held.pos + held.rot @ local_c  # the object's centre, body frame
        rot = held.rot
        if spec.spin[1]:
            axis, sign = spec.spin
            rot = (rot_z, rot_y, rot_x)[axis](sign * a.spin_step) @ rot
        if spec.push:
            # Between hold_min from the object's surface (the camera never enters it) and reach
            # (or where it already is, if grabbed at the edge of reach).
            dist = float(np.linalg.norm(centre))
            near = a.hold_min + self.obj_bound_radius[held.slot]
            new = float(np.clip(dist + spec.push * a.hold_step, min(near, dist), max(a.reach, dist)))
            centre = centre * (new / max(dist, 1e-9))
        candidate = Held(held.slot, rot, centre - rot @ local_c)
        if self._held_fits(candidate, self.position, self.body_rot):
            self.held = candidate

    def _drop(self) -> None:
        """Release the held object: it falls straight down until its lowest point meets the floor."""
        held = self.held
        assert held is not None
        i = held.slot
        world = self.obj_corners_local[i] @ self.obj_rot[i].T + self.obj_pos[i]
        self.obj_pos[i][2] -= world[:, 2].min()
        self.held = None
        self._update_footprint(i)

    def visible_pixels(self, segmentation: np.ndarray) -> np.ndarray:
        """Pixels of each object in a segmentation image of geom ids (n,)."""
        ids = segmentation[segmentation >= 0]
        slots = self.geom_slot[ids]
        slots = slots[slots >= 0]
        return np.bincount(slots, minlength=self.cfg.max_objects)[: len(self.objects)]

"""MuJoCo geoms as triangle meshes for the viser view: floor, walls and the objects' parts.

Primitives (box, sphere, capsule, cylinder, ellipsoid) are meshed with trimesh in MuJoCo's size
conventions (half-sizes, shafts along z); mesh geoms keep the compiled model's vertices and faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from env.physics import RoomPhysics
from env.room import GROUP_HIDDEN, GROUP_ROOM

# OpenCV camera axes (x right, y down, z forward), which viser's frustum uses, in the agent's body
# frame (x forward, y left, z up); MuJoCo's ego camera looks down its -z with y up.
BODY_TO_OPENCV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_G = mujoco.mjtGeom


@dataclass(frozen=True)
class MeshPart:
    """One geom as a triangle mesh in its parent's frame."""

    vertices: np.ndarray
    """(V, 3) float32 vertices in the geom's frame, metres."""
    faces: np.ndarray
    """(F, 3) uint32 vertex indices."""
    position: np.ndarray
    """The geom's origin in its parent's frame."""
    wxyz: np.ndarray
    """The geom's orientation in its parent's frame."""
    rgb: tuple[int, int, int]
    """Colour, 0..255."""
    flat: bool
    """Flat shading (boxes and meshes) rather than smooth (round primitives)."""


def geom_mesh(model: mujoco.MjModel, geom: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a geom in its own frame, MuJoCo's size conventions (half-sizes, z-axis shafts)."""
    kind, size = int(model.geom_type[geom]), model.geom_size[geom]
    if kind == _G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[geom])
        v0, f0 = model.mesh_vertadr[mesh], model.mesh_faceadr[mesh]
        vertices = model.mesh_vert[v0 : v0 + model.mesh_vertnum[mesh]]
        return vertices.astype(np.float32), model.mesh_face[f0 : f0 + model.mesh_facenum[mesh]].astype(np.uint32)
    if kind == _G.mjGEOM_BOX:
        m = trimesh.creation.box(extents=2 * size)
    elif kind == _G.mjGEOM_SPHERE:
        m = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif kind == _G.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.vertices = m.vertices * size
    elif kind == _G.mjGEOM_CAPSULE:
        m = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=(12, 12))
    elif kind == _G.mjGEOM_CYLINDER:
        m = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=20)
    else:
        raise ValueError(f"geom {geom} has type {kind}, which the viser view cannot draw")
    return np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32)


def geom_part(model: mujoco.MjModel, geom: int) -> MeshPart:
    """A geom as a :class:`MeshPart` (pose relative to its body)."""
    vertices, faces = geom_mesh(model, geom)
    kind = int(model.geom_type[geom])
    rgb = tuple(int(round(255 * c)) for c in model.geom_rgba[geom][:3])
    flat = kind in (_G.mjGEOM_BOX, _G.mjGEOM_MESH)
    return MeshPart(vertices, faces, model.geom_pos[geom].copy(), model.geom_quat[geom].copy(), rgb, flat)  # type: ignore[arg-type]


def room_parts(model: mujoco.MjModel) -> dict[str, MeshPart]:
    """The floor and walls: the world body's geoms of the room group, by name (the ceiling is left out)."""
    out = {}
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0 and model.geom_group[g] == GROUP_ROOM:
            out[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)] = geom_part(model, g)
    return out


def object_parts(physics: RoomPhysics, slot: int) -> list[MeshPart]:
    """The visible geoms of an object slot, posed in the object's frame."""
    m = physics.model
    return [geom_part(m, int(g)) for g in physics.slot_geoms[slot] if m.geom_group[g] != GROUP_HIDDEN]

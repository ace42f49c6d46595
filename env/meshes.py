"""Small procedural meshes for the shape catalogue (paper, Appendix table "Randomization of objects").

Every generator returns a closed, outward-facing triangle :class:`Mesh` (faces wind
counter-clockwise seen from outside): MuJoCo renders a mesh's faces as given, and a
closed, positively oriented mesh also gives MuJoCo a positive volume for its inertia.
Meshes can be merged (``a + b``) so that several pieces of one colour cost a single
geom -- rendering cost grows with the number of geoms far more than with triangles.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from env.catalog import Part, euler_to_quat, quat_to_mat

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Mesh:
    """Triangle mesh: ``vertices`` (N x 3 float) and ``faces`` (M x 3 int, CCW seen from outside)."""

    vertices: np.ndarray
    faces: np.ndarray

    def __add__(self, other: Mesh) -> Mesh:
        return Mesh(
            np.concatenate([self.vertices, other.vertices]),
            np.concatenate([self.faces, other.faces + len(self.vertices)]),
        )

    def moved(self, pos: Sequence[float] = (0.0, 0.0, 0.0), euler: Sequence[float] = (0.0, 0.0, 0.0)) -> Mesh:
        """The mesh rotated by intrinsic x-y-z Euler angles (degrees) about its origin, then translated."""
        rot = quat_to_mat(euler_to_quat(tuple(float(a) for a in euler)))
        return Mesh(self.vertices @ rot.T + np.asarray(pos, dtype=float), self.faces)

    def scaled(self, sx: float, sy: float, sz: float) -> Mesh:
        """The mesh scaled per axis; a mirroring scale flips the faces to keep them outward."""
        v = self.vertices * np.array([sx, sy, sz])
        return Mesh(v, self.faces if sx * sy * sz > 0 else self.faces[:, ::-1])

    def volume(self) -> float:
        """Signed volume: positive when the faces point outward."""
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)

    def part(self, accent: bool = False) -> Part:
        """The mesh as a catalogue :class:`Part` (vertices already in the shape frame)."""
        return Part(
            "mesh",
            vertices=tuple(tuple(float(c) for c in v) for v in self.vertices),
            faces=tuple(tuple(int(i) for i in f) for f in self.faces),
            accent=accent,
        )


def merge(meshes: Sequence[Mesh]) -> Mesh:
    """All meshes as one (disconnected pieces are fine for MuJoCo's renderer)."""
    out = meshes[0]
    for m in meshes[1:]:
        out = out + m
    return out


def _outward(vertices: np.ndarray, faces: list[tuple[int, int, int]]) -> Mesh:
    # Generators build one consistently wound closed surface; which way it winds depends
    # on the direction of the caller's profile, so fix the sign once here.
    mesh = Mesh(np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int64).reshape(-1, 3))
    return mesh if mesh.volume() >= 0 else Mesh(mesh.vertices, mesh.faces[:, ::-1].copy())


def box(
    half: Sequence[float], pos: Sequence[float] = (0.0, 0.0, 0.0), euler: Sequence[float] = (0.0, 0.0, 0.0)
) -> Mesh:
    """An axis-aligned box of half-extents ``half`` (8 vertices), then moved."""
    hx, hy, hz = half
    v = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    # vertex index = 4*ix + 2*iy + iz
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return _outward(v, faces).moved(pos, euler)


def loft(rings: Sequence[np.ndarray], cap_start: bool = True, cap_end: bool = True, closed: bool = False) -> Mesh:
    """Surface through rings of equal vertex count (each K x 3, in order), capped by centre fans.

    ``closed`` joins the last ring back to the first (a torus-like tube, no caps).  A ring
    whose points coincide is kept as one pole vertex, so cones and domes have no slivers.
    """
    verts: list[np.ndarray] = []
    index: list[list[int]] = []
    for ring in rings:
        ring = np.asarray(ring, dtype=float)
        if np.ptp(ring, axis=0).max() < 1e-12:
            index.append([len(verts)] * len(ring))
            verts.append(ring[0])
        else:
            index.append(list(range(len(verts), len(verts) + len(ring))))
            verts.extend(ring)
    k = len(index[0])
    faces: list[tuple[int, int, int]] = []
    pairs = list(zip(index, index[1:] + (index[:1] if closed else []), strict=False))
    for lo, hi in pairs:
        for j in range(k):
            a, b, c, d = lo[j], lo[(j + 1) % k], hi[(j + 1) % k], hi[j]
            for tri in ((a, b, c), (a, c, d)):
                if len(set(tri)) == 3:
                    faces.append(tri)
    if not closed:
        # rings wind counter-clockwise about the direction of travel, so the start cap's
        # fan runs backwards and the end cap's forwards; _outward settles the global sign
        for ids, wanted, backwards in ((index[0], cap_start, True), (index[-1], cap_end, False)):
            if wanted and len(set(ids)) > 1:
                centre = len(verts)
                verts.append(np.mean([verts[i] for i in ids], axis=0))
                for j in range(k):
                    a, b = ids[j], ids[(j + 1) % k]
                    faces.append((centre, b, a) if backwards else (centre, a, b))
    return _outward(np.array(verts), faces)


def circle(radius_x: float, radius_y: float, z: float, segments: int, phase: float = 0.0) -> np.ndarray:
    """An ellipse of ``segments`` points in the plane at height ``z``."""
    t = phase + np.arange(segments) * 2 * math.pi / segments
    return np.stack([radius_x * np.cos(t), radius_y * np.sin(t), np.full(segments, z)], axis=1)


def superellipse(
    a: float, b: float, z: float, segments: int, power: float = 4.0, phase: float | None = None
) -> np.ndarray:
    """A rounded rectangle |x/a|^p + |y/b|^p = 1 of ``segments`` points at height ``z``.

    ``power`` < 1 gives a star with concave sides (a pillow's plan, turned 45 degrees).
    The default ``phase`` puts no point on the axes, so p > 2 corners stay rounded.
    """
    t = np.arange(segments) * 2 * math.pi / segments + (math.pi / segments if phase is None else phase)
    c, s = np.cos(t), np.sin(t)
    e = 2.0 / power
    return np.stack([a * np.sign(c) * np.abs(c) ** e, b * np.sign(s) * np.abs(s) ** e, np.full(segments, z)], axis=1)


def lathe(
    profile: Sequence[tuple[float, float]],
    segments: int = 16,
    sy: float = 1.0,
    phase: float = 0.0,
    closed: bool = False,
) -> Mesh:
    """Surface of revolution about z of a (radius, z) polyline; ends on the axis become poles.

    ``sy`` squashes the y radius (oval vessels); ``segments`` = 6 gives hexagonal bodies;
    ``closed`` treats the profile as a loop off the axis (rings, tape rolls, lamp shades).
    """
    rings = [circle(r, r * sy, z, segments, phase) for r, z in profile]
    return loft(rings, closed=closed)


def cylinder(radius: float, z0: float, z1: float, segments: int = 12) -> Mesh:
    """A capped cylinder about z from ``z0`` to ``z1`` (a frustum-free lathe)."""
    return lathe([(0.0, z0), (radius, z0), (radius, z1), (0.0, z1)], segments)


def frustum(r0: float, r1: float, z0: float, z1: float, segments: int = 12) -> Mesh:
    """A truncated cone about z, radius ``r0`` at ``z0`` and ``r1`` at ``z1`` (``r1`` = 0: a cone)."""
    return lathe([(0.0, z0), (r0, z0), (r1, z1), (0.0, z1)], segments)


def dome(radius: float, z0: float = 0.0, segments: int = 12, stacks: int = 4) -> Mesh:
    """A half-sphere standing on its flat face at ``z0``."""
    prof = [(0.0, z0)] + [
        (radius * math.cos(math.pi / 2 * i / stacks), z0 + radius * math.sin(math.pi / 2 * i / stacks))
        for i in range(stacks + 1)
    ]
    return lathe(prof, segments)


def wedge(width: float, height: float, half_length: float, apex: float = 0.5) -> Mesh:
    """A triangular prism along y: base ``width`` on z = 0 (centred on x = 0), ridge at ``height``.

    ``apex`` places the ridge across the base (0.5: symmetric roof, 0 or 1: a ramp).
    """
    tri = [(-width / 2, 0.0), (width / 2, 0.0), (-width / 2 + apex * width, height)]
    return extrude(tri, half_length, axis="y")


def sheet(
    half_x: float,
    half_y: float,
    thickness: float,
    height: Callable[[np.ndarray, np.ndarray], np.ndarray],
    n: int = 7,
) -> Mesh:
    """A thin cloth: an n x n grid whose top follows ``height(x, y)``, thickened downwards."""
    u = np.linspace(-half_x, half_x, n)
    v = np.linspace(-half_y, half_y, n)
    gx, gy = np.meshgrid(u, v, indexing="ij")
    top = np.stack([gx, gy, height(gx, gy)], axis=-1).reshape(-1, 3)
    bottom = top - np.array([0.0, 0.0, thickness])
    verts = np.concatenate([top, bottom])
    off = n * n
    faces: list[tuple[int, int, int]] = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            faces += [(a, b, c), (a, c, d), (a + off, c + off, b + off), (a + off, d + off, c + off)]
    # boundary walk, counter-clockwise seen from above
    edge = (
        [i * n for i in range(n - 1)]
        + [(n - 1) * n + j for j in range(n - 1)]
        + [i * n + n - 1 for i in range(n - 1, 0, -1)]
        + [j for j in range(n - 1, 0, -1)]
    )
    for k in range(len(edge)):
        a, b = edge[k], edge[(k + 1) % len(edge)]
        faces += [(a, a + off, b + off), (a, b + off, b)]
    return _outward(verts, faces)


def sphere(radius: float, segments: int = 14, stacks: int = 7, center: Sequence[float] = (0.0, 0.0, 0.0)) -> Mesh:
    """A UV sphere: rounder than MuJoCo's primitive at the coarse tessellation used for speed."""
    profile = [
        (radius * math.sin(math.pi * i / stacks), -radius * math.cos(math.pi * i / stacks)) for i in range(stacks + 1)
    ]
    return lathe(profile, segments).moved(center)


def ellipsoid(
    semi: Sequence[float],
    center: Sequence[float] = (0.0, 0.0, 0.0),
    euler: Sequence[float] = (0.0, 0.0, 0.0),
    segments: int = 10,
    stacks: int = 5,
) -> Mesh:
    """An ellipsoid of semi-axes ``semi`` (a scaled UV sphere), then moved."""
    return sphere(1.0, segments, stacks).scaled(*semi).moved(center, euler)


def _triangulate(poly: np.ndarray) -> list[tuple[int, int, int]]:
    """Ear-clipping of a simple polygon given counter-clockwise (n x 2)."""
    idx = list(range(len(poly)))
    tris: list[tuple[int, int, int]] = []

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    guard = 0
    while len(idx) > 3 and guard < 10000:
        guard += 1
        for k in range(len(idx)):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = poly[i0], poly[i1], poly[i2]
            if cross(a, b, c) <= 1e-12:
                continue
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = poly[j]
                if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append((i0, i1, i2))
                idx.pop(k)
                break
        else:
            raise ValueError("polygon is not simple; cannot triangulate")
    tris.append((idx[0], idx[1], idx[2]))
    # a self-intersecting outline can still be clipped into ears; its triangles then
    # cover more than the polygon's area
    covered = sum(abs(cross(poly[a], poly[b], poly[c])) for a, b, c in tris) / 2
    area = abs(float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))) / 2
    if not math.isclose(covered, area, rel_tol=1e-6, abs_tol=1e-12):
        raise ValueError("polygon is not simple; cannot triangulate")
    return tris


def extrude(polygon: Sequence[tuple[float, float]], half_depth: float, axis: str = "y") -> Mesh:
    """A prism: a simple polygon drawn in the plane normal to ``axis``, thickened +-``half_depth``.

    For ``axis="y"`` the polygon is (x, z) -- a side silhouette; ``"z"`` takes (x, y), a
    plan; ``"x"`` takes (y, z), a front view.  The caps may be non-convex (ear clipping).
    """
    p = np.asarray(polygon, dtype=float)
    area = 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
    if area < 0:
        p = p[::-1]
    n = len(p)
    tris = _triangulate(p)
    # build in (u, v, w) with w the extrusion axis, then map to x, y, z
    uvw = np.concatenate([np.c_[p, np.full(n, -half_depth)], np.c_[p, np.full(n, half_depth)]])
    faces: list[tuple[int, int, int]] = []
    faces += [(a + n, b + n, c + n) for a, b, c in tris]  # top cap (+w), CCW seen from +w
    faces += [(a, c, b) for a, b, c in tris]  # bottom cap
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, j + n), (i, j + n, i + n)]
    if axis == "z":
        verts = uvw
    elif axis == "y":
        # (u, v, w) = (x, z, y): a left-handed swap, so flip the winding (done by _outward)
        verts = uvw[:, [0, 2, 1]]
    elif axis == "x":
        verts = uvw[:, [2, 0, 1]]
    else:
        raise ValueError(f"axis must be 'x', 'y' or 'z', got {axis!r}")
    return _outward(verts, faces)


def _frames(path: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Normal and binormal along a polyline by parallel transport (no twisting)."""
    n = len(path)
    if closed:
        tangents = np.roll(path, -1, axis=0) - np.roll(path, 1, axis=0)
    else:
        tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(tangents[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal = np.cross(tangents[0], ref)
    normal /= np.linalg.norm(normal)
    normals, binormals = [], []
    for i in range(n):
        t = tangents[i]
        normal = normal - t * float(normal @ t)
        normal /= np.linalg.norm(normal)
        normals.append(normal)
        binormals.append(np.cross(t, normal))
    return np.array(normals), np.array(binormals)


def tube(path: Sequence[Sequence[float]], radius: float, sides: int = 5, closed: bool = False) -> Mesh:
    """A tube of ``sides``-gon cross-section swept along a 3-D polyline (capped unless ``closed``)."""
    p = np.asarray(path, dtype=float)
    normals, binormals = _frames(p, closed)
    ang = np.arange(sides) * 2 * math.pi / sides
    rings = [
        p[i] + radius * (np.cos(ang)[:, None] * normals[i] + np.sin(ang)[:, None] * binormals[i]) for i in range(len(p))
    ]
    return loft(rings, closed=closed)


def torus(major: float, minor: float, segments: int = 20, sides: int = 5, sy: float = 1.0) -> Mesh:
    """A ring in the xy plane (centre line an ellipse of radii ``major``, ``major * sy``)."""
    t = np.arange(segments) * 2 * math.pi / segments
    path = np.stack([major * np.cos(t), major * sy * np.sin(t), np.zeros(segments)], axis=1)
    return tube(path, minor, sides, closed=True)


def arc(radius: float, start_deg: float, end_deg: float, n: int, plane: str = "xz") -> np.ndarray:
    """Points of a circular arc about the origin in the given coordinate plane."""
    t = np.radians(np.linspace(start_deg, end_deg, n))
    a, b = radius * np.cos(t), radius * np.sin(t)
    zero = np.zeros(n)
    if plane == "xz":
        return np.stack([a, zero, b], axis=1)
    if plane == "xy":
        return np.stack([a, b, zero], axis=1)
    if plane == "yz":
        return np.stack([zero, a, b], axis=1)
    raise ValueError(f"plane must be 'xz', 'xy' or 'yz', got {plane!r}")

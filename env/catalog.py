"""The object catalogue of the paper's room (Appendix "Environment", Table 5).

50 shape types, 10 colours and 3 sizes.  A shape is a list of :class:`Part`s --
MuJoCo primitives or small generated meshes -- in a shape-local frame.  Shapes are
normalised (:func:`normalised_parts`) so that every shape has the same largest
extent, stands on z = 0 and is centred on its footprint: neither size nor colour
tells the type away, only the form does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

#: The 10 object colours of the paper, in a fixed order, with the RGB used to render them.
COLOR_RGB: dict[str, tuple[float, float, float]] = {
    "aquamarine": (0.40, 0.95, 0.78),
    "blue": (0.08, 0.22, 0.95),
    "green": (0.10, 0.62, 0.12),
    "magenta": (0.92, 0.05, 0.88),
    "orange": (1.00, 0.50, 0.00),
    "purple": (0.42, 0.12, 0.62),
    "pink": (1.00, 0.62, 0.74),
    "red": (0.85, 0.04, 0.04),
    "white": (0.96, 0.96, 0.96),
    "yellow": (1.00, 0.92, 0.05),
}
COLORS: list[str] = list(COLOR_RGB)

#: The 3 object sizes and their scale relative to ``RoomConfig.object_scale``.
SIZE_SCALE: dict[str, float] = {"small": 0.6, "medium": 0.8, "large": 1.0}
SIZES: list[str] = list(SIZE_SCALE)

#: Colour of "accent" parts (screens, tyres, eyes): a neutral near-black that no
#: object colour can be confused with.
ACCENT_RGB: tuple[float, float, float] = (0.10, 0.10, 0.11)

PRIMITIVE_KINDS = ("box", "sphere", "capsule", "cylinder", "ellipsoid")


def euler_to_quat(euler_deg: tuple[float, float, float]) -> np.ndarray:
    """Quaternion (w, x, y, z) of intrinsic x-y-z Euler angles in degrees (MuJoCo's default)."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, angle in enumerate(euler_deg):
        if angle == 0:
            continue
        half = math.radians(angle) / 2
        r = np.zeros(4)
        r[0] = math.cos(half)
        r[1 + axis] = math.sin(half)
        q = quat_mul(q, r)
    return q


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class Part:
    """One rigid piece of a shape, in the shape's local frame (z up, metres before normalisation).

    ``kind`` is a MuJoCo primitive (``size`` with MuJoCo's semantics: half-extents for a
    box, radius for a sphere, (radius, half-length) for capsule and cylinder, semi-axes
    for an ellipsoid) or ``"mesh"`` (``vertices`` N x 3 and ``faces`` M x 3; without
    faces MuJoCo uses the vertices' convex hull).  ``accent`` parts are drawn in
    :data:`ACCENT_RGB` instead of the object's colour.
    """

    kind: str
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accent: bool = False
    vertices: tuple[tuple[float, float, float], ...] | None = None
    faces: tuple[tuple[int, int, int], ...] | None = None
    quat: tuple[float, float, float, float] = field(default=(1.0, 0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        if self.kind not in PRIMITIVE_KINDS + ("mesh",):
            raise ValueError(f"unknown part kind {self.kind!r}; expected one of {PRIMITIVE_KINDS + ('mesh',)}")
        if self.kind == "mesh" and not self.vertices:
            raise ValueError("a mesh part needs vertices")
        if self.euler != (0.0, 0.0, 0.0) and self.quat == (1.0, 0.0, 0.0, 0.0):
            object.__setattr__(self, "quat", tuple(euler_to_quat(self.euler)))

    def local_half_extents(self) -> np.ndarray:
        """Half-extents of the part's axis-aligned box in its own frame."""
        s = self.size
        if self.kind == "box" or self.kind == "ellipsoid":
            return np.array(s[:3], dtype=float)
        if self.kind == "sphere":
            return np.full(3, s[0], dtype=float)
        if self.kind == "capsule":
            return np.array([s[0], s[0], s[0] + s[1]], dtype=float)
        if self.kind == "cylinder":
            return np.array([s[0], s[0], s[1]], dtype=float)
        v = np.asarray(self.vertices, dtype=float)
        return np.abs(v).max(axis=0)  # mesh vertices are about the part's origin

    def corners(self) -> np.ndarray:
        """The 8 corners of the part's bounding box, in the shape frame (8 x 3)."""
        if self.kind == "mesh":
            local = np.asarray(self.vertices, dtype=float)
        else:
            h = self.local_half_extents()
            local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        return local @ quat_to_mat(np.asarray(self.quat)).T + np.asarray(self.pos)

    def scaled(self, scale: float, offset: np.ndarray) -> Part:
        """The part translated by ``offset`` and then uniformly scaled by ``scale``."""
        pos = tuple(float(x) for x in (np.asarray(self.pos) + offset) * scale)
        size = tuple(float(x) * scale for x in self.size)
        verts = None
        if self.vertices is not None:
            verts = tuple(tuple(float(c) * scale for c in v) for v in self.vertices)
        return replace(self, pos=pos, size=size, vertices=verts)


def bounds(parts: list[Part]) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (lo, hi) of a list of parts in the shape frame."""
    pts = np.concatenate([p.corners() for p in parts])
    return pts.min(axis=0), pts.max(axis=0)


def normalised_parts(parts: list[Part], extent: float = 1.0) -> list[Part]:
    """Parts moved to stand on z = 0, centred on their footprint, largest extent ``extent``."""
    lo, hi = bounds(parts)
    offset = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    scale = extent / float((hi - lo).max())
    return [p.scaled(scale, offset) for p in parts]

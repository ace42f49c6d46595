"""Procedural scenes: which objects an episode has and where they stand.

Paper, Appendix "Object creation and placement".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np

from env.catalog import COLORS, SIZE_SCALE, SIZES
from env.config import EnvConfig, RoomConfig
from env.shapes import SHAPES, shape_parts


@dataclass(frozen=True)
class ObjectSpec:
    """One object of a scene: its type, colour, size and pose on the floor."""

    shape: str
    """One of ``env.SHAPES``."""
    color: str
    """One of ``env.COLORS``."""
    size: str
    """One of ``env.SIZES``."""
    position: tuple[float, float]
    """Centre of the object's footprint on the floor (x, y), metres."""
    yaw: float
    """Rotation about the vertical axis, degrees."""
    radius: float
    """Radius of the object's footprint circle (for placement and collisions), metres."""


def validate_object(obj: ObjectSpec) -> None:
    """Raise a ``ValueError`` naming an unknown shape, colour or size of an object."""
    for what, value, known in (("shape", obj.shape, SHAPES), ("color", obj.color, COLORS), ("size", obj.size, SIZES)):
        if value not in known:
            raise ValueError(f"unknown {what} {value!r}; known {what}s: {', '.join(known)}")


class PlacementError(ValueError):
    """No scene satisfying the placement rules (and the constraint hook) was found."""


@dataclass(frozen=True)
class Scene:
    """The objects of an episode and where the agent starts."""

    objects: list[ObjectSpec]
    """The episode's objects, in slot order."""
    agent_position: tuple[float, float]
    """The agent's starting position (x, y), metres."""
    agent_yaw: float
    """The agent's starting heading, degrees (0 looks along +x)."""


Constraint = Callable[[list[ObjectSpec]], bool]
_PLACEMENT_RETRIES = 20


def footprint_radius(shape: str, size: str, room: RoomConfig) -> float:
    """Radius of the circle around an upright object's footprint, whatever its yaw, metres."""
    return _unit_footprint(shape) * SIZE_SCALE[size] * room.object_scale


@cache
def _unit_footprint(shape: str) -> float:
    corners = np.concatenate([p.corners() for p in shape_parts(shape)])
    return float(np.hypot(corners[:, 0], corners[:, 1]).max())


def distance_to_cut(room: RoomConfig, xy: np.ndarray) -> np.ndarray:
    """Distance from points (..., 2) to the rectangle cut out of the room's corner."""
    x0, y0 = room.width - room.cut_width, room.depth - room.cut_depth
    dx = np.maximum(x0 - xy[..., 0], 0.0)
    dy = np.maximum(y0 - xy[..., 1], 0.0)
    if room.cut_width == 0 or room.cut_depth == 0:
        return np.full(xy.shape[:-1], np.inf)
    return np.hypot(dx, dy)


def circle_fits(room: RoomConfig, xy: np.ndarray, radius: float | np.ndarray) -> np.ndarray:
    """Whether circles of ``radius`` centred at ``xy`` (..., 2) lie inside the L-shaped floor."""
    x, y = xy[..., 0], xy[..., 1]
    inside = (x >= radius) & (x <= room.width - radius) & (y >= radius) & (y <= room.depth - radius)
    return inside & (distance_to_cut(room, xy) >= radius)


def _uniform_in_room(rng: np.random.Generator, room: RoomConfig, margin: float, count: int = 64) -> np.ndarray:
    """Up to ``count`` points drawn uniformly where a circle of radius ``margin`` fits (k, 2)."""
    lo, hi = [margin, margin], [room.width - margin, room.depth - margin]
    if hi[0] <= lo[0] or hi[1] <= lo[1]:
        return np.zeros((0, 2))
    xy = rng.uniform(lo, hi, size=(count, 2))
    return xy[circle_fits(room, xy, margin)]


def check_capacity(cfg: EnvConfig) -> None:
    """Raise a ``ValueError`` when ``max_objects`` cannot possibly fit in the room."""
    clearance = 2 * cfg.agent.radius + cfg.room.object_gap
    typical = 0.5 * cfg.room.object_scale * SIZE_SCALE["medium"]  # a medium object's footprint radius
    needed = (cfg.max_objects + 1) * math.pi * (typical + clearance / 2) ** 2
    if needed > 0.6 * cfg.room.area:
        raise ValueError(
            f"{cfg.max_objects} objects do not fit in a room of {cfg.room.area:.1f} m^2 with object_scale "
            f"{cfg.room.object_scale} m (they need about {needed / 0.6:.1f} m^2): lower max_objects or "
            "object_scale, or enlarge the room"
        )


def _place(rng: np.random.Generator, cfg: EnvConfig, kinds: list[tuple[str, str, str]]) -> Scene | None:
    """One attempt at placing objects and the agent with clear passages around every object.

    Keeping a gap of one agent diameter (plus ``object_gap``) between any two objects and
    between objects and walls makes the inflated obstacles disjoint, so the free space is
    connected and every object can be reached.
    """
    room, agent_r = cfg.room, cfg.agent.radius
    clearance = 2 * agent_r + room.object_gap
    starts = _uniform_in_room(rng, room, agent_r + room.object_gap, count=8)
    if len(starts) == 0:
        return None
    agent_xy = starts[0]
    centres = np.zeros((len(kinds) + 1, 2))
    radii = np.zeros(len(kinds) + 1)
    centres[0], radii[0] = agent_xy, agent_r - clearance / 2  # the agent needs only its own radius of room
    objects = []
    for k, (shape, color, size) in enumerate(kinds, start=1):
        r = footprint_radius(shape, size, room)
        # 128 candidate spots at once; take the first that keeps every gap.
        xy = _uniform_in_room(rng, room, r + clearance, count=128)
        gaps = np.linalg.norm(xy[:, None, :] - centres[None, :k], axis=-1) - radii[:k] - r
        ok = np.flatnonzero((gaps >= clearance).all(axis=1))
        if ok.size == 0:
            return None
        centres[k], radii[k] = xy[ok[0]], r
        yaw = float(rng.uniform(-180.0, 180.0))
        objects.append(ObjectSpec(shape, color, size, (float(centres[k, 0]), float(centres[k, 1])), yaw, r))
    return Scene(objects, (float(agent_xy[0]), float(agent_xy[1])), float(rng.uniform(-180.0, 180.0)))


def sample_scene(
    rng: np.random.Generator,
    cfg: EnvConfig,
    constraint: Constraint | None = None,
    num_objects: int | None = None,
) -> Scene:
    """Draw a scene: object count, type (among ``cfg.shape_kinds``), colour and size uniform; placements random.

    The whole scene is drawn again until ``constraint(objects)`` holds (the paper's
    "checking the constraints and regenerating the placement"), at most
    ``cfg.max_placement_tries`` times; past that a :class:`PlacementError` says why.
    """
    if num_objects is not None and not 0 <= num_objects <= cfg.max_objects:
        raise ValueError(f"num_objects={num_objects} is outside 0..max_objects={cfg.max_objects}")
    unplaced = rejected = 0
    shapes = cfg.shape_kinds
    for _ in range(cfg.max_placement_tries):
        n = num_objects if num_objects is not None else int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
        kinds = [
            (shapes[rng.integers(len(shapes))], COLORS[rng.integers(len(COLORS))], SIZES[rng.integers(len(SIZES))])
            for _ in range(n)
        ]
        # Retry the placement of the same objects before drawing new ones, so that crowded
        # rooms do not bias the draw towards fewer or smaller objects.
        for _ in range(_PLACEMENT_RETRIES):
            scene = _place(rng, cfg, kinds)
            if scene is not None:
                break
        if scene is None:
            unplaced += 1
        elif constraint is None or constraint(scene.objects):
            return scene
        else:
            rejected += 1
    raise PlacementError(
        f"no valid scene in {cfg.max_placement_tries} tries: {rejected} failed the constraint, {unplaced} could "
        f"not place all their objects ({_PLACEMENT_RETRIES} placements each; the room is too crowded for them)"
    )


def place_objects(rng: np.random.Generator, cfg: EnvConfig, objects: list[ObjectSpec]) -> Scene:
    """A scene with the given objects where they are, and the agent at a free random spot.

    Footprint radii are recomputed from the catalogue (a caller's ``radius`` is not trusted);
    objects outside the room raise a ``ValueError`` that names them.
    """
    for o in objects:
        validate_object(o)
    fixed = [
        ObjectSpec(o.shape, o.color, o.size, o.position, o.yaw, footprint_radius(o.shape, o.size, cfg.room))
        for o in objects
    ]
    validate_scene(cfg, fixed)
    room = cfg.room
    for _ in range(cfg.max_placement_tries):
        for xy in _uniform_in_room(rng, room, cfg.agent.radius, count=16):
            if all(np.hypot(*(np.asarray(o.position) - xy)) >= o.radius + cfg.agent.radius for o in fixed):
                return Scene(fixed, (float(xy[0]), float(xy[1])), float(rng.uniform(-180.0, 180.0)))
    raise PlacementError("no free spot for the agent among the given objects")


def validate_scene(cfg: EnvConfig, objects: list[ObjectSpec], agent_xy: tuple[float, float] | None = None) -> None:
    """Raise a ``ValueError`` if an object's footprint or the agent lies outside the L-shaped floor."""
    outside = [
        f"{o.shape} at {o.position}" for o in objects if not circle_fits(cfg.room, np.asarray(o.position), o.radius)
    ]
    if outside:
        raise ValueError(f"objects outside the room: {', '.join(outside)}")
    if agent_xy is not None and not circle_fits(cfg.room, np.asarray(agent_xy, dtype=float), cfg.agent.radius):
        raise ValueError(f"the agent's start {agent_xy} is outside the room (radius {cfg.agent.radius} m)")

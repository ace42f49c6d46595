"""Typed configuration of the room and the episode (cleanrl-style dataclasses, one field one line).

Presets side by side, :data:`PRESETS`: ``paper`` follows the paper's Appendix
("Environment": 96x72 frames, 30 steps/s, 900-step episodes, 2-20 objects); ``cpu``
is the smaller room with larger objects used on 2-core machines, where objects
must fill more of a low-resolution view; ``cpu10`` is that room drawn from ten of
the 50 shapes (``EnvConfig.shapes``), the room of the ``cpu`` training preset.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from env.shapes import SHAPES


def canonical_shapes(shapes: Any, owner: str) -> tuple[str, ...]:
    """A shape subset checked (known, at least 2, distinct) and in catalogue order, so that one subset is one
    config whatever order it was written in; a ``ValueError`` naming ``owner`` otherwise."""
    shapes = tuple(shapes)
    unknown = [s for s in shapes if s not in SHAPES]
    if unknown:
        raise ValueError(f"{owner} names unknown shapes {unknown}; known: {SHAPES}")
    if len(shapes) < 2 or len(set(shapes)) != len(shapes):
        raise ValueError(f"{owner} must name at least 2 distinct shapes, got {list(shapes)}")
    return tuple(s for s in SHAPES if s in shapes)


@dataclass(frozen=True)
class RoomConfig:
    """The L-shaped room and the scale of its objects."""

    width: float = 9.0
    """Extent of the room's bounding rectangle along x, metres."""
    depth: float = 9.0
    """Extent of the room's bounding rectangle along y, metres."""
    cut_width: float = 4.5
    """Width (x) of the rectangle cut from the (+x, +y) corner to make the L, metres."""
    cut_depth: float = 4.5
    """Depth (y) of the rectangle cut from the (+x, +y) corner to make the L, metres."""
    wall_height: float = 2.5
    """Height of the walls, metres."""
    wall_thickness: float = 0.1
    """Thickness of the walls, metres."""
    object_scale: float = 0.6
    """Largest extent of a "large" object, metres; small and medium are fractions of it."""
    object_gap: float = 0.1
    """Extra clearance kept between objects (on top of the agent's width) at placement, metres."""

    def __post_init__(self) -> None:
        for f in ("width", "depth", "wall_height", "wall_thickness", "object_scale"):
            if not getattr(self, f) > 0:
                raise ValueError(f"RoomConfig.{f} must be > 0, got {getattr(self, f)}")
        if self.object_gap < 0:
            raise ValueError(f"RoomConfig.object_gap must be >= 0, got {self.object_gap}")
        if not (0 <= self.cut_width < self.width and 0 <= self.cut_depth < self.depth):
            raise ValueError(
                f"the L cut ({self.cut_width} x {self.cut_depth}) must be smaller than the room "
                f"({self.width} x {self.depth})"
            )

    @property
    def area(self) -> float:
        """Floor area of the L, square metres."""
        return self.width * self.depth - self.cut_width * self.cut_depth


@dataclass(frozen=True)
class AgentConfig:
    """The agent's body, camera and motion per step."""

    radius: float = 0.2
    """Radius of the agent's body (a vertical cylinder) for collisions, metres."""
    eye_height: float = 1.0
    """Height of the egocentric camera above the floor, metres."""
    fovy: float = 60.0
    """Vertical field of view of the egocentric camera, degrees."""
    move_step: float = 0.05
    """Distance moved by one MOVE_* step, metres (1.5 m/s at 30 steps/s)."""
    turn_step: float = 3.0
    """Yaw turned by one LOOK_LEFT/RIGHT step, degrees (90 degrees/s at 30 steps/s)."""
    pitch_step: float = 2.0
    """Pitch turned by one LOOK_UP/DOWN step, degrees."""
    pitch_limit: float = 50.0
    """Largest pitch up or down, degrees."""
    initial_pitch: float = -15.0
    """Pitch at the start of an episode, degrees (negative looks down)."""
    reach: float = 1.5
    """Furthest an object can be grabbed, measured from the camera, metres."""
    hold_min: float = 0.4
    """Closest a held object can be pulled, metres from the camera."""
    hold_step: float = 0.04
    """Distance a PUSH/PULL step moves a held object, metres."""
    grab_lift: float = 0.25
    """Height a grabbed object is lifted off the floor, metres (so that it can be spun)."""
    spin_step: float = 6.0
    """Rotation of a held object per SPIN step, degrees."""

    def __post_init__(self) -> None:
        for f in ("radius", "eye_height", "move_step", "turn_step", "pitch_step", "reach", "hold_min", "hold_step"):
            if not getattr(self, f) > 0:
                raise ValueError(f"AgentConfig.{f} must be > 0, got {getattr(self, f)}")
        if not 0 < self.fovy < 180:
            raise ValueError(f"AgentConfig.fovy must be in (0, 180) degrees, got {self.fovy}")
        if not 0 <= self.pitch_limit < 90 or abs(self.initial_pitch) > self.pitch_limit:
            raise ValueError(
                f"need 0 <= pitch_limit < 90 and |initial_pitch| <= pitch_limit, got {self.pitch_limit}, "
                f"{self.initial_pitch}"
            )
        if self.hold_min >= self.reach:
            raise ValueError(f"AgentConfig.hold_min ({self.hold_min}) must be below reach ({self.reach})")


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an episode of the room."""

    room: RoomConfig = field(default_factory=RoomConfig)
    """The room and its objects' scale."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """The agent's body and camera."""
    width: int = 96
    """Egocentric frame width, pixels."""
    height: int = 72
    """Egocentric frame height, pixels."""
    min_objects: int = 2
    """Fewest objects in an episode."""
    max_objects: int = 20
    """Most objects in an episode (also the number of object slots in the model)."""
    episode_steps: int = 900
    """Agent steps per episode (900 = 30 s at 30 steps/s with action_repeat 1)."""
    action_repeat: int = 1
    """Simulation steps each agent action is repeated for (the frame is rendered once)."""
    visit_distance: float = 1.0
    """A visit: the object's footprint is within this distance of the agent's body, metres..."""
    visit_fov_fraction: float = 0.8
    """...its centre is inside this fraction of the field of view (both ways), and nothing blocks the line of sight."""
    track_visibility: bool = False
    """Render a segmentation image every step and report per-object visible pixels (privileged; costs a render)."""
    visibility_every: int = 1
    """With ``track_visibility``, render the segmentation only every this many steps (and at reset); between
    renders ``info["visible_pixels"]`` repeats the last count.  A running maximum (the seen protocol) then lags
    by at most ``visibility_every - 1`` steps, at ``1 / visibility_every`` of the render cost.  Scoring keeps 1."""
    map_size: int = 256
    """Side of the top-down map image, pixels."""
    fast_render: bool = True
    """Shadows, anti-aliasing and reflections off, coarse tessellation: about 3x faster frames."""
    max_placement_tries: int = 1000
    """Scenes drawn before the placement-constraint hook gives up with an error."""
    shapes: tuple[str, ...] | None = None
    """The shape types rooms are drawn from, in catalogue order (``None``: all 50 of the paper's catalogue)."""

    def __post_init__(self) -> None:
        # Nested configs given as dicts (from JSON or preset(..., room={...})) become dataclasses.
        for name, cls in (("room", RoomConfig), ("agent", AgentConfig)):
            value = getattr(self, name)
            if isinstance(value, dict):
                object.__setattr__(self, name, _from_dict(cls, value))
            elif not isinstance(value, cls):
                raise ValueError(f"EnvConfig.{name} must be a {cls.__name__} or a dict, got {type(value).__name__}")
        if not 0 < self.visit_fov_fraction <= 1:
            raise ValueError(f"visit_fov_fraction must be in (0, 1], got {self.visit_fov_fraction}")
        every = self.visibility_every
        if not isinstance(every, int) or isinstance(every, bool) or every < 1:
            raise ValueError(f"visibility_every must be an integer >= 1 (steps between renders), got {every!r}")
        if self.visit_distance < 0:
            raise ValueError(f"visit_distance must be >= 0, got {self.visit_distance}")
        if not 16 <= self.map_size <= 2048:
            raise ValueError(f"map_size must be in 16..2048 pixels, got {self.map_size}")
        if self.width < 8 or self.height < 8:
            raise ValueError(f"frame size {self.width}x{self.height} is too small (at least 8x8)")
        if self.width > 2048 or self.height > 2048:
            raise ValueError(f"frame size {self.width}x{self.height} is larger than the offscreen buffer (2048x2048)")
        if not 0 <= self.min_objects <= self.max_objects:
            raise ValueError(f"need 0 <= min_objects <= max_objects, got {self.min_objects}, {self.max_objects}")
        if self.episode_steps < 1 or self.action_repeat < 1:
            raise ValueError("episode_steps and action_repeat must be >= 1")
        if self.max_placement_tries < 1:
            raise ValueError("max_placement_tries must be >= 1")
        if self.shapes is not None:
            object.__setattr__(self, "shapes", canonical_shapes(self.shapes, "EnvConfig.shapes"))

    @property
    def shape_kinds(self) -> tuple[str, ...]:
        """The shapes rooms are drawn from (:attr:`shapes`, or the whole catalogue), in catalogue order."""
        return self.shapes if self.shapes is not None else tuple(SHAPES)

    @property
    def hfov(self) -> float:
        """Horizontal field of view of the egocentric camera, degrees."""
        half = math.radians(self.agent.fovy) / 2
        return math.degrees(2 * math.atan(math.tan(half) * self.width / self.height))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of every field."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EnvConfig:
        """The config of :meth:`to_dict`; unknown keys raise a ``ValueError`` naming them."""
        return _from_dict(cls, d)


def _from_dict(cls: type, d: dict[str, Any]) -> Any:
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {unknown}; known: {sorted(known)}")
    kwargs = {}
    for name, value in d.items():
        sub = {"room": RoomConfig, "agent": AgentConfig}.get(name) if cls is EnvConfig else None
        kwargs[name] = _from_dict(sub, value) if sub and isinstance(value, dict) else value
    return cls(**kwargs)


PRESETS: dict[str, EnvConfig] = {
    # The paper's Appendix: 96x72 RGB, 30 steps/s, 30 s episodes, 2-20 objects.
    "paper": EnvConfig(),
    # 2-core machines: a 5x5 m L, objects that fill the low-resolution view, short episodes.
    "cpu": EnvConfig(
        room=RoomConfig(width=5.0, depth=5.0, cut_width=2.0, cut_depth=2.0, object_scale=0.8),
        agent=AgentConfig(move_step=0.1, turn_step=9.0, pitch_step=4.0),
        width=48,
        height=36,
        min_objects=2,
        max_objects=6,
        episode_steps=100,
    ),
}
#: Ten shapes of distinct silhouettes at 48x36 (docs/contact_sheet.png): the ``cpu10`` room's catalogue.
CPU10_SHAPES: tuple[str, ...] = (
    "basketball",
    "cushion",
    "chair",
    "arm chair",
    "cube block",
    "dining table",
    "pillar block",
    "potted plant",
    "bed",
    "wardrobe",
)
# The cpu room drawn from 10 shapes instead of 50: a probe on 2-core budgets sees each shape word 5x as often
# (the 50-way shape selections stayed near chance on the oracle; docs/notes/2026-12-14-ten-shapes-probe-check.md).
PRESETS["cpu10"] = replace(PRESETS["cpu"], shapes=CPU10_SHAPES)
# A pilot room: a 4x4 m L, 2-3 objects
# at 1.1 m, 50-step episodes (one unroll), faster turns (a full turn in 24 steps), so that each object the agent
# sees fills more of the 48x36 view for more frames and the memory it must keep is shorter.
PRESETS["cpu10_small"] = replace(
    PRESETS["cpu10"],
    room=RoomConfig(width=4.0, depth=4.0, cut_width=1.6, cut_depth=1.6, object_scale=1.1),
    agent=replace(PRESETS["cpu10"].agent, turn_step=15.0),
    max_objects=3,
    episode_steps=50,
)


# The small room drawn from all 50 shapes: the perception diagnostic's confusions over the whole catalogue.
PRESETS["cpu_small"] = replace(PRESETS["cpu10_small"], shapes=None)
#: Ten shapes a frame tells apart: the ten best-read shapes of the perception diagnostic over all 50 in the small
#: room (docs/results/perception), less those most confused with each other.  The cpu10 shapes are mostly boxes
#: (cushion/bed, cube block/arm chair/wardrobe, pillar block/wardrobe), which the same network reads at 0.44.
DISTINCT_SHAPES: tuple[str, ...] = canonical_shapes(
    (
        "pillar block",
        "tape dispenser",
        "keyboard",
        "picture frame",
        "table lamp",
        "dining table",
        "football",
        "toothpaste",
        "plate",
        "potted plant",
    ),
    "DISTINCT_SHAPES",
)
# The small room drawn from the ten distinct shapes: the room the agents of the fixed pipe are trained in.
PRESETS["distinct_small"] = replace(PRESETS["cpu10_small"], shapes=DISTINCT_SHAPES)


def preset(name: str, **overrides: Any) -> EnvConfig:
    """A named preset with top-level fields replaced; unknown names raise a ``ValueError``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return replace(PRESETS[name], **overrides)

"""The paper's 50 shape types, built procedurally from MuJoCo primitives and small meshes.

No asset can be downloaded here, so every shape is composed in code.  Each builder
returns parts in an arbitrary local frame (z up, the object's "front" along +x);
:func:`env.catalog.normalised_parts` then scales it to the common extent.
"""

from __future__ import annotations

from collections.abc import Callable

from env.catalog import Part, normalised_parts

ShapeBuilder = Callable[[], list[Part]]
_BUILDERS: dict[str, ShapeBuilder] = {}


def shape(name: str) -> Callable[[ShapeBuilder], ShapeBuilder]:
    """Register a shape builder under its paper name (lower case, spaces kept)."""

    def register(fn: ShapeBuilder) -> ShapeBuilder:
        if name in _BUILDERS:
            raise ValueError(f"shape {name!r} registered twice")
        _BUILDERS[name] = fn
        return fn

    return register


@shape("basketball")
def basketball() -> list[Part]:
    return [Part("sphere", (0.12,), (0, 0, 0.12))]


@shape("cube block")
def cube_block() -> list[Part]:
    return [Part("box", (0.1, 0.1, 0.1), (0, 0, 0.1))]


# The paper's order (Appendix, Table "Randomization of objects").
PAPER_ORDER: list[str] = [
    "basketball", "cushion", "carriage", "train", "grinder", "candle", "teddy", "chair",
    "scissors", "stool", "book", "football", "rubber duck", "glass", "toothpaste", "arm chair",
    "robot", "hairdryer", "cube block", "bathtub", "tv", "plane", "cuboid block", "car",
    "tv cabinet", "plate", "soap", "rocket", "dining table", "pillar block", "potted plant",
    "boat", "tennisball", "tape dispenser", "pencil", "wash basin", "vase", "picture frame",
    "bottle", "bed", "helicopter", "napkin", "table lamp", "wardrobe", "racket", "keyboard",
    "chest", "bus", "roof block", "toilet",
]  # fmt: skip

SHAPES: list[str] = [s for s in PAPER_ORDER if s in _BUILDERS]

_CACHE: dict[str, list[Part]] = {}


def shape_parts(name: str) -> list[Part]:
    """The normalised parts of a shape (largest extent 1, standing on z = 0)."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown shape {name!r}; known shapes: {', '.join(SHAPES)}")
    if name not in _CACHE:
        _CACHE[name] = normalised_parts(_BUILDERS[name]())
    return _CACHE[name]

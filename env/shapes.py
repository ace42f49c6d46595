"""The paper's 50 shape types (Appendix, Table "Randomization of objects"), built procedurally.

No asset can be downloaded here, so every shape is composed in code from MuJoCo
primitives and small generated meshes (:mod:`env.meshes`).  Each builder returns
parts in an arbitrary local frame (z up, the object's "front" along +x);
:func:`env.catalog.normalised_parts` then scales it to the common extent.

Design rules, because objects are told apart at 96x72 pixels in a single colour:

* the silhouette carries the type -- every near-pair (cube / cuboid / pillar / roof
  block, basketball / football / tennisball, chair / stool / arm chair ...) differs
  in outline, proportions or a dark accent pattern, never in size or colour;
* accents (near-black) are few and functional: screens, tyres, windows, eyes, keys,
  seams, a picture, soil;
* pieces of one colour are merged into one mesh, because rendering cost grows with
  the number of geoms, not with the (small) number of triangles.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from env import meshes as mh
from env.catalog import Part, normalised_parts
from env.meshes import Mesh

ShapeBuilder = Callable[[], list[Part]]
_BUILDERS: dict[str, ShapeBuilder] = {}

#: Most parts (geoms) any shape may have: each costs render time in every frame.
MAX_PARTS = 14
#: Most vertices of one mesh part: keeps model compilation and triangle counts small.
MAX_MESH_VERTICES = 200


def shape(name: str) -> Callable[[ShapeBuilder], ShapeBuilder]:
    """Register a shape builder under its paper name (lower case, spaces kept)."""

    def register(fn: ShapeBuilder) -> ShapeBuilder:
        if name in _BUILDERS:
            raise ValueError(f"shape {name!r} registered twice")
        _BUILDERS[name] = fn
        return fn

    return register


def _part(*meshes: Mesh, accent: bool = False) -> Part:
    """One geom from several same-coloured meshes."""
    return mh.merge(list(meshes)).part(accent)


def _ball(radius: float) -> Mesh:
    # a mesh sphere: MuJoCo's primitive is an octagon at the fast tessellation settings
    return mh.sphere(radius, 16, 8, (0.0, 0.0, radius))


def _wheels(xs: tuple[float, ...], half_track: float, radius: float, half_width: float, segments: int = 10) -> Mesh:
    """Pairs of wheels (axles along y) at the given x positions, resting on z = 0."""
    wheel = mh.cylinder(radius, -half_width, half_width, segments).moved(euler=(90, 0, 0))
    return mh.merge([wheel.moved((x, s * half_track, radius)) for x in xs for s in (-1, 1)])


# --------------------------------------------------------------------------- balls


@shape("basketball")
def basketball() -> list[Part]:
    r = 0.12
    # the equator and two meridians: from any side a dark cross of great circles, which
    # the tennisball's single wavy seam and the football's laces never show
    seam = mh.torus(r * 1.0, r * 0.07, 16, 4)
    lines = seam.moved((0, 0, r)) + seam.moved((0, 0, r), (90, 0, 0)) + seam.moved((0, 0, r), (0, 90, 0))
    return [_ball(r).part(), lines.part(accent=True)]


@shape("football")
def football() -> list[Part]:
    # American football: a pointed prolate spheroid, so it never reads as a sphere
    half_len, r = 0.14, 0.085
    zs = np.linspace(-half_len, half_len, 11)
    prof = [(r * max(0.0, 1 - (z / half_len) ** 2) ** 0.8, z) for z in zs]
    body = mh.lathe(prof, 14).moved((0, 0, r), (0, 90, 0))
    lace = mh.box((0.05, 0.006, 0.006), (0, 0, 2 * r))
    stitches = [mh.box((0.004, 0.018, 0.005), (x, 0, 2 * r - 0.001)) for x in np.linspace(-0.04, 0.04, 5)]
    return [body.part(), _part(lace, *stitches, accent=True)]


@shape("tennisball")
def tennisball() -> list[Part]:
    r = 0.1
    # the classic seam curve on the unit sphere (a + b = 1 keeps it on the surface)
    a, b = 0.68, 0.32
    t = np.linspace(0, 2 * math.pi, 40, endpoint=False)
    curve = np.stack(
        [
            a * np.cos(t) + b * np.cos(3 * t),
            a * np.sin(t) - b * np.sin(3 * t),
            2 * math.sqrt(a * b) * np.sin(2 * t),
        ],
        axis=1,
    )
    seam = mh.tube(curve * r + np.array([0, 0, r]), r * 0.07, 4, closed=True)
    return [_ball(r).part(), seam.part(accent=True)]


# --------------------------------------------------------------------------- blocks


@shape("cube block")
def cube_block() -> list[Part]:
    return [Part("box", (0.1, 0.1, 0.1), (0, 0, 0.1))]


@shape("cuboid block")
def cuboid_block() -> list[Part]:
    # a 2:1:1 brick lying down -- long and low, unlike the cube and the pillar
    return [Part("box", (0.2, 0.1, 0.1), (0, 0, 0.1))]


@shape("pillar block")
def pillar_block() -> list[Part]:
    # a round column: a square one would match the wardrobe seen from the side
    return [mh.cylinder(0.06, 0.0, 0.38, 16).part()]


@shape("roof block")
def roof_block() -> list[Part]:
    # a right-angled ridge with two dark tile courses per slope: seen square-on to the
    # ridge the prism alone would read as one more box
    half, height, length = 0.12, 0.12, 0.085
    courses = [
        mh.box((0.004, length + 0.002, 0.0015), (s * half * f, 0, height * (1 - f)), (0, s * 45, 0))
        for s in (-1, 1)
        for f in (0.33, 0.67)
    ]
    return [mh.wedge(2 * half, height, length).part(), _part(*courses, accent=True)]


# --------------------------------------------------------------------------- furniture


@shape("chair")
def chair() -> list[Part]:
    # thin legs and a tall open back: the stool has no back, the arm chair is solid
    s, seat_z, leg = 0.21, 0.44, 0.018
    legs = [
        mh.box((leg, leg, seat_z / 2), (x * (s - leg), y * (s - leg), seat_z / 2)) for x in (-1, 1) for y in (-1, 1)
    ]
    seat = mh.box((s, s, 0.025), (0, 0, seat_z + 0.025))
    posts = [mh.box((leg, leg, 0.22), (-(s - leg), y * (s - leg), seat_z + 0.25)) for y in (-1, 1)]
    back = mh.box((0.015, s, 0.12), (-(s - leg), 0, seat_z + 0.33))
    return [_part(*legs, seat, *posts, back)]


@shape("stool")
def stool() -> list[Part]:
    # a bar stool, taller than wide, with a round seat and a foot ring
    h = 0.62
    seat = mh.cylinder(0.16, h - 0.045, h, 16)
    legs = [
        mh.tube(
            [[0.1 * math.cos(a), 0.1 * math.sin(a), h - 0.04], [0.19 * math.cos(a), 0.19 * math.sin(a), 0]],
            0.014,
            5,
        )
        for a in np.radians([45, 135, 225, 315])
    ]
    ring = mh.torus(0.15, 0.01, 16, 4).moved((0, 0, 0.22))
    return [_part(seat, *legs, ring)]


@shape("arm chair")
def arm_chair() -> list[Part]:
    w, d = 0.42, 0.4
    base = mh.box((d, w, 0.12), (0, 0, 0.18))
    cushion = mh.box((d - 0.03, w - 0.14, 0.06), (0.03, 0, 0.34))
    back = mh.box((0.11, w, 0.3), (-d + 0.11, 0, 0.52))
    arms = [mh.box((d, 0.1, 0.1), (0, y * (w - 0.1), 0.4)) for y in (-1, 1)]
    # rounded arm tops make it read as upholstered, not as a crate
    rolls = [mh.cylinder(0.1, -d, d, 10).moved((0, y * (w - 0.1), 0.5), (0, 90, 0)) for y in (-1, 1)]
    feet = [mh.box((0.03, 0.03, 0.03), (x * (d - 0.05), y * (w - 0.05), 0.03)) for x in (-1, 1) for y in (-1, 1)]
    return [_part(base, cushion, back, *arms, *rolls, *feet)]


@shape("dining table")
def dining_table() -> list[Part]:
    # wider than tall, open underneath -- the tv cabinet and bed are solid below the top
    lx, ly, h, leg = 0.6, 0.38, 0.74, 0.03
    top = mh.box((lx, ly, 0.022), (0, 0, h - 0.022))
    legs = [mh.box((leg, leg, h / 2), (x * (lx - 0.06), y * (ly - 0.06), h / 2)) for x in (-1, 1) for y in (-1, 1)]
    aprons = [mh.box((lx - 0.06, 0.012, 0.04), (0, y * (ly - 0.06), h - 0.08)) for y in (-1, 1)]
    return [_part(top, *legs, *aprons)]


@shape("tv cabinet")
def tv_cabinet() -> list[Part]:
    # long, low, on tall splayed legs with floor showing beneath: from behind it must still
    # differ from the cuboid block lying on the floor
    lx, ly, h0, h1 = 0.2, 0.66, 0.17, 0.5
    mid = (h0 + h1) / 2
    body = mh.box((lx, ly, (h1 - h0) / 2), (0, 0, mid))
    top = mh.box((lx + 0.012, ly + 0.012, 0.012), (0.0, 0, h1 + 0.012))
    legs = [
        mh.tube([[x * (lx - 0.05), y * (ly - 0.08), h0], [x * (lx - 0.01), y * (ly - 0.02), 0.0]], 0.016, 4)
        for x in (-1, 1)
        for y in (-1, 1)
    ]
    # an open middle shelf (dark) between two doors with knobs: a sideboard, not a crate
    shelf = mh.box((0.005, 0.22, (h1 - h0) / 2 - 0.03), (lx, 0, mid))
    gaps = [mh.box((0.004, 0.008, (h1 - h0) / 2 - 0.02), (lx, y * 0.45, mid)) for y in (-1, 1)]
    knobs = [mh.box((0.012, 0.022, 0.022), (lx + 0.01, y * 0.29, mid)) for y in (-1, 1)]
    return [_part(body, top, *legs), _part(shelf, *gaps, *knobs, accent=True)]


@shape("wardrobe")
def wardrobe() -> list[Part]:
    lx, ly, h = 0.28, 0.5, 1.9
    body = mh.box((lx, ly, (h - 0.1) / 2), (0, 0, 0.06 + (h - 0.1) / 2))
    cornice = mh.box((lx + 0.03, ly + 0.03, 0.04), (0.0, 0, h - 0.02))
    plinth = mh.box((lx - 0.01, ly - 0.01, 0.03), (0, 0, 0.03))
    # accents at least ~8 cm wide: a pixel at 96x72 from 1.5 m once the shape is scaled
    split = mh.box((0.004, 0.02, (h - 0.22) / 2), (lx, 0, 0.06 + (h - 0.1) / 2))
    handles = [mh.box((0.015, 0.028, 0.16), (lx + 0.01, y * 0.085, 1.0)) for y in (-1, 1)]
    drawer = mh.box((0.004, ly - 0.02, 0.015), (lx, 0, 0.32))
    return [_part(body, cornice, plinth), _part(split, *handles, drawer, accent=True)]


@shape("bed")
def bed() -> list[Part]:
    # a tall headboard and pillows on a soft mattress mark the bed from any side
    lx, ly = 1.0, 0.7
    base = mh.box((lx, ly, 0.1), (0, 0, 0.22))
    legs = [mh.box((0.04, 0.04, 0.06), (x * (lx - 0.06), y * (ly - 0.06), 0.06)) for x in (-1, 1) for y in (-1, 1)]
    head = mh.box((0.04, ly + 0.02, 0.45), (-lx - 0.02, 0, 0.45))
    foot = mh.box((0.04, ly + 0.02, 0.24), (lx + 0.02, 0, 0.24))
    mattress = mh.loft([mh.superellipse((lx - 0.02) * s, (ly - 0.02) * s, z, 14, 6) for s, z in
                        ((0.97, 0.32), (1.0, 0.38), (1.0, 0.44), (0.97, 0.48))])  # fmt: skip
    pillows = [mh.ellipsoid((0.13, 0.26, 0.06), (-lx + 0.2, y * 0.33, 0.52)) for y in (-1, 1)]
    return [_part(base, *legs, head, foot, mattress, *pillows)]


@shape("chest")
def chest() -> list[Part]:
    # a rounded lid is what separates a chest from every other box in the catalogue
    hx, hz, hy = 0.15, 0.2, 0.25
    arc = [(hx * math.cos(a), hz + hx * math.sin(a)) for a in np.linspace(0, math.pi, 9)]
    profile = [(-hx, 0.0), (hx, 0.0)] + arc
    body = mh.extrude(profile, hy, "y")
    band_prof = [(x * 1.05, (z - hz) * 1.05 + hz) for x, z in profile]
    bands = [mh.extrude(band_prof, 0.015, "y").moved((0, y, 0)) for y in (-0.16, 0.16)]
    seam = mh.box((hx + 0.004, hy + 0.004, 0.006), (0, 0, hz))
    lock = mh.box((0.012, 0.03, 0.035), (hx + 0.01, 0, hz - 0.01))
    return [body.part(), _part(*bands, seam, lock, accent=True)]


# --------------------------------------------------------------------------- household


@shape("cushion")
def cushion() -> list[Part]:
    # a pillow: the seam is a square with pointed corners and slack (concave) sides, the
    # faces bulge to a round dome -- its outline differs from the soap's oval bar
    a, h = 0.3, 0.085
    levels = ((0.0, -1.0, 2.0), (0.5, -0.9, 2.0), (0.8, -0.55, 1.4), (1.0, 0.0, 0.85), (0.8, 0.55, 1.4),
              (0.5, 0.9, 2.0), (0.0, 1.0, 2.0))  # fmt: skip
    rings = [mh.superellipse(a * s, a * s, h + h * z, 16, p, phase=0.0) for s, z, p in levels]
    body = mh.loft(rings).moved(euler=(0, 0, 45))
    # the tufting button marks a cushion at any angle (a soap bar has none)
    button = mh.ellipsoid((0.025, 0.025, 0.012), (0, 0, 2 * h))
    return [body.part(), button.part(accent=True)]


@shape("soap")
def soap() -> list[Part]:
    # a plain rounded oval bar: thick for its size, with no button, fold or rim
    a, b = 0.09, 0.055
    levels = ((0.82, 0.0), (0.95, 0.012), (1.0, 0.03), (0.96, 0.052), (0.8, 0.066))
    rings = [mh.superellipse(a * s, b * s, z, 18, 2.4) for s, z in levels]
    top = mh.superellipse(a * 0.5, b * 0.5, 0.07, 18, 2.4)
    return [mh.loft(rings + [top]).part()]


@shape("napkin")
def napkin() -> list[Part]:
    # a folded cloth: a square with soft ripples and one corner turned up
    def height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        ripple = 0.006 * np.sin(x * 38) + 0.004 * np.cos(y * 31)
        corner = 0.08 * np.clip((x + y) / 0.2 - 1.2, 0, None) ** 2
        return 0.012 + ripple + corner

    cloth = mh.sheet(0.2, 0.2, 0.008, height, n=9)
    return [cloth.part()]


@shape("plate")
def plate() -> list[Part]:
    prof = [(0, 0), (0.07, 0), (0.075, 0.005), (0.1, 0.012), (0.13, 0.024), (0.14, 0.027), (0.133, 0.029),
            (0.1, 0.018), (0.075, 0.011), (0.0, 0.011)]  # fmt: skip
    # a dark band on the rim: concentric rings tell a plate from a flat disc or cushion
    band = mh.lathe([(0.104, 0.0185), (0.118, 0.024), (0.118, 0.0255), (0.104, 0.02)], 20, closed=True)
    return [mh.lathe(prof, 20).part(), band.part(accent=True)]


@shape("glass")
def glass() -> list[Part]:
    # a wine glass: foot, stem and open bowl -- unlike the vase, bottle and candle
    prof = [(0, 0), (0.065, 0), (0.065, 0.007), (0.012, 0.014), (0.008, 0.03), (0.008, 0.1), (0.03, 0.112),
            (0.055, 0.132), (0.063, 0.17), (0.058, 0.215), (0.053, 0.215), (0.058, 0.17), (0.05, 0.138),
            (0.0, 0.122)]  # fmt: skip
    return [mh.lathe(prof, 14).part()]


@shape("vase")
def vase() -> list[Part]:
    prof = [(0, 0), (0.06, 0), (0.09, 0.06), (0.1, 0.12), (0.085, 0.2), (0.05, 0.26), (0.04, 0.3),
            (0.05, 0.34), (0.07, 0.37), (0.06, 0.37), (0.034, 0.32), (0.0, 0.3)]  # fmt: skip
    # two handles make it an amphora: a vase, never a bottle
    handles = [
        mh.tube(
            np.array([[0.042, 0, 0.33], [0.085, 0, 0.33], [0.1, 0, 0.28], [0.09, 0, 0.22]]) * [s, 1, 1],
            0.01,
            4,
        )
        for s in (-1, 1)
    ]
    return [_part(mh.lathe(prof, 12), *handles)]


@shape("bottle")
def bottle() -> list[Part]:
    prof = [(0, 0), (0.05, 0), (0.05, 0.18), (0.045, 0.21), (0.022, 0.245), (0.016, 0.27), (0.016, 0.29),
            (0, 0.29)]  # fmt: skip
    # a dark cap on a straight-sided body: a bottle, not the curvy vase
    cap = mh.cylinder(0.019, 0.28, 0.315, 10)
    return [mh.lathe(prof, 14).part(), cap.part(accent=True)]


@shape("candle")
def candle() -> list[Part]:
    holder = mh.lathe([(0, 0), (0.1, 0), (0.11, 0.02), (0.1, 0.025), (0.04, 0.015), (0, 0.015)], 16)
    handle = mh.torus(0.03, 0.008, 10, 4).moved((0.13, 0, 0.02), (90, 0, 0))
    wax = mh.lathe([(0, 0.01), (0.04, 0.01), (0.04, 0.21), (0.032, 0.215), (0, 0.21)], 12)
    # a flame above the wick gives a pointed top, unlike the pillar or bottle
    flame = mh.lathe([(0, 0.23), (0.012, 0.24), (0.014, 0.25), (0.008, 0.27), (0, 0.29)], 8)
    wick = mh.box((0.003, 0.003, 0.012), (0, 0, 0.222))
    return [_part(holder, handle, wax, flame), wick.part(accent=True)]


@shape("table lamp")
def table_lamp() -> list[Part]:
    base = mh.lathe([(0, 0), (0.08, 0), (0.08, 0.02), (0.02, 0.035), (0.01, 0.04), (0.01, 0.3), (0, 0.3)], 14)
    # an open shade (a frustum ring) shows its inside from above
    shade = mh.lathe([(0.14, 0.2), (0.075, 0.38), (0.07, 0.378), (0.134, 0.202)], 16, closed=True)
    bulb = mh.sphere(0.03, 8, 4, (0, 0, 0.29))
    return [_part(base, shade), bulb.part(accent=True)]


@shape("potted plant")
def potted_plant() -> list[Part]:
    pot = mh.lathe([(0, 0), (0.07, 0), (0.095, 0.16), (0.105, 0.165), (0.105, 0.185), (0.0, 0.185)], 14)
    soil = mh.cylinder(0.092, 0.185, 0.19, 14)
    leaves = []
    # (yaw about the stem, tilt up from horizontal, length): a low rosette and two tall
    # leaves, so the plant rises above the pot from every side
    fan = [(0, 35, 0.15), (72, 40, 0.14), (144, 30, 0.15), (216, 42, 0.14), (288, 33, 0.15),
           (30, 70, 0.16), (200, 75, 0.15)]  # fmt: skip
    for yaw, tilt, length in fan:
        leaf = mh.ellipsoid((length / 2, 0.035, 0.008), segments=8, stacks=3).moved((length / 2 * 0.9, 0, 0))
        leaves.append(leaf.moved((0, 0, 0.19), (0, -tilt, 0)).moved(euler=(0, 0, yaw)))
    return [pot.part(), soil.part(accent=True), _part(*leaves)]


@shape("picture frame")
def picture_frame() -> list[Part]:
    w, h, b, t = 0.16, 0.13, 0.03, 0.012
    border = [
        mh.box((t, w, b / 2), (0, 0, b / 2)),
        mh.box((t, w, b / 2), (0, 0, 2 * h - b / 2)),
        mh.box((t, b / 2, h), (0, w - b / 2, h)),
        mh.box((t, b / 2, h), (0, -w + b / 2, h)),
    ]
    picture = mh.box((t * 0.6, w - b + 0.002, h - b + 0.002), (0.003, 0, h))
    # leaning back on a strut from the frame's back to the floor, as a desk frame stands
    lean = (0, -12, 0)
    top = mh.box((0.0, 0.0, 0.0), (-t, 0, 1.5 * h)).moved(euler=lean).vertices[0]
    stand = mh.tube([top, [top[0] - 0.1, 0, 0.0]], 0.01, 4)
    frame = mh.merge(border).moved(euler=lean)
    return [_part(frame, stand), picture.moved(euler=lean).part(accent=True)]


@shape("book")
def book() -> list[Part]:
    # standing half open, a V seen from above, so it is neither a plain slab (blocks) nor
    # a framed panel (picture frame); only the page edges are dark, so the colour shows
    hy, hz, board, pages_t = 0.09, 0.12, 0.006, 0.018
    halves, edges = [], []
    for s in (-1, 1):
        cover = mh.box((board / 2, hy, hz), (board / 2, hy, hz))
        block = mh.box((pages_t / 2, hy - 0.006, hz - 0.008), (board + pages_t / 2, hy - 0.006, hz))
        fore = mh.box((pages_t / 2, 0.003, hz - 0.008), (board + pages_t / 2, 2 * hy - 0.011, hz))
        head = mh.box((pages_t / 2, hy - 0.006, 0.003), (board + pages_t / 2, hy - 0.006, 2 * hz - 0.01))
        flip, swing = ((1, 1, 1) if s > 0 else (-1, 1, 1)), (0, 0, s * 28)  # about the spine (z axis)
        halves.append((cover + block).scaled(*flip).moved(euler=swing))
        edges.append((fore + head).scaled(*flip).moved(euler=swing))
    spine = mh.cylinder(board * 2.2, 0.0, 2 * hz, 8).moved((0, -0.002, 0))
    return [_part(*halves, spine), _part(*edges, accent=True)]


@shape("keyboard")
def keyboard() -> list[Part]:
    # a thin wedge, higher at the back, with rows of keys
    hx, hy = 0.085, 0.23
    slope = math.degrees(math.atan2(0.014, 2 * hx))
    base = mh.extrude([(hx, 0), (hx, 0.012), (-hx, 0.026), (-hx, 0)], hy, "y")
    keys = []
    # thin dark key rows with wide coloured gaps: striped, and the colour still shows
    rows = 4
    for r in range(rows):
        x = hx - 0.025 - r * (2 * hx - 0.05) / (rows - 1)
        z = 0.012 + (hx - x) / (2 * hx) * 0.014 + 0.003
        groups = [(-0.045, 0.14)] if r == 0 else [(-0.06, 0.135), (0.11, 0.016), (0.18, 0.03)]
        for cy, half in groups:
            keys.append(mh.box((0.008, half, 0.004), (x, cy, z), (0, -slope, 0)))
    return [base.part(), _part(*keys, accent=True)]


@shape("scissors")
def scissors() -> list[Part]:
    # lying open: two crossing blades and two finger rings -- an X with loops
    z, t = 0.016, 0.01
    blade = mh.extrude(
        [(0.0, -0.018), (0.19, -0.003), (0.19, 0.004), (0.0, 0.018), (-0.06, 0.01), (-0.06, -0.008)], t, "z"
    )
    ring = mh.torus(0.038, 0.015, 14, 4, sy=0.8)
    parts = []
    for s in (-1, 1):
        b = blade.moved((0, 0, z), (0, 0, 16 * s))
        r = ring.moved((-0.09, s * 0.05, z))
        parts += [b, r]
    pivot = mh.cylinder(0.01, z + t, z + t + 0.004, 8)
    return [_part(*parts), pivot.part(accent=True)]


@shape("pencil")
def pencil() -> list[Part]:
    r, length = 0.017, 0.24
    # hexagonal wood, sharpened cone, dark graphite tip and ferrule
    body = mh.lathe([(0, 0), (r, 0), (r, length - 0.04), (0.003, length - 0.004), (0, length - 0.004)], 6)
    tip = mh.frustum(0.0035, 0.0, length - 0.006, length, 6)
    ferrule = mh.lathe([(r * 1.06, 0.012), (r * 1.06, 0.03), (r * 0.9, 0.03), (r * 0.9, 0.012)], 6, closed=True)
    lay = ((0, r * math.cos(math.pi / 6), 0), (0, 90, 0))
    return [body.moved(*lay).part(), (tip + ferrule).moved(*lay).part(accent=True)]


@shape("toothpaste")
def toothpaste() -> list[Part]:
    # a tube flattened to a crimped seal at the back, round at the capped front
    sections = [(-0.09, 0.03, 0.002), (-0.07, 0.03, 0.01), (-0.03, 0.027, 0.019), (0.02, 0.024, 0.022),
                (0.07, 0.022, 0.022), (0.08, 0.013, 0.013)]  # fmt: skip
    rings = []
    for x, ry, rz in sections:
        ring = mh.circle(ry, rz, 0.0, 12)
        rings.append(np.stack([np.full(12, x), ring[:, 0], ring[:, 1] + 0.022], axis=1))
    tube = mh.loft(rings)
    crimp = mh.box((0.008, 0.031, 0.002), (-0.097, 0, 0.022))
    cap = mh.lathe([(0, 0), (0.014, 0), (0.012, 0.03), (0, 0.03)], 10).moved((0.078, 0, 0.022), (0, 90, 0))
    return [_part(tube, crimp), cap.part(accent=True)]


@shape("tape dispenser")
def tape_dispenser() -> list[Part]:
    roll_c, roll_r = (-0.04, 0.085), 0.06
    side = [(0.13, 0.0), (0.13, 0.06), (0.105, 0.068), (0.03, 0.045), (-0.03, 0.04), (-0.09, 0.045),
            (-0.12, 0.07), (-0.13, 0.04), (-0.12, 0.0)]  # fmt: skip
    body = mh.extrude(side, 0.05, "y")
    # the roll shows as a dark ring above the cradle from any side
    roll = mh.lathe([(0.028, -0.03), (roll_r, -0.03), (roll_r, 0.03), (0.028, 0.03)], 16, closed=True)
    roll = roll.moved((roll_c[0], 0, roll_c[1]), (90, 0, 0))
    strip = mh.box((0.08, 0.028, 0.002), (0.05, 0, 0.125), (0, 30, 0))
    blade = mh.box((0.006, 0.04, 0.008), (0.125, 0, 0.068))
    hub = mh.cylinder(0.028, -0.05, 0.05, 10).moved((roll_c[0], 0, roll_c[1]), (90, 0, 0))
    return [_part(body, hub), _part(roll, blade, strip, accent=True)]


@shape("hairdryer")
def hairdryer() -> list[Part]:
    # a T: barrel and nozzle on top of a handle standing on the floor
    barrel = mh.lathe([(0, -0.09), (0.04, -0.09), (0.05, -0.07), (0.05, 0.05), (0.035, 0.07), (0.03, 0.12),
                       (0, 0.12)], 14).moved((0, 0, 0.2), (0, 90, 0))  # fmt: skip
    handle = mh.tube([[-0.02, 0, 0.19], [-0.045, 0, 0.0]], 0.022, 6)
    foot = mh.cylinder(0.028, 0.0, 0.012, 8).moved((-0.045, 0, 0))
    grille = mh.cylinder(0.036, -0.003, 0.003, 12).moved((-0.092, 0, 0.2), (0, 90, 0))
    button = mh.box((0.01, 0.008, 0.015), (-0.015, 0, 0.13), (0, -8, 0))
    return [_part(barrel, handle, foot), _part(grille, button, accent=True)]


@shape("grinder")
def grinder() -> list[Part]:
    # a manual coffee grinder: box, hopper and a crank on top
    box = mh.box((0.08, 0.08, 0.08), (0, 0, 0.08))
    hopper = mh.lathe([(0, 0.16), (0.07, 0.16), (0.05, 0.19), (0.065, 0.22), (0.04, 0.24), (0.015, 0.25),
                       (0, 0.25)], 12)  # fmt: skip
    crank = mh.tube([[0, 0, 0.24], [0, 0, 0.28], [0.12, 0, 0.28]], 0.008, 4)
    knob = mh.cylinder(0.014, 0.28, 0.33, 8).moved((0.12, 0, 0))
    drawer = mh.box((0.004, 0.05, 0.025), (0.08, 0, 0.07))
    pull = mh.sphere(0.01, 6, 3, (0.09, 0, 0.07))
    return [_part(box, hopper, knob), _part(crank, drawer, pull, accent=True)]


@shape("bathtub")
def bathtub() -> list[Part]:
    outer = [(0.3, 0.13, 0.07), (0.36, 0.17, 0.2), (0.38, 0.18, 0.33), (0.385, 0.185, 0.35)]
    inner = [(0.355, 0.155, 0.35), (0.335, 0.14, 0.2), (0.28, 0.1, 0.11)]
    rings = [mh.superellipse(a, b, z, 20, 3.0) for a, b, z in outer + inner]
    tub = mh.loft(rings)
    feet = [mh.frustum(0.02, 0.035, 0.0, 0.08, 6).moved((x * 0.25, y * 0.1, 0)) for x in (-1, 1) for y in (-1, 1)]
    tap = mh.tube([[-0.37, 0, 0.33], [-0.37, 0, 0.43], [-0.3, 0, 0.43], [-0.3, 0, 0.39]], 0.012, 4)
    return [_part(tub, *feet), tap.part(accent=True)]


@shape("wash basin")
def wash_basin() -> list[Part]:
    # a squarish basin with a splash-back and a tall tap: on its pedestal it must not
    # read as a goblet (the glass is a round, deep bowl)
    outer = [(0.1, 0.15, 0.62), (0.16, 0.25, 0.7), (0.18, 0.28, 0.78), (0.18, 0.28, 0.8)]
    inner = [(0.155, 0.25, 0.8), (0.13, 0.21, 0.74), (0.07, 0.12, 0.7)]
    basin = mh.loft([mh.superellipse(a, b, z, 18, 3.5) for a, b, z in outer + inner])
    splash = mh.box((0.015, 0.28, 0.07), (-0.165, 0, 0.87))
    pedestal = mh.lathe([(0, 0), (0.11, 0), (0.1, 0.03), (0.065, 0.1), (0.06, 0.5), (0.09, 0.63), (0, 0.63)], 12)
    tap = mh.tube([[-0.14, 0, 0.79], [-0.14, 0, 0.92], [-0.06, 0, 0.92], [-0.06, 0, 0.87]], 0.016, 4)
    drain = mh.cylinder(0.025, 0.699, 0.705, 8)
    return [_part(basin, splash, pedestal), _part(tap, drain, accent=True)]


@shape("toilet")
def toilet() -> list[Part]:
    # bowl at the front, tank and raised lid at the back, dark water seen from above
    outer = [(0.11, 0.09, 0.0, 0.0), (0.12, 0.09, 0.2, 0.0), (0.2, 0.17, 0.34, 0.04), (0.2, 0.17, 0.4, 0.04)]
    inner = [(0.17, 0.14, 0.4, 0.04), (0.12, 0.095, 0.3, 0.04), (0.06, 0.05, 0.22, 0.03)]
    rings = [mh.circle(a, b, z, 16) + np.array([dx, 0, 0]) for a, b, z, dx in outer + inner]
    bowl = mh.loft(rings)
    tank = mh.box((0.07, 0.19, 0.18), (-0.22, 0, 0.58))
    # a back block joins tank and bowl, so the tank does not float
    back = mh.box((0.07, 0.09, 0.2), (-0.15, 0, 0.2))
    tank_lid = mh.box((0.08, 0.2, 0.015), (-0.22, 0, 0.77))
    oval = [(0.19 * math.cos(t), 0.16 * math.sin(t)) for t in np.linspace(0, 2 * math.pi, 14, endpoint=False)]
    lid = mh.extrude(oval, 0.012, "z").moved((-0.13, 0, 0.6), (0, -80, 0))
    water = mh.circle(0.1, 0.08, 0.3, 12)
    water_disc = mh.loft([water + [0.04, 0, 0], water + [0.04, 0, 0.004]])
    flush = mh.box((0.01, 0.03, 0.012), (-0.145, 0.12, 0.7))
    return [_part(bowl, back, tank, tank_lid, lid), _part(water_disc, flush, accent=True)]


# --------------------------------------------------------------------------- screens


@shape("tv")
def tv() -> list[Part]:
    # a CRT set with rabbit ears: deep body and antenna, unlike the flat picture frame
    front = mh.box((0.04, 0.2, 0.16), (0.04, 0, 0.2))
    back = mh.loft(
        [
            np.array([[0.0, -0.19, 0.05], [0.0, 0.19, 0.05], [0.0, 0.19, 0.35], [0.0, -0.19, 0.35]]),
            np.array([[-0.17, -0.11, 0.1], [-0.17, 0.11, 0.1], [-0.17, 0.11, 0.3], [-0.17, -0.11, 0.3]]),
        ]
    )
    feet = mh.box((0.1, 0.14, 0.02), (-0.02, 0, 0.02))
    screen = mh.box((0.004, 0.16, 0.115), (0.08, -0.02, 0.215))
    knobs = [mh.box((0.006, 0.012, 0.012), (0.082, 0.175, z)) for z in (0.26, 0.2)]
    ears = [mh.tube([[-0.05, 0, 0.36], [-0.05, s * 0.15, 0.56]], 0.006, 4) for s in (-1, 1)]
    ear_base = mh.dome(0.04, 0.355, 8, 2).moved((-0.05, 0, 0))
    return [_part(front, back, feet), _part(screen, *knobs, *ears, ear_base, accent=True)]


# --------------------------------------------------------------------------- vehicles


@shape("car")
def car() -> list[Part]:
    # a saloon's side outline (bonnet, cabin, boot) with dark glass and tyres
    hy = 0.09
    profile = [(0.23, 0.04), (0.235, 0.1), (0.21, 0.13), (0.08, 0.145), (0.02, 0.21), (-0.1, 0.215),
               (-0.16, 0.15), (-0.225, 0.14), (-0.235, 0.1), (-0.225, 0.04)]  # fmt: skip
    body = mh.extrude(profile, hy, "y")
    side = mh.extrude([(0.065, 0.15), (0.025, 0.2), (-0.095, 0.204), (-0.14, 0.152)], hy + 0.002, "y")
    screen = mh.box((0.003, hy - 0.012, 0.028), (0.052, 0, 0.178), (0, -math.degrees(math.atan2(0.06, 0.065)), 0))
    rear = mh.box((0.003, hy - 0.012, 0.026), (-0.128, 0, 0.182), (0, math.degrees(math.atan2(0.06, 0.065)), 0))
    wheels = _wheels((-0.14, 0.14), hy - 0.005, 0.052, 0.022)
    return [body.part(), _part(side, screen, rear, wheels, accent=True)]


@shape("bus")
def bus() -> list[Part]:
    # a long tall box with a row of window panes, a windscreen and a door
    hx, hy, h = 0.45, 0.12, 0.36
    body = mh.extrude([(hx, 0.05), (hx + 0.01, 0.3), (hx - 0.01, h), (-hx, h), (-hx, 0.05)], hy, "y")
    panes = [mh.box((0.045, hy + 0.002, 0.05), (x, 0, 0.265)) for x in np.linspace(-0.36, 0.22, 6)]
    screen = mh.box((0.004, hy - 0.015, 0.07), (hx + 0.006, 0, 0.25))
    door = mh.box((0.035, 0.003, 0.11), (0.36, -hy, 0.18))
    wheels = _wheels((-0.3, 0.3), hy - 0.01, 0.06, 0.025)
    return [body.part(), _part(*panes, screen, door, wheels, accent=True)]


@shape("train")
def train() -> list[Part]:
    # a steam locomotive: boiler, chimney and cab set it apart from the bus
    chassis = mh.box((0.34, 0.11, 0.03), (0, 0, 0.11))
    boiler = mh.cylinder(0.1, -0.12, 0.3, 14).moved((0, 0, 0.24), (0, 90, 0))
    cab = mh.box((0.12, 0.13, 0.17), (-0.22, 0, 0.31))
    roof = mh.box((0.14, 0.145, 0.012), (-0.22, 0, 0.49))
    chimney = mh.lathe([(0, 0.3), (0.03, 0.3), (0.03, 0.4), (0.05, 0.44), (0, 0.44)], 10).moved((0.22, 0, 0))
    dome = mh.dome(0.04, 0.32, 8, 2).moved((0.05, 0, 0))
    catcher = mh.wedge(0.09, 0.1, 0.1, apex=0.0).moved((0.375, 0, 0.03))
    wheels = _wheels((-0.22, -0.02, 0.18), 0.1, 0.075, 0.02)
    windows = mh.box((0.05, 0.132, 0.05), (-0.22, 0, 0.38))
    return [_part(chassis, boiler, cab, roof, chimney, dome, catcher), _part(wheels, windows, accent=True)]


@shape("carriage")
def carriage() -> list[Part]:
    # a pram: deep basket with a hood, big wheels and a push handle
    arc = [(-0.06 + 0.25 * math.cos(a), 0.55 + 0.22 * math.sin(a)) for a in np.radians(np.linspace(180, 40, 6))]
    # side outline: the basket's curved belly, then the hood's arc back over the rear half
    profile = [(0.3, 0.56), (0.27, 0.44), (0.2, 0.36), (0.05, 0.32), (-0.12, 0.33), (-0.25, 0.4),
               (-0.305, 0.5)]  # fmt: skip
    profile += arc + [(0.05, 0.575), (0.3, 0.575)]
    body = mh.extrude(profile, 0.17, "y")
    handle = [mh.tube([[-0.28, s * 0.15, 0.45], [-0.45, s * 0.15, 0.8]], 0.012, 4) for s in (-1, 1)]
    grip = mh.tube([[-0.45, -0.17, 0.8], [-0.45, 0.17, 0.8]], 0.016, 5)
    struts = [mh.tube([[x * 0.7, s * 0.15, 0.36], [x, s * 0.2, 0.1]], 0.01, 4) for x in (-0.2, 0.2) for s in (-1, 1)]
    wheels = _wheels((-0.2, 0.2), 0.2, 0.1, 0.015, 12)
    # the dark opening of the basket, seen from the agent's eye height
    inside = mh.box((0.12, 0.15, 0.003), (0.17, 0, 0.575))
    return [_part(body, *handle, grip, *struts), _part(wheels, inside, accent=True)]


@shape("plane")
def plane() -> list[Part]:
    # an airliner lying on its belly: swept wings, tail fin and engines
    prof = [(0, -0.3), (0.012, -0.295), (0.03, -0.22), (0.04, -0.1), (0.04, 0.2), (0.03, 0.265),
            (0.012, 0.295), (0, 0.3)]  # fmt: skip
    fuselage = mh.lathe(prof, 12).scaled(1.25, 1.25, 1).moved((0, 0, 0.06), (0, 90, 0))
    wing = mh.extrude(
        [(0.08, 0.0), (-0.03, 0.33), (-0.08, 0.33), (-0.045, 0.0), (-0.08, -0.33), (-0.03, -0.33)], 0.007, "z"
    )
    stab = mh.extrude(
        [(-0.22, 0.0), (-0.27, 0.12), (-0.3, 0.12), (-0.29, 0.0), (-0.3, -0.12), (-0.27, -0.12)], 0.005, "z"
    )
    fin = mh.extrude([(-0.2, 0.08), (-0.29, 0.08), (-0.31, 0.2), (-0.275, 0.2)], 0.005, "y")
    engines = [mh.cylinder(0.018, -0.04, 0.04, 8).moved((0.03, y, 0.03), (0, 90, 0)) for y in (-0.14, 0.14)]
    cockpit = mh.box((0.02, 0.026, 0.01), (0.245, 0, 0.09), (0, 30, 0))
    windows = mh.box((0.14, 0.0405, 0.006), (0.05, 0, 0.072))
    return [_part(fuselage, wing.moved((0, 0, 0.05)), stab.moved((0, 0, 0.07)), fin, *engines),
            _part(cockpit, windows, accent=True)]  # fmt: skip


@shape("helicopter")
def helicopter() -> list[Part]:
    # the rotor spans no more than the body's length, so the cabin stays big in frame
    cabin = mh.ellipsoid((0.15, 0.1, 0.1), (0.05, 0, 0.17), segments=12, stacks=6)
    boom = mh.frustum(0.04, 0.014, 0.0, 0.3, 8).moved((-0.05, 0, 0.2), (0, -90, 0))
    fin = mh.extrude([(-0.29, 0.19), (-0.35, 0.19), (-0.37, 0.31), (-0.33, 0.31)], 0.006, "y")
    mast = mh.cylinder(0.014, 0.25, 0.3, 8)
    blades = [mh.box((0.34, 0.02, 0.005), (0, 0, 0.3), (0, 0, a)) for a in (35, -55)]
    tail_rotor = mh.box((0.006, 0.004, 0.065), (-0.35, 0.014, 0.25))
    glass = mh.ellipsoid((0.11, 0.09, 0.075), (0.1, 0, 0.19), segments=10, stacks=5)
    skids = [mh.tube([[-0.12, y, 0.012], [0.15, y, 0.012], [0.2, y, 0.045]], 0.01, 4) for y in (-0.09, 0.09)]
    struts = [mh.tube([[x, y * 0.09, 0.01], [x, y * 0.05, 0.1]], 0.007, 4) for x in (-0.04, 0.1) for y in (-1, 1)]
    return [_part(cabin, boom, fin, mast, *blades, tail_rotor), _part(glass, *skids, *struts, accent=True)]


@shape("boat")
def boat() -> list[Part]:
    # a sailing dinghy: open hull with a pointed bow, mast and two sails
    def ring(length: float, beam: float, z: float, x0: float = 0.0) -> np.ndarray:
        u = np.linspace(0, 1, 9)
        half = beam * (1 - u**2.2) ** 0.6
        xs = x0 - length + 2 * length * u
        star = np.stack([xs, half, np.full(9, z)], axis=1)
        port = np.stack([xs[-2::-1], -half[-2::-1], np.full(8, z)], axis=1)
        return np.concatenate([star, port[:-1]])

    outer = [ring(0.26, 0.05, 0.0, 0.02), ring(0.33, 0.11, 0.07), ring(0.35, 0.12, 0.12)]
    inner = [ring(0.33, 0.105, 0.12), ring(0.3, 0.08, 0.05)]
    hull = mh.loft(outer + inner)
    mast = mh.cylinder(0.008, 0.04, 0.7, 6).moved((0.05, 0, 0))
    # sails sheeted out to opposite sides, so they show their area even bow-on
    main = mh.extrude([(0.0, 0.15), (0.0, 0.68), (-0.28, 0.17)], 0.004, "y").moved((0.05, 0, 0), (0, 0, -28))
    jib = mh.extrude([(0.0, 0.6), (0.24, 0.14), (0.0, 0.15)], 0.004, "y").moved((0.06, 0, 0), (0, 0, 22))
    return [_part(hull, mast, main, jib)]


@shape("rocket")
def rocket() -> list[Part]:
    # upright on three fins, with a dark nozzle and porthole
    body = mh.lathe([(0, 0.06), (0.05, 0.06), (0.052, 0.2), (0.05, 0.31), (0.04, 0.38), (0.022, 0.44), (0, 0.47)], 14)
    fin = mh.extrude([(0.045, 0.2), (0.045, 0.06), (0.12, 0.0), (0.12, 0.07)], 0.006, "y")
    fins = [fin.moved(euler=(0, 0, a)) for a in (0, 120, 240)]
    nozzle = mh.lathe([(0, 0.02), (0.036, 0.02), (0.028, 0.062), (0, 0.062)], 10)
    window = mh.cylinder(0.02, -0.004, 0.004, 10).moved((0.05, 0, 0.3), (0, 90, 0))
    return [_part(body, *fins), _part(nozzle, window, accent=True)]


# --------------------------------------------------------------------------- figures


@shape("teddy")
def teddy() -> list[Part]:
    # a sitting bear: round ears, muzzle and legs stretched forward
    head = mh.sphere(0.1, 12, 6, (0.01, 0, 0.36))
    ears = [mh.ellipsoid((0.02, 0.04, 0.04), (0.0, y, 0.45), segments=8, stacks=4) for y in (-0.08, 0.08)]
    muzzle = mh.ellipsoid((0.045, 0.05, 0.04), (0.09, 0, 0.34), segments=8, stacks=4)
    body = mh.ellipsoid((0.1, 0.12, 0.14), (0, 0, 0.16), segments=10, stacks=5)
    limbs = [mh.ellipsoid((0.04, 0.04, 0.1), (0.05, y * 0.13, 0.2), (y * -20, 25, 0), 8, 4) for y in (-1, 1)]
    legs = [mh.ellipsoid((0.11, 0.05, 0.05), (0.1, y * 0.075, 0.05), segments=8, stacks=4) for y in (-1, 1)]
    face = [mh.sphere(0.014, 6, 3, (0.09, y, 0.39)) for y in (-0.04, 0.04)] + [mh.sphere(0.018, 6, 3, (0.133, 0, 0.35))]
    return [_part(head, *ears, muzzle), _part(body, *limbs, *legs), _part(*face, accent=True)]


@shape("rubber duck")
def rubber_duck() -> list[Part]:
    # the bath duck's outline: low body, upturned tail, big head and a flat beak
    body = mh.ellipsoid((0.13, 0.095, 0.075), (0, 0, 0.075), segments=12, stacks=6)
    tail = mh.ellipsoid((0.05, 0.04, 0.03), (-0.11, 0, 0.12), (0, 35, 0), 8, 4)
    head = mh.sphere(0.068, 12, 6, (0.065, 0, 0.185))
    beak = mh.ellipsoid((0.045, 0.04, 0.014), (0.135, 0, 0.17), (0, -8, 0), 8, 4)
    eyes = [mh.sphere(0.012, 6, 3, (0.115, y, 0.205)) for y in (-0.03, 0.03)]
    return [_part(body, tail, head, beak), _part(*eyes, accent=True)]


@shape("robot")
def robot() -> list[Part]:
    # stocky blocks, so it stays large in frame and never reads as the soft teddy
    legs = [mh.box((0.045, 0.04, 0.08), (0, y, 0.08)) for y in (-0.065, 0.065)]
    feet = [mh.box((0.065, 0.05, 0.02), (0.015, y, 0.02)) for y in (-0.065, 0.065)]
    torso = mh.box((0.08, 0.13, 0.1), (0, 0, 0.26))
    arms = [mh.box((0.035, 0.035, 0.09), (0.02, y * 0.17, 0.25), (0, -20, 0)) for y in (-1, 1)]
    neck = mh.box((0.025, 0.025, 0.02), (0, 0, 0.37))
    head = mh.box((0.075, 0.1, 0.065), (0, 0, 0.45))
    antenna = mh.tube([[0, 0, 0.51], [0, 0, 0.56]], 0.006, 4) + mh.sphere(0.02, 6, 3, (0, 0, 0.575))
    eyes = [mh.box((0.004, 0.022, 0.016), (0.075, y, 0.465)) for y in (-0.045, 0.045)]
    mouth = mh.box((0.004, 0.05, 0.008), (0.075, 0, 0.42))
    panel = mh.box((0.004, 0.07, 0.05), (0.08, 0, 0.27))
    return [_part(*legs, *feet, torso, *arms, neck, head, antenna), _part(*eyes, mouth, panel, accent=True)]


@shape("racket")
def racket() -> list[Part]:
    # lying flat: oval frame with a dark string grid, throat and a dark grip
    a, b, z = 0.14, 0.11, 0.016
    frame = mh.torus(a, 0.016, 20, 4, sy=b / a).moved((0.12, 0, z))
    throat = [mh.tube([[0.12 - a * 0.9, s * 0.05, z], [-0.05, 0, z]], 0.012, 4) for s in (-1, 1)]
    handle = mh.lathe([(0, 0), (0.018, 0), (0.018, 0.2), (0, 0.2)], 6).moved((-0.04, 0, z), (0, -90, 0))
    strings = []
    for x in np.linspace(-0.1, 0.1, 5):
        strings.append(mh.box((0.004, b * math.sqrt(1 - (x / a) ** 2) * 0.98, 0.003), (0.12 + x, 0, z)))
    for y in np.linspace(-0.076, 0.076, 5):
        strings.append(mh.box((a * math.sqrt(1 - (y / b) ** 2) * 0.98, 0.004, 0.003), (0.12, y, z)))
    grip = mh.lathe([(0, 0), (0.02, 0), (0.02, 0.11), (0, 0.11)], 6).moved((-0.13, 0, z), (0, -90, 0))
    return [_part(frame, *throat, handle), _part(*strings, grip, accent=True)]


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

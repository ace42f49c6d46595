"""The room as a MuJoCo model: an L-shaped floor, walls, lights, the agent's camera and object slots.

Built once per :class:`~env.config.EnvConfig`.  Objects live in ``max_objects`` mocap
"slots" of ``MAX_PARTS`` geoms each; a new episode rewrites the slots' geom types,
sizes, colours and poses in place (:mod:`env.physics`), so no model is compiled and no
GL context is created per episode.  Mesh parts are compiled in, at every size, as assets.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from env.catalog import SIZE_SCALE, SIZES
from env.config import EnvConfig
from env.shapes import SHAPES, shape_parts

#: Geom groups: what each render shows (mjvOption.geomgroup).
GROUP_ROOM, GROUP_OBJECT, GROUP_CEILING, GROUP_HIDDEN = 0, 1, 3, 5

FLOOR_RGB = (0.36, 0.33, 0.30)
WALL_RGBS = ((0.58, 0.56, 0.53), (0.50, 0.49, 0.47))  # two neutral greys, alternating, to help orientation
CEILING_RGB = (0.45, 0.45, 0.45)


def max_parts() -> int:
    """The most parts any shape has: the number of geoms per object slot."""
    return max(len(shape_parts(s)) for s in SHAPES)


def mesh_name(shape: str, part: int, size: str) -> str:
    return f"{shape.replace(' ', '_')}_{part}_{size}"


def l_polygon(cfg: EnvConfig) -> list[tuple[float, float]]:
    """The floor's outline, counter-clockwise, starting at the origin corner."""
    r = cfg.room
    return [
        (0.0, 0.0),
        (r.width, 0.0),
        (r.width, r.depth - r.cut_depth),
        (r.width - r.cut_width, r.depth - r.cut_depth),
        (r.width - r.cut_width, r.depth),
        (0.0, r.depth),
    ]


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in v)


def _box(name: str, centre, half, rgb, group: int) -> str:
    return (
        f'<geom name="{name}" type="box" pos="{_fmt(centre)}" size="{_fmt(half)}" '
        f'rgba="{_fmt(rgb)} 1" group="{group}"/>'
    )


def _floor_and_walls(cfg: EnvConfig) -> list[str]:
    r = cfg.room
    t, h = r.wall_thickness, r.wall_height
    x_cut, y_cut = r.width - r.cut_width, r.depth - r.cut_depth
    # The L as two rectangles: the full-width band below y_cut and the left column above it.
    rects = [(0.0, 0.0, r.width, y_cut), (0.0, y_cut, x_cut, r.depth)]
    geoms = []
    for i, (x0, y0, x1, y1) in enumerate(rects):
        if x1 - x0 <= 0 or y1 - y0 <= 0:
            continue
        cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
        geoms.append(_box(f"floor{i}", (cx, cy, -0.05), (hx, hy, 0.05), FLOOR_RGB, GROUP_ROOM))
        geoms.append(_box(f"ceiling{i}", (cx, cy, h + 0.05), (hx, hy, 0.05), CEILING_RGB, GROUP_CEILING))
    poly = l_polygon(cfg)
    for i, (a, b) in enumerate(zip(poly, poly[1:] + poly[:1], strict=True)):
        a, b = np.asarray(a), np.asarray(b)
        length = float(np.linalg.norm(b - a))
        if length == 0:
            continue
        d = (b - a) / length
        outward = np.array([d[1], -d[0]])  # the polygon is counter-clockwise
        centre = (a + b) / 2 + outward * t / 2
        half = (length / 2 + t, t / 2, h / 2) if abs(d[0]) > 0.5 else (t / 2, length / 2 + t, h / 2)
        geoms.append(_box(f"wall{i}", (*centre, h / 2), half, WALL_RGBS[i % 2], GROUP_ROOM))
    return geoms


def _mesh_assets(cfg: EnvConfig) -> list[str]:
    assets = []
    for shape in SHAPES:
        for j, part in enumerate(shape_parts(shape)):
            if part.kind != "mesh":
                continue
            for size in SIZES:
                s = SIZE_SCALE[size] * cfg.room.object_scale
                verts = np.asarray(part.vertices) * s
                face = f' face="{_fmt(np.asarray(part.faces).ravel())}"' if part.faces else ""
                assets.append(
                    f'<mesh name="{mesh_name(shape, j, size)}" vertex="{_fmt(verts.ravel())}"{face} inertia="shell"/>'
                )
    return assets


def build_xml(cfg: EnvConfig) -> str:
    """The MJCF text of the room for a config (object slots empty; see :mod:`env.physics`)."""
    r, a = cfg.room, cfg.agent
    side = int(max(2048, cfg.map_size))
    quality = '<quality shadowsize="0" offsamples="0" numslices="10" numstacks="5" numquads="1"/>'
    if not cfg.fast_render:
        quality = '<quality shadowsize="2048" offsamples="4"/>'
    span = max(r.width, r.depth) * 1.04
    slots = []
    n_parts = max_parts()
    for i in range(cfg.max_objects):
        # Slot geoms start as hidden spheres; physics.py rewrites them per episode.
        geoms = "".join(
            f'<geom name="obj{i}_{j}" type="sphere" size="0.01" group="{GROUP_HIDDEN}"/>' for j in range(n_parts)
        )
        slots.append(f'<body name="obj{i}" mocap="true" pos="{-10 - i} -10 0">{geoms}</body>')
    scene = "\n".join(_floor_and_walls(cfg) + slots)
    return f"""<mujoco model="probing_room">
  <compiler angle="degree"/>
  <!-- znear/zfar are multiples of the model's extent; the hidden slots parked outside the room
       would inflate it to tens of metres and clip everything near the camera. -->
  <statistic extent="1" center="{r.width / 2:.4g} {r.depth / 2:.4g} 1"/>
  <visual>
    <global offwidth="{side}" offheight="{side}" fovy="{a.fovy}"/>
    {quality}
    <headlight ambient="0.42 0.42 0.42" diffuse="0.38 0.38 0.38" specular="0 0 0"/>
    <map znear="0.02" zfar="50"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="0" density="0"/>
  </default>
  <asset>
    {"".join(_mesh_assets(cfg))}
  </asset>
  <worldbody>
    <light name="sun" directional="true" dir="0.3 0.2 -1" diffuse="0.45 0.45 0.45" specular="0 0 0"
           castshadow="false"/>
    <camera name="top_down" projection="orthographic" fovy="{span:.4g}"
            pos="{r.width / 2:.4g} {r.depth / 2:.4g} {r.wall_height + 5:.4g}" xyaxes="1 0 0 0 1 0"/>
    <body name="agent" mocap="true" pos="1 1 {a.eye_height}">
      <camera name="ego" fovy="{a.fovy}" xyaxes="0 -1 0 0 0 1"/>
    </body>
    {scene}
  </worldbody>
</mujoco>"""


@lru_cache(maxsize=8)
def _compiled(xml: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(xml)


def build_model(cfg: EnvConfig) -> mujoco.MjModel:
    """A fresh copy of the compiled room model (compiled once per distinct config)."""
    import copy

    return copy.copy(_compiled(build_xml(cfg)))

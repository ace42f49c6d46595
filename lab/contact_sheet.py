"""Contact sheet of the 50 shapes, rendered by the room's own pipeline (``python -m lab.contact_sheet``).

Each tile shows one shape, in one of the 10 colours, about 1.3 m in front of the
agent's camera: on the left the agent's 96x72 frame (pixels doubled, nothing
smoothed), on the right the same view rendered at 192x144.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from env.catalog import COLORS
from env.config import preset
from env.scene import ObjectSpec, Scene, footprint_radius
from env.shapes import SHAPES


def render_shape(env, shape: str, color: str, size: str = "large", distance: float = 1.3, yaw: float = -60.0):
    """The egocentric frame of one object in the middle of the room's long arm, seen from ``distance``."""
    cfg = env.cfg
    xy = (cfg.room.width / 2, (cfg.room.depth - cfg.room.cut_depth) / 2)
    obj = ObjectSpec(shape, color, size, xy, yaw, footprint_radius(shape, size, cfg.room))
    agent_xy = (xy[0] - distance, xy[1])
    env.reset(options={"scene": Scene([obj], agent_xy, 0.0)})
    p = env.physics
    centre = p.object_centres()[0]
    p.pitch = math.degrees(math.atan2(centre[2] - cfg.agent.eye_height, distance))
    p.sync()
    return env.renderer.rgb(p.data, p.ego_camera, cfg.width, cfg.height)


def contact_sheet(columns: int = 5) -> Image.Image:
    from env.room_env import RoomEnv

    small = RoomEnv(replace(preset("paper"), max_objects=1, min_objects=1))
    large = RoomEnv(replace(preset("paper"), max_objects=1, min_objects=1, width=192, height=144))
    tile_w, tile_h, label_h = 2 * 192 + 8, 144, 18
    rows = math.ceil(len(SHAPES) / columns)
    sheet = Image.new("RGB", (columns * tile_w, rows * (tile_h + label_h)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, shape in enumerate(SHAPES):
        color = COLORS[i % len(COLORS)]
        native = render_shape(small, shape, color)
        big = render_shape(large, shape, color)
        x, y = (i % columns) * tile_w, (i // columns) * (tile_h + label_h)
        sheet.paste(Image.fromarray(np.kron(native, np.ones((2, 2, 1), np.uint8))), (x, y))
        sheet.paste(Image.fromarray(big), (x + 192 + 4, y))
        draw.text((x + 4, y + tile_h + 3), f"{i}: {shape} ({color})", fill=(0, 0, 0))
    small.close()
    large.close()
    return sheet


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.contact_sheet [--out PNG]``: draw every shape and colour into one sheet."""
    parser = argparse.ArgumentParser(prog="python -m lab.contact_sheet", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/contact_sheet.png"), help="PNG to write")
    args = parser.parse_args(argv)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    contact_sheet().save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

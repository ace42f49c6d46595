"""The top-down map: the orthographic camera's image with the agent's path, position and heading."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw

from env.config import EnvConfig

PATH_RGB = (0, 0, 0)
AGENT_RGB = (255, 255, 255)
AGENT_EDGE_RGB = (0, 0, 0)


def world_to_map(cfg: EnvConfig, xy: np.ndarray | Sequence[float]) -> np.ndarray:
    """Pixel (column, row) of world points (..., 2) in the top-down map."""
    r = cfg.room
    span = max(r.width, r.depth) * 1.04  # the map camera's fovy, see env.room.build_xml
    xy = np.asarray(xy, dtype=float)
    size = cfg.map_size
    col = (xy[..., 0] - r.width / 2) / span * size + size / 2
    row = size / 2 - (xy[..., 1] - r.depth / 2) / span * size
    return np.stack([col, row], axis=-1)


def draw_map(image: np.ndarray, cfg: EnvConfig, path: Sequence[tuple[float, float]], yaw: float) -> np.ndarray:
    """The map image with the path as a line and the agent as an arrowhead at its end."""
    img = Image.fromarray(image)
    draw = ImageDraw.Draw(img)
    pts = world_to_map(cfg, np.asarray(path))
    if len(pts) > 1:
        draw.line([tuple(p) for p in pts], fill=PATH_RGB, width=max(2, cfg.map_size // 128))
    x, y = pts[-1]
    scale = cfg.agent.radius / (max(cfg.room.width, cfg.room.depth) * 1.04) * cfg.map_size * 1.6
    a = math.radians(yaw)
    tip = (x + 1.6 * scale * math.cos(a), y - 1.6 * scale * math.sin(a))
    left = (x + scale * math.cos(a + 2.5), y - scale * math.sin(a + 2.5))
    right = (x + scale * math.cos(a - 2.5), y - scale * math.sin(a - 2.5))
    draw.polygon([tip, left, right], fill=AGENT_RGB, outline=AGENT_EDGE_RGB)
    return np.asarray(img)

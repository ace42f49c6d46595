"""What the session thread renders after a step besides the agent's own frame: JPEGs, the HD camera, the pose.

Every function here touches the room's GL context or physics, so runs on the session thread that owns them.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from app.sessions.snapshot import RoomPose
from app.settings import ServerSettings
from env.config import EnvConfig
from env.room_env import RoomEnv


def encode_jpeg(rgb: np.ndarray, quality: int, scale: int = 1) -> bytes:
    """JPEG bytes of an (H, W, 3) uint8 image, upscaled ``scale`` times with nearest-neighbour pixels."""
    if scale > 1:
        rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def render_hd(room: RoomEnv, env_cfg: EnvConfig, settings: ServerSettings) -> bytes:
    """The agent's camera now, ``hd_width`` wide at the frame's aspect, as JPEG."""
    width = settings.hd_width
    height = max(1, round(width * env_cfg.height / env_cfg.width))
    rgb = room.renderer.rgb(room.physics.data, room.physics.ego_camera, width, height)
    return encode_jpeg(rgb, settings.jpeg_quality)


def room_pose(room: RoomEnv) -> RoomPose:
    """Where the agent and the objects are now, and the agent's path this episode."""
    p = room.physics
    return RoomPose(
        agent_position=(float(p.position[0]), float(p.position[1])),
        agent_yaw=float(p.yaw),
        agent_pitch=float(p.pitch),
        object_poses=p.object_poses()[: len(p.objects)],
        held=-1 if p.held is None else p.held.slot,
        trajectory=np.asarray(room.trajectory, dtype=float).reshape(-1, 2),
    )

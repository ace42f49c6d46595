"""The room of "Probing Emergent Semantics in Predictive Agents via Question Answering" in MuJoCo.

Importing ``env`` selects headless EGL rendering unless ``MUJOCO_GL`` is already set
(``osmesa`` is the fallback for machines without EGL).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as _gym  # noqa: E402

from env.actions import ACTIONS  # noqa: E402
from env.catalog import COLORS, SIZES  # noqa: E402
from env.config import PRESETS, AgentConfig, EnvConfig, RoomConfig, preset  # noqa: E402
from env.shapes import SHAPES  # noqa: E402

ENV_ID = "ProbingRoom-v0"

if ENV_ID not in _gym.registry:
    _gym.register(id=ENV_ID, entry_point="env.room_env:RoomEnv", max_episode_steps=None)

__all__ = [
    "ACTIONS",
    "COLORS",
    "ENV_ID",
    "PRESETS",
    "SHAPES",
    "SIZES",
    "AgentConfig",
    "EnvConfig",
    "RoomConfig",
    "preset",
]

"""The room of "Probing Emergent Semantics in Predictive Agents via Question Answering" in MuJoCo.

Importing ``env`` selects headless EGL rendering unless ``MUJOCO_GL`` is already set
(``osmesa`` is the fallback for machines without EGL) and single-threaded llvmpipe
rasterising unless ``LP_NUM_THREADS`` is set.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# Mesa's llvmpipe (the CPU renderer) splits each frame across rasteriser threads; for
# 96x72 frames the hand-off costs more than it saves: drawing in the calling thread is
# about 2x faster and leaves the other cores to other envs.
os.environ.setdefault("LP_NUM_THREADS", "0")

from env.glcheck import GL_BACKENDS, RenderBackendError, backend_error  # noqa: E402

if os.environ["MUJOCO_GL"] not in GL_BACKENDS + ("disable", "cgl", "wgl"):
    raise RenderBackendError(
        f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not a MuJoCo rendering backend; use one of {', '.join(GL_BACKENDS)}"
    )
try:
    import mujoco as _mujoco  # noqa: E402,F401  (reads MUJOCO_GL once, here)
except Exception as _err:  # a broken EGL/OSMesa fails at import
    raise backend_error(_err) from _err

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

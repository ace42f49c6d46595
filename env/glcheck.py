"""Which OpenGL backend MuJoCo can use here, and a clear error when none starts.

Kept free of ``import mujoco``: MuJoCo reads ``MUJOCO_GL`` once, at import, and a bad
value or a broken EGL fails right there.
"""

from __future__ import annotations

import os
import subprocess
import sys

GL_BACKENDS = ("egl", "osmesa", "glfw")


class RenderBackendError(RuntimeError):
    """No OpenGL backend could start; the message says which were tried and what to install."""


def _probe_backend(backend: str) -> bool:
    code = "import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free()"
    env = dict(os.environ, MUJOCO_GL=backend)
    try:
        run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return run.returncode == 0


def backend_error(cause: BaseException) -> RenderBackendError:
    """A :class:`RenderBackendError` that names the tried and the working ``MUJOCO_GL`` values."""
    current = os.environ.get("MUJOCO_GL", "(unset)")
    working = [b for b in GL_BACKENDS if b != current and _probe_backend(b)]
    hint = (
        f"these work here: {', '.join(working)} -- set MUJOCO_GL to one of them"
        if working
        else "none of " + ", ".join(GL_BACKENDS) + " works: install EGL/Mesa (Debian: "
        "apt-get install libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri) or OSMesa (libosmesa6) "
        "and set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
    )
    return RenderBackendError(
        f"could not start OpenGL with MUJOCO_GL={current} ({cause}); {hint}. MuJoCo reads MUJOCO_GL when it "
        "is first imported: import env before mujoco, or set MUJOCO_GL before Python starts"
    )

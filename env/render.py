"""Headless rendering of the room: egocentric RGB, segmentation and the top-down map.

One GL context per :class:`RoomRenderer` (contexts are current on one thread at a
time, so each worker process or session thread owns its renderer).  It calls
``mjv_updateScene``/``mjr_render``/``mjr_readPixels`` directly: ``mujoco.Renderer``
copies flags and re-binds the context on every frame, which costs a third of a
96x72 frame here.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from env.glcheck import RenderBackendError, backend_error
from env.room import GROUP_CEILING, GROUP_HIDDEN, GROUP_OBJECT, GROUP_ROOM

# The renderer whose GL context is current in each thread: several envs may share a thread.
_current = threading.local()


class RoomRenderer:
    """Renders one model's cameras into reusable buffers."""

    def __init__(self, model: mujoco.MjModel, max_width: int, max_height: int) -> None:
        self.model = model
        try:
            self._gl = mujoco.GLContext(max_width, max_height)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        except Exception as err:  # mujoco raises several types depending on the backend
            raise backend_error(err) from err
        _current.renderer = self
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, model.ngeom + 100))
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG", "mjRND_HAZE"):
            self._scene.flags[getattr(mujoco.mjtRndFlag, flag)] = 0
        self._option = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._buffers: dict[tuple[int, int], np.ndarray] = {}
        self._closed = False

    def _make_current(self) -> None:
        if getattr(_current, "renderer", None) is not self:
            self._gl.make_current()
            _current.renderer = self

    def _groups(self, *groups: int) -> None:
        self._option.geomgroup[:] = 0
        for g in groups:
            self._option.geomgroup[g] = 1

    def _draw(self, data: mujoco.MjData, camera: int, width: int, height: int) -> np.ndarray:
        if self._closed:
            raise RuntimeError("render called after close()")
        self._make_current()
        self._cam.fixedcamid = camera
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        rect = mujoco.MjrRect(0, 0, width, height)
        mujoco.mjr_render(rect, self._scene, self._ctx)
        buf = self._buffers.get((width, height))
        if buf is None:
            buf = self._buffers[(width, height)] = np.empty((height, width, 3), np.uint8)
        mujoco.mjr_readPixels(buf, None, rect, self._ctx)
        return buf

    def rgb(self, data: mujoco.MjData, camera: int, width: int, height: int) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 from a fixed camera, ceiling included."""
        self._groups(GROUP_ROOM, GROUP_OBJECT, GROUP_CEILING)
        return np.flipud(self._draw(data, camera, width, height)).copy()

    def top_down(self, data: mujoco.MjData, camera: int, size: int) -> np.ndarray:
        """The orthographic map camera's RGB image (size, size, 3), without the ceiling."""
        self._groups(GROUP_ROOM, GROUP_OBJECT)
        return np.flipud(self._draw(data, camera, size, size)).copy()

    def segmentation(self, data: mujoco.MjData, camera: int, width: int, height: int) -> np.ndarray:
        """Geom id of every pixel (height, width) int32; -1 where no geom is drawn."""
        self._groups(GROUP_ROOM, GROUP_OBJECT, GROUP_CEILING)
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        try:
            img = self._draw(data, camera, width, height).astype(np.int32)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 0
        segid = img[..., 0] + (img[..., 1] << 8) + (img[..., 2] << 16)
        n = self._scene.ngeom
        lookup = np.full(n + 1, -1, np.int32)
        geoms = self._scene.geoms
        for i in range(n):
            g = geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lookup[g.segid + 1] = g.objid
        return np.flipud(lookup[np.clip(segid, 0, n)])

    def close(self) -> None:
        """Free the GL resources (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._make_current()  # free this context's resources, not whichever is current
            self._ctx.free()
            self._gl.free()
        finally:
            if getattr(_current, "renderer", None) is self:
                _current.renderer = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


__all__ = ["GROUP_HIDDEN", "RenderBackendError", "RoomRenderer", "backend_error"]

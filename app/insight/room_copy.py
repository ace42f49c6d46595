"""A copy of a session's room as one of its snapshots saw it, on a thread of its own.

The insight views render what the room *would* show (the frames under other actions; a kept step's frame again)
without touching the session's room, whose physics and GL context belong to the session thread.  A
:class:`RoomWorker` is one thread owning one :class:`~env.room_env.RoomEnv` per room config (a GL context each is
current on one thread only); :func:`rebuild` puts such a room where a :class:`~app.sessions.snapshot.Snapshot` had
it: the episode's objects (as edited), their poses, the agent's position, heading, pitch and held object.  Rendering
is deterministic, so the copy's egocentric frame of a snapshot is the frame the agent saw then (a test).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np
import torch

from app.sessions.snapshot import Snapshot
from env.config import EnvConfig
from env.room_env import RoomEnv
from env.scene import Scene

T = TypeVar("T")
WORK_TIMEOUT_SECONDS = 60.0


def rebuild(room: RoomEnv, snap: Snapshot) -> None:
    """Put ``room`` (of the snapshot's room config) where ``snap`` had its room; ``ValueError`` without a pose."""
    pose = snap.pose
    if pose is None:
        raise ValueError(f"step {snap.step} has no pose to rebuild its room from")
    if room.scene is None or tuple(room.scene.objects) != tuple(snap.objects):  # else its slots hold these already
        room.reset(options={"scene": Scene(list(snap.objects), pose.agent_position, pose.agent_yaw)})
    room.physics.set_pose(pose.agent_position, pose.agent_yaw, pose.agent_pitch, pose.object_poses, pose.held)
    room.trajectory = [tuple(room.physics.position)]


def ego_frame(room: RoomEnv) -> np.ndarray:
    """The agent's egocentric frame of the room now ``(H, W, 3)`` uint8, as :class:`RoomEnv` renders it."""
    p, cfg = room.physics, room.cfg
    return room.renderer.rgb(p.data, p.ego_camera, cfg.width, cfg.height)


class RoomWorker:
    """One thread with a room of its own per room config, running the insight views' work one job at a time."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pool: ThreadPoolExecutor | None = None
        self._rooms: dict[str, RoomEnv] = {}  # touched on the worker thread only

    def run(self, env_cfg: EnvConfig, job: Callable[[RoomEnv], T], timeout: float = WORK_TIMEOUT_SECONDS) -> T:
        """``job(room)`` on the worker thread with its room of ``env_cfg``; its result (or its exception)."""
        with self._lock:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="insight")
            pool = self._pool
        return pool.submit(self._call, env_cfg, job).result(timeout)

    def _call(self, env_cfg: EnvConfig, job: Callable[[RoomEnv], T]) -> T:
        torch.set_num_threads(1)  # as the session threads: the other core is theirs
        key = repr(sorted(env_cfg.to_dict().items()))
        room = self._rooms.get(key)
        if room is None:
            room = self._rooms[key] = RoomEnv(env_cfg)
        with torch.inference_mode():
            return job(room)

    def close(self) -> None:
        """Close the rooms (their GL contexts, on the thread that owns them) and stop the thread."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is None:
            return
        pool.submit(self._close_rooms).result(WORK_TIMEOUT_SECONDS)
        pool.shutdown(wait=True)

    def _close_rooms(self) -> None:
        for room in self._rooms.values():
            room.close()
        self._rooms.clear()

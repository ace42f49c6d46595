"""What a session shows after one step, and the board that hands it between threads.

A :class:`Snapshot` is immutable: the session thread builds one after every step and publishes it
on its :class:`SnapshotBoard`, from which any thread reads the latest; listeners hear of each new
one, close hooks of the session thread's end.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agents.nets import CoreState
from app.live import LiveAnswers
from env.scene import ObjectSpec


@dataclass(frozen=True)
class RoomPose:
    """Where the agent and the objects are after a step (for 3D views; privileged, never shown to the agent)."""

    agent_position: tuple[float, float]
    """The agent's (x, y) on the floor, metres."""
    agent_yaw: float
    """Heading, degrees (0 looks along +x)."""
    agent_pitch: float
    """Camera pitch, degrees (negative looks down)."""
    object_poses: np.ndarray
    """(n, 7): each object's shape-frame position, then quaternion (w, x, y, z); a held object moves."""
    held: int
    """Slot of the held object, -1 for none."""
    trajectory: np.ndarray
    """(steps + 1, 2): the agent's (x, y) path this episode."""


@dataclass(frozen=True)
class Snapshot:
    """What a session shows after one step (immutable: handed between threads as is)."""

    version: int
    episode: int
    step: int
    reward: float
    episode_return: float
    visits: int
    done: bool
    seed: int
    level: str
    suggested_question: str
    ego_jpeg: bytes
    map_jpeg: bytes
    state: CoreState
    objects: tuple[ObjectSpec, ...]
    pose: RoomPose | None = None
    live: LiveAnswers | None = None
    rgb: np.ndarray | None = None
    """The egocentric frame as the agent saw it (H, W, 3) uint8, not upscaled (for recordings)."""
    ego_hd_jpeg: bytes | None = None
    """The agent's camera rendered at display resolution (``hd_width`` wide), while someone wants it."""
    best_pixels: np.ndarray | None = None
    """(n,) each object's most visible pixels in one frame so far this episode (the seen-object protocol)."""
    knowledge: dict | None = None
    """What the probe knows of each object (:func:`app.knowledge.knowledge`), while someone wants it."""
    policy_seed: int | None = None
    """The seed of the policy's action sampler this episode (with ``seed`` and a person's actions, the episode)."""
    last_seen: np.ndarray | None = None
    """(n,) the last step each object was in view so far this episode, -1 for none (while what is in view is
    tracked: see ``knowledge``)."""


class SnapshotBoard:
    """The latest snapshot, who listens for the next one, and who waits for the session thread's end."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._snapshot: Snapshot | None = None
        self._listeners: list[Callable[[], None]] = []
        self._close_hooks: list[Callable[[], None]] = []
        self._ended = False

    @property
    def latest(self) -> Snapshot | None:
        """The latest published snapshot, None before the first."""
        with self._lock:
            return self._snapshot

    @property
    def ended(self) -> bool:
        """Whether the session thread has ended."""
        return self._ended

    def publish(self, snap: Snapshot) -> None:
        """Make ``snap`` the latest and call every listener (on the publishing thread)."""
        with self._lock:
            self._snapshot = snap
            listeners = list(self._listeners)
        for listener in listeners:
            listener()

    def subscribe(self, listener: Callable[[], None]) -> None:
        with self._lock:
            self._listeners.append(listener)

    def unsubscribe(self, listener: Callable[[], None]) -> None:
        with self._lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    def clear_listeners(self) -> None:
        with self._lock:
            self._listeners.clear()

    def on_close(self, hook: Callable[[], None]) -> Callable[[], None]:
        """Call ``hook()`` once at the end (at once if it has ended); returns a function that removes it again."""
        with self._lock:
            if not self._ended:
                self._close_hooks.append(hook)
                return lambda: self._remove_close_hook(hook)
        hook()
        return lambda: None

    def _remove_close_hook(self, hook: Callable[[], None]) -> None:
        with self._lock:
            if hook in self._close_hooks:
                self._close_hooks.remove(hook)

    def end(self) -> list[Callable[[], None]]:
        """Mark the end; the close hooks to call now (each once: later ones run at once)."""
        with self._lock:
            self._ended = True
            hooks, self._close_hooks = self._close_hooks, []
        return hooks

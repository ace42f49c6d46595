"""Every step of a session's current episode, kept for rewinding: ``GET /api/sessions/{id}/steps/{t}``.

The session thread hands each snapshot it publishes to :meth:`StepHistory.keep`; a snapshot republished for the
same step (the followed question answered anew, the HD camera or the knowledge computed) replaces the one kept, so
a step shows what was last streamed at it.  A new episode drops the old one's steps, and at most ``max_steps`` are
kept (the oldest go first), so a session holds at most ``max_steps`` times :meth:`StepHistory.nbytes`'s per-step
figure.  What a kept step leaves out grows with the episode or is not shown: the frame as the agent saw it (its
JPEG is kept), the timeline of the followed question (each step keeps its top 5) and the agent's path so far.
"""

from __future__ import annotations

import json
import threading
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from app.sessions.snapshot import Snapshot


class KeptStep(NamedTuple):
    """One step as it was shown: its snapshot (lightened), the probe that answered and the action that led to it."""

    snapshot: Snapshot
    probe: str
    driver: str | None
    """Who picked the action that led to this step (:data:`~app.sessions.control.DRIVERS`); None at step 0."""
    action: int | None
    """The action that led to this step (an index of :data:`env.actions.ACTIONS`); None at step 0."""

    def nbytes(self) -> int:
        """The bytes this step holds: its JPEGs, the agent's state, the answers, the knowledge and the pose."""
        snap = self.snapshot
        n = len(snap.ego_jpeg) + len(snap.map_jpeg) + len(snap.ego_hd_jpeg or b"")
        n += snap.state.h.numel() * snap.state.h.element_size() + snap.state.c.numel() * snap.state.c.element_size()
        if snap.live is not None:
            n += len(json.dumps([snap.live.question, snap.live.answers]))
        if snap.knowledge is not None:
            n += len(json.dumps(snap.knowledge))
        arrays = [snap.best_pixels, snap.last_seen] + (
            [] if snap.pose is None else [snap.pose.object_poses, snap.pose.trajectory]
        )
        return n + sum(a.nbytes for a in arrays if a is not None)


class StepHistory:
    """The current episode's steps by number, at most ``max_steps`` of them (any thread reads, the session writes)."""

    def __init__(self, max_steps: int) -> None:
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.max_steps = max_steps
        self._lock = threading.Lock()
        self._episode: int | None = None
        self._steps: dict[int, KeptStep] = {}  # by step, oldest first

    def keep(self, snap: Snapshot, probe: str, driver: str | None, action: int | None) -> None:
        """Keep ``snap`` as its step's (replacing one kept for it); a new episode first drops the old one's steps."""
        pose = snap.pose
        if pose is not None:  # the path so far grows with the step: the map JPEG shows it
            pose = replace(pose, trajectory=np.zeros((0, 2)))
        live = snap.live if snap.live is None else replace(snap.live, timeline=())
        kept = KeptStep(replace(snap, rgb=None, pose=pose, live=live), probe, driver, action)
        with self._lock:
            if snap.episode != self._episode:
                self._episode, self._steps = snap.episode, {}
            self._steps[snap.step] = kept
            while len(self._steps) > self.max_steps:
                del self._steps[next(iter(self._steps))]

    @property
    def episode(self) -> int | None:
        """The episode whose steps are kept, None before the first."""
        return self._episode

    def get(self, step: int) -> KeptStep | None:
        """Step ``step`` of the current episode, None if it is not kept (not reached yet, or dropped)."""
        with self._lock:
            return self._steps.get(step)

    def steps(self) -> list[KeptStep]:
        """Every kept step, oldest first."""
        with self._lock:
            return list(self._steps.values())

    def describe_missing(self, step: int) -> str:
        """Why ``step`` is not kept, and which are."""
        kept = self.steps()
        if not kept:
            return f"step {step} is not kept: no step is"
        first, last = kept[0].snapshot.step, kept[-1].snapshot.step
        return (
            f"step {step} is not kept: episode {self._episode} keeps steps {first}..{last} "
            "(GET .../steps lists them; older episodes are dropped)"
        )

    def nbytes(self) -> int:
        """The bytes the kept steps hold (see :meth:`KeptStep.nbytes`)."""
        return sum(k.nbytes() for k in self.steps())

"""Sessions: one episode of the agent in the room per client, run off the event loop.

A :class:`Session` owns a room (and its GL context) in its own thread, which steps the room
and the agent's policy at the session's speed and publishes a :class:`Snapshot` after every
step: the egocentric view and the top-down map as JPEG, the counters and the agent's
recurrent state, and the probe's answers to the question the session follows with their
timeline (:mod:`app.live`).  The probe answers other questions on the latest snapshot's state
(:meth:`Session.answer`) from any thread.  The :class:`SessionManager` enforces the session
limit (a compare group of 2 or 3 agents in the same room takes one slot per agent), reaps idle
sessions and joins every thread on shutdown.

The modules, by concern: :mod:`~app.sessions.stepping` (the agent acting in its room),
:mod:`~app.sessions.render` (frames and pose), :mod:`~app.sessions.snapshot` (what is shown after a
step, handed between threads), :mod:`~app.sessions.questions` (ground truth, no-answer reasons and
what the probe knows of each object), :mod:`~app.sessions.control` (playback: commands and clock),
:mod:`~app.sessions.session` (the session that puts them together) and :mod:`~app.sessions.manager`.
"""

from app.sessions.control import ACTIONS, DRIVERS, FEATURES, WANTED_SECONDS, DriverConflict
from app.sessions.manager import COMPARE_SIZES, SessionLimitError, SessionManager, reap_forever
from app.sessions.render import encode_jpeg
from app.sessions.session import START_TIMEOUT_SECONDS, Session
from app.sessions.snapshot import RoomPose, Snapshot

__all__ = [
    "ACTIONS",
    "COMPARE_SIZES",
    "DRIVERS",
    "FEATURES",
    "START_TIMEOUT_SECONDS",
    "WANTED_SECONDS",
    "DriverConflict",
    "RoomPose",
    "Session",
    "SessionLimitError",
    "SessionManager",
    "Snapshot",
    "encode_jpeg",
    "reap_forever",
]

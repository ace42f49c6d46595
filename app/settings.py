"""Typed settings of the inspection web server (issue 5), one field one line, validated in ``__post_init__``.

``python -m app`` builds a :class:`ServerSettings` from its flags; tests build small ones directly.
"""

from __future__ import annotations

from dataclasses import dataclass

from agents.config import AGENT_KINDS
from env.config import PRESETS as ENV_PRESETS


@dataclass(frozen=True)
class ServerSettings:
    """Everything the server needs to start."""

    host: str = "127.0.0.1"
    """Interface to listen on; localhost unless told otherwise."""
    port: int = 8000
    """TCP port to listen on."""
    checkpoint: str | None = None
    """Checkpoint folder, its ``model.safetensors`` or a run folder; None runs an untrained agent."""
    agent: str = "lstm"
    """Agent kind when no checkpoint is given (a checkpoint names its own)."""
    preset: str = "cpu"
    """Room and network preset when no checkpoint is given (``cpu`` or ``paper``)."""
    max_sessions: int = 4
    """Most sessions at once; creating one more answers 503 "busy"."""
    idle_timeout_seconds: float = 120.0
    """A session with no stream client and no request for this long is closed."""
    reap_interval_seconds: float = 5.0
    """How often idle sessions are looked for."""
    steps_per_second: float = 30.0
    """Default playback speed of a session (agent steps per second)."""
    max_steps_per_second: float = 120.0
    """Fastest speed a client may ask for."""
    jpeg_quality: int = 80
    """JPEG quality of streamed frames, 1..95."""
    display_scale: int = 8
    """Integer upscale factor of the egocentric frame for display (48x36 -> 384x288 at 8)."""
    stream_queue_size: int = 2
    """Updates queued per stream client before the oldest is dropped (a slow client drops frames)."""
    max_question_chars: int = 200
    """Longest question accepted."""
    start_playing: bool = True
    """Whether a new session starts playing at once (tests start paused)."""
    seed: int | None = None
    """Seed of the agent's initialisation when untrained and of the rooms' seeds; None draws one."""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if self.agent not in AGENT_KINDS:
            raise ValueError(f"unknown agent {self.agent!r}; choose one of {', '.join(AGENT_KINDS)}")
        if self.preset not in ENV_PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; choose one of {', '.join(sorted(ENV_PRESETS))}")
        if self.max_sessions < 1:
            raise ValueError(f"max_sessions must be >= 1, got {self.max_sessions}")
        if self.idle_timeout_seconds <= 0 or self.reap_interval_seconds <= 0:
            raise ValueError("idle_timeout_seconds and reap_interval_seconds must be > 0")
        if not 0 < self.steps_per_second <= self.max_steps_per_second:
            raise ValueError("need 0 < steps_per_second <= max_steps_per_second")
        if not 1 <= self.jpeg_quality <= 95:
            raise ValueError(f"jpeg_quality must be in 1..95, got {self.jpeg_quality}")
        if not 1 <= self.display_scale <= 16:
            raise ValueError(f"display_scale must be in 1..16, got {self.display_scale}")
        if self.stream_queue_size < 1 or self.max_question_chars < 1:
            raise ValueError("stream_queue_size and max_question_chars must be >= 1")

"""Typed settings of the inspection web server, one field one line, validated in ``__post_init__``.

``python -m app`` builds a :class:`ServerSettings` from its flags (one per field it names, its help the field's
docstring: :func:`env.cli.config_arguments`); tests build small ones directly.  :data:`DEFAULT_CHECKPOINT` is the
agent the server and ``app.record`` use when given none.
"""

from __future__ import annotations

import ipaddress
import secrets
from dataclasses import dataclass
from pathlib import Path

from agents.config import AGENT_KINDS, AgentKind
from agents.config import PRESETS as TRAIN_PRESETS
from env.config import PRESETS as ENV_PRESETS

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "simcore_cpu_distinct"
"""The agent ``python -m app`` serves without ``--checkpoint``: the shipped SimCore agent of the ``cpu_distinct``
preset (the small room of ten shapes with distinct silhouettes, trained with the checked network and the fixed
explorer), with the post-hoc probe it ships (``posthoc/``); its room-mates under ``checkpoints/`` are the compare
set.  Resolved against the repository, so the command works from any folder."""

MIN_STEPS_PER_SECOND = 0.1
"""Slowest playback speed a client may ask for (a step every 10 s); slower ones would overflow a thread's wait."""
LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "::1", "[::1]")
"""Host names a loopback server answers to (a ``Host`` header naming anything else is refused: DNS rebinding)."""


def default_checkpoint() -> str | None:
    """The shipped checkpoint's folder if it is there, else None (an untrained agent)."""
    return str(DEFAULT_CHECKPOINT) if (DEFAULT_CHECKPOINT / "model.safetensors").is_file() else None


def is_loopback(host: str) -> bool:
    """Whether listening on ``host`` reaches this machine only (``localhost``, 127.x.x.x, ``::1``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class ServerSettings:
    """Everything the server needs to start."""

    host: str = "127.0.0.1"
    """Interface to listen on; localhost unless told otherwise."""
    port: int = 8000
    """TCP port to listen on."""
    checkpoint: str | None = None
    """Checkpoint folder, its ``model.safetensors`` or a run folder; None runs an untrained agent."""
    agent: AgentKind = "lstm"
    """Agent kind without a checkpoint (a checkpoint names its own)."""
    preset: str = "cpu"
    """Training preset (agents.config) whose network and probe an agent without a checkpoint has."""
    room: str | None = None
    """Room preset (env.config) of an agent without a checkpoint; none: the training preset's room."""
    compare: tuple[str, ...] = ()
    """Agents for compare mode beside the main one: agent kinds (untrained) or checkpoint folders; none: every
    exported agent under checkpoints_dir, else untrained lstm, cpca, simcore."""
    checkpoints_dir: str = "checkpoints"
    """Folder of exported agents, one sub-folder each (model.safetensors, probe.safetensors, config.json)."""
    max_sessions: int = 4
    """Most sessions at once; creating one more answers 503 "busy"."""
    idle_timeout_seconds: float = 120.0
    """A session with no stream client and no request for this long is closed."""
    reap_interval_seconds: float = 5.0
    """How often idle sessions are looked for."""
    steps_per_second: float = 10.0
    """Default playback speed of a session (agent steps per second): slow enough to watch the agent explore."""
    auto_next: bool = True
    """After an episode ends a playing session pauses, then starts a new room by itself (a control turns it off)."""
    auto_next_pause_seconds: float = 3.0
    """How long a finished episode stays on screen before the next room starts."""
    hd_width: int = 384
    """Width of the agent's camera rendered at display resolution (``frames/ego_hd.jpg``); height keeps the aspect."""
    max_steps_per_second: float = 120.0
    """Fastest speed a client may ask for."""
    jpeg_quality: int = 80
    """JPEG quality of streamed frames, 1..95."""
    display_scale: int = 8
    """Integer upscale factor of the egocentric frame for display (48x36 -> 384x288 at 8)."""
    stream_queue_size: int = 2
    """Updates queued per stream client before the oldest is dropped (a slow client drops frames)."""
    ticket_seconds: float = 30.0
    """How long a ticket (``POST /api/sessions/{id}/ticket``: a single-use stand-in for the token in a URL) stays
    valid unused."""
    max_question_chars: int = 200
    """Longest question accepted."""
    max_kept_steps: int = 1000
    """Most steps of its current episode a session keeps for rewinding (``GET .../steps/{t}``; the oldest go first,
    older episodes are dropped): about 18 kB a step with the page's views (at most 25 kB), so at most ~25 MB."""
    max_export_steps: int = 300
    """Most frames (one per kept step) an MP4 or GIF export may have (``GET .../export.mp4``); past it, 413."""
    max_export_megapixels: float = 100.0
    """Most pixels an export's frames may hold together, in millions (300 frames of 1012x314 are 95); past it, 413.
    A GIF holds them all while it is written, a byte a pixel: at most this many MB."""
    max_export_seconds: float = 60.0
    """An export that takes longer than this to draw and encode stops with 413 (ask for fewer steps)."""
    start_playing: bool = True
    """Whether a new session starts playing at once (tests start paused)."""
    seed: int | None = None
    """Seed of an untrained agent's weights and of the rooms; none draws one."""
    viser: bool = False
    """Serve the viser 3D view (its own loopback port, relayed under /viser/); ``python -m app`` turns it on, the
    dataclass leaves it off so that tests open no second port."""
    viser_port: int = 8080
    """The viser server's port; 0 picks a free one, and a taken port makes viser try the next ones up."""
    viser_max_hz: float = 15.0
    """Most updates per second the viser view sends (the session thread never waits for it)."""
    recordings_dir: str = "recordings"
    """Folder of the sessions' rerun recordings (``<name>.rrd`` and a ``<name>.json`` summary each)."""
    max_recording_steps: int = 5_000
    """A recording stops by itself after this many steps (cpu preset: ~9 kB a step, so at most ~45 MB)."""
    rerun_viewer: bool = True
    """Serve rerun's bundled web viewer under /rerun/ and live following over gRPC (each started on first use)."""
    rerun_grpc_port: int = 9876
    """Port of the gRPC server that followed sessions stream to (started on first use); 0 picks a free one."""
    rerun_viewer_cache: str | None = None
    """Folder rerun's web viewer is fetched into once; none: ~/.cache/probing-emergent-semantics/rerun-viewer-<v>."""
    app_token: str | None = None
    """Token every request needs (open ``/?app_token=T`` once, a cookie keeps it; scripts send ``Authorization:
    Bearer T``); none: generated when ``host`` is beyond loopback (``python -m app`` prints the URL), else none."""
    allowed_hosts: tuple[str, ...] = ()
    """Host names answered besides the loopback ones and ``host`` (others get 400); ``("*",)``: any name."""
    max_body_bytes: int = 65_536
    """Largest request body accepted; a longer one (declared or streamed) answers 413."""
    max_session_seconds: float = 3600.0
    """A session closes this long after it started, even with a stream client (so open sockets cannot hold slots)."""
    max_recordings: int = 200
    """Most ``.rrd`` files the recordings folder may hold; starting another answers 409 until some are deleted."""
    max_recordings_bytes: int = 2 * 1024**3
    """Most bytes the recordings folder may hold; starting another recording beyond it answers 409."""
    max_recordings_per_owner: int = 20
    """Most recordings one session may own (finished or being written); starting another answers 409."""
    header_timeout_seconds: float = 10.0
    """A connection that sends no complete request head this long after opening (or after a response) is closed."""
    keep_alive_seconds: int = 5
    """An idle keep-alive connection is closed after this long (uvicorn's ``timeout_keep_alive``)."""
    max_connections: int = 200
    """Most connections and requests at once; more are answered 503 (uvicorn's ``limit_concurrency``)."""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if self.agent not in AGENT_KINDS:
            raise ValueError(f"unknown agent {self.agent!r}; choose one of {', '.join(AGENT_KINDS)}")
        object.__setattr__(self, "compare", tuple(self.compare))
        if any(not isinstance(c, str) or not c.strip() for c in self.compare):
            raise ValueError(f"compare entries must be agent kinds or checkpoint paths, got {self.compare!r}")
        if self.preset not in TRAIN_PRESETS:
            raise ValueError(
                f"unknown training preset {self.preset!r}; choose one of {', '.join(sorted(TRAIN_PRESETS))}"
            )
        if self.room is not None and self.room not in ENV_PRESETS:
            raise ValueError(f"unknown room {self.room!r}; choose one of {', '.join(sorted(ENV_PRESETS))}")
        if self.max_sessions < 1:
            raise ValueError(f"max_sessions must be >= 1, got {self.max_sessions}")
        if self.idle_timeout_seconds <= 0 or self.reap_interval_seconds <= 0:
            raise ValueError("idle_timeout_seconds and reap_interval_seconds must be > 0")
        if not 0 < self.steps_per_second <= self.max_steps_per_second:
            raise ValueError("need 0 < steps_per_second <= max_steps_per_second")
        if not 1 <= self.jpeg_quality <= 95:
            raise ValueError(f"jpeg_quality must be in 1..95, got {self.jpeg_quality}")
        if self.auto_next_pause_seconds < 0:
            raise ValueError(f"auto_next_pause_seconds must be >= 0, got {self.auto_next_pause_seconds}")
        if not 64 <= self.hd_width <= 1920:
            raise ValueError(f"hd_width must be in 64..1920 pixels, got {self.hd_width}")
        if not 1 <= self.display_scale <= 16:
            raise ValueError(f"display_scale must be in 1..16, got {self.display_scale}")
        if self.stream_queue_size < 1 or self.max_question_chars < 1 or self.max_kept_steps < 1:
            raise ValueError("stream_queue_size, max_question_chars and max_kept_steps must be >= 1")
        if not 1 <= self.ticket_seconds <= 3600:
            raise ValueError(f"ticket_seconds must be in 1..3600 seconds, got {self.ticket_seconds}")
        if not 0 <= self.viser_port <= 65535:
            raise ValueError(f"viser_port must be in 0..65535 (0 picks a free port), got {self.viser_port}")
        if not 0 <= self.rerun_grpc_port <= 65535:
            raise ValueError(f"rerun_grpc_port must be in 0..65535 (0 picks a free port), got {self.rerun_grpc_port}")
        if self.rerun_viewer_cache is not None and not self.rerun_viewer_cache.strip():
            raise ValueError("rerun_viewer_cache must name a folder (or be None for the per-user cache)")
        if self.max_export_steps < 1 or self.max_export_megapixels <= 0 or self.max_export_seconds <= 0:
            raise ValueError("max_export_steps must be >= 1, max_export_megapixels and max_export_seconds > 0")
        if self.max_recording_steps < 1:
            raise ValueError(f"max_recording_steps must be >= 1, got {self.max_recording_steps}")
        if not self.recordings_dir.strip():
            raise ValueError("recordings_dir must name a folder")
        if not 0 < self.viser_max_hz <= 60:
            raise ValueError(f"viser_max_hz must be in (0, 60] updates per second, got {self.viser_max_hz}")
        self._check_limits()

    def _check_limits(self) -> None:
        object.__setattr__(self, "allowed_hosts", tuple(h.strip().lower() for h in self.allowed_hosts))
        if any(not h or "/" in h for h in self.allowed_hosts):
            raise ValueError(f"allowed_hosts must be host names (no scheme or path), got {self.allowed_hosts!r}")
        if self.app_token is not None and len(self.app_token) < 8:
            raise ValueError("app_token must have at least 8 characters")
        if self.app_token is None and not is_loopback(self.host):  # Jupyter's rule: never open beyond loopback
            object.__setattr__(self, "app_token", secrets.token_urlsafe(24))
        if self.steps_per_second < MIN_STEPS_PER_SECOND:
            raise ValueError(f"steps_per_second must be >= {MIN_STEPS_PER_SECOND}, got {self.steps_per_second}")
        if self.max_body_bytes < 1024:
            raise ValueError(f"max_body_bytes must be >= 1024, got {self.max_body_bytes}")
        if self.max_session_seconds <= 0 or self.header_timeout_seconds <= 0 or self.keep_alive_seconds < 1:
            raise ValueError("max_session_seconds and header_timeout_seconds must be > 0, keep_alive_seconds >= 1")
        if min(self.max_recordings, self.max_recordings_bytes, self.max_connections, self.max_recordings_per_owner) < 1:
            raise ValueError(
                "max_recordings, max_recordings_bytes, max_recordings_per_owner and max_connections must be >= 1"
            )

    @property
    def served_hosts(self) -> tuple[str, ...]:
        """The ``Host`` names the server answers to: ``("*",)`` when bound to every interface with none named."""
        if "*" in self.allowed_hosts or (self.host in ("0.0.0.0", "::", "") and not self.allowed_hosts):
            return ("*",)
        extra = () if self.host in ("0.0.0.0", "::") else (self.host.lower(),)
        return tuple(dict.fromkeys(LOOPBACK_HOSTS + extra + self.allowed_hosts))

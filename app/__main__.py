"""``python -m app`` (or ``probing-app``): serve the inspector on localhost:8000, its viser 3D view under /viser/."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from agents.checkpoint import CheckpointError
from agents.config import PRESETS as TRAIN_PRESETS
from app.agent import load_agents
from app.settings import DEFAULT_CHECKPOINT, ServerSettings, default_checkpoint
from env.cli import config_arguments, given_arguments, replace_arguments
from env.config import PRESETS as ENV_PRESETS

FLAGS = (
    "host",
    "port",
    "checkpoint",
    "agent",
    "preset",
    "room",
    "compare",
    "checkpoints_dir",
    "max_sessions",
    "max_steps_per_second",
    "max_kept_steps",
    "max_export_steps",
    "seed",
    "viser",
    "viser_port",
    "rerun_viewer",
    "rerun_grpc_port",
    "rerun_viewer_cache",
    "recordings_dir",
    "max_recordings",
    "max_recordings_per_owner",
    "app_token",
    "allowed_hosts",
)
"""The :class:`ServerSettings` fields that are flags; the others (timeouts, limits, sizes) keep their defaults."""
CLI_DEFAULTS = ServerSettings(viser=True)
"""The settings of a bare ``python -m app``: those of :class:`ServerSettings` with the viser view on."""


def parse_args(argv: Sequence[str] | None = None) -> ServerSettings:
    """Settings from the command line."""
    p = argparse.ArgumentParser(prog="python -m app", description=__doc__)
    p.add_argument(
        "--untrained",
        action="store_true",
        help="serve an untrained --agent (network of --preset, room of --room) instead of a checkpoint",
    )
    options = {
        "checkpoint": {
            "help": "checkpoint folder, model.safetensors or run folder "
            f"(default: the shipped checkpoints/{DEFAULT_CHECKPOINT.name})"
        },
        "preset": {"choices": sorted(TRAIN_PRESETS)},
        "room": {"choices": sorted(ENV_PRESETS)},
        "compare": {"metavar": "CKPT_OR_KIND"},
        "rerun_viewer_cache": {"metavar": "DIR"},
        "app_token": {"metavar": "TOKEN"},
        "allowed_hosts": {"metavar": "NAME"},
    }
    config_arguments(p, ServerSettings, only=FLAGS, options=options, base=CLI_DEFAULTS, title="server settings")
    a = p.parse_args(argv)
    given = given_arguments(a)
    if a.untrained and given.get("checkpoint"):
        p.error("--untrained and --checkpoint exclude each other")
    try:
        return replace_arguments(CLI_DEFAULTS, a, checkpoint=None if a.untrained else default_checkpoint())
    except ValueError as e:
        p.error(str(e))


def served_url(settings: ServerSettings, port: int) -> str:
    """The page's URL to print, with the app-wide token when there is one (as Jupyter prints its URL)."""
    host = "localhost" if settings.host in ("0.0.0.0", "::", "127.0.0.1") else settings.host
    host = f"[{host}]" if ":" in host else host
    return f"http://{host}:{port}/" + (f"?app_token={settings.app_token}" if settings.app_token else "")


def serve(settings: ServerSettings) -> None:
    """Take the port (exit at once if it is busy), load the agents (exit with the reason if a checkpoint cannot be
    used), then serve until interrupted, within uvicorn's limits (:mod:`app.serving`)."""
    import uvicorn

    from app.main import create_app
    from app.serving import bind_socket, uvicorn_config

    sock = bind_socket(settings.host, settings.port)  # before anything else starts: a busy port fails fast
    try:
        agents = load_agents(settings)
    except CheckpointError as e:
        sock.close()
        raise SystemExit(f"python -m app: cannot use a checkpoint: {e}") from None
    port = sock.getsockname()[1]
    print(f"python -m app: serving the inspector at {served_url(settings, port)}", flush=True)
    if settings.viser:  # viser's own port is loopback-only and relayed: the 3D view is under the app's port
        print(f"python -m app: its 3D view (viser) at {served_url(settings, port).split('?')[0]}viser/", flush=True)
    uvicorn.Server(uvicorn_config(create_app(settings, agents), settings, port=port)).run(sockets=[sock])


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m app [--port 8000] [--checkpoint DIR]``: parse the command line and serve."""
    serve(parse_args(argv))


if __name__ == "__main__":
    main()

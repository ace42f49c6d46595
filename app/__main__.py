"""``python -m app`` (or ``probing-app``): serve the inspector on localhost:8000, its viser 3D view under /viser/."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from agents.checkpoint import CheckpointError
from agents.config import AGENT_KINDS
from app.agent import DEFAULT_COMPARE_KINDS, load_agents
from app.settings import ServerSettings
from env.config import PRESETS as ENV_PRESETS

#: The agent ``python -m app`` serves without ``--checkpoint``: the shipped SimCore agent of the ``cpu_distinct``
#: preset (the small room of ten shapes with distinct silhouettes, trained with the checked network and the fixed
#: explorer), with the post-hoc probe it ships (``posthoc/``); its room-mates under ``checkpoints/`` are the compare
#: set. Resolved against the repository, so the command works from any folder.
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "simcore_cpu_distinct"


def default_checkpoint() -> str | None:
    """The shipped checkpoint's folder if it is there, else None (an untrained agent)."""
    return str(DEFAULT_CHECKPOINT) if (DEFAULT_CHECKPOINT / "model.safetensors").is_file() else None


def parse_args(argv: Sequence[str] | None = None) -> ServerSettings:
    """Settings from the command line."""
    d = ServerSettings()
    p = argparse.ArgumentParser(prog="python -m app", description=__doc__)
    p.add_argument("--host", default=d.host, help="interface to listen on (default: localhost only)")
    p.add_argument("--port", type=int, default=d.port, help="TCP port")
    p.add_argument(
        "--checkpoint",
        default=None,
        help="checkpoint folder, model.safetensors or run folder "
        f"(default: the shipped checkpoints/{DEFAULT_CHECKPOINT.name})",
    )
    p.add_argument(
        "--untrained", action="store_true", help="serve an untrained --agent of --preset instead of a checkpoint"
    )
    p.add_argument("--agent", default=d.agent, choices=AGENT_KINDS, help="agent kind without a checkpoint")
    p.add_argument("--preset", default=d.preset, choices=sorted(ENV_PRESETS), help="room preset without a checkpoint")
    p.add_argument(
        "--compare",
        nargs="+",
        default=list(d.compare),
        metavar="CKPT_OR_KIND",
        help="agents for compare mode beside the main one: agent kinds (untrained) or checkpoint folders "
        f"(default: every exported agent under --checkpoints-dir, else untrained {', '.join(DEFAULT_COMPARE_KINDS)})",
    )
    p.add_argument("--checkpoints-dir", default=d.checkpoints_dir, help="folder of exported agents")
    p.add_argument("--max-sessions", type=int, default=d.max_sessions, help="most sessions at once")
    p.add_argument(
        "--max-steps-per-second", type=float, default=d.max_steps_per_second, help="fastest speed a client may ask"
    )
    p.add_argument("--seed", type=int, default=None, help="seed of the untrained agent and the rooms")
    p.add_argument(
        "--viser", action=argparse.BooleanOptionalAction, default=True, help="serve the viser 3D view (default: on)"
    )
    p.add_argument(
        "--viser-port", type=int, default=d.viser_port, help="viser's loopback port, relayed under /viser/ (0: free)"
    )
    p.add_argument(
        "--rerun-viewer",
        action=argparse.BooleanOptionalAction,
        default=d.rerun_viewer,
        help="serve rerun's web viewer under /rerun/ and live following (default: on; both start on first use)",
    )
    p.add_argument("--rerun-grpc-port", type=int, default=d.rerun_grpc_port, help="live gRPC port (0: a free one)")
    p.add_argument(
        "--rerun-viewer-cache",
        metavar="DIR",
        default=d.rerun_viewer_cache,
        help="folder rerun's web viewer is fetched into once (default: ~/.cache/probing-emergent-semantics/"
        "rerun-viewer-<rerun version>)",
    )
    p.add_argument("--recordings-dir", default=d.recordings_dir, help="folder of the sessions' .rrd recordings")
    p.add_argument(
        "--app-token",
        default=None,
        metavar="TOKEN",
        help="token every request needs (default: none on loopback; beyond it one is generated and printed in the URL)",
    )
    p.add_argument(
        "--allowed-hosts",
        nargs="+",
        default=list(d.allowed_hosts),
        metavar="NAME",
        help="host names the server answers to besides localhost and --host (e.g. its DNS name; '*': any)",
    )
    a = p.parse_args(argv)
    if a.untrained and a.checkpoint:
        p.error("--untrained and --checkpoint exclude each other")
    checkpoint = None if a.untrained else (a.checkpoint or default_checkpoint())
    try:
        return ServerSettings(
            host=a.host,
            port=a.port,
            checkpoint=checkpoint,
            agent=a.agent,
            preset=a.preset,
            compare=tuple(a.compare),
            checkpoints_dir=a.checkpoints_dir,
            max_sessions=a.max_sessions,
            max_steps_per_second=a.max_steps_per_second,
            seed=a.seed,
            viser=a.viser,
            viser_port=a.viser_port,
            rerun_viewer=a.rerun_viewer,
            rerun_grpc_port=a.rerun_grpc_port,
            rerun_viewer_cache=a.rerun_viewer_cache,
            recordings_dir=a.recordings_dir,
            app_token=a.app_token,
            allowed_hosts=tuple(a.allowed_hosts),
        )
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

"""``python -m app`` (or ``probing-app``): serve the inspector with uvicorn on localhost:8000."""

from __future__ import annotations

import argparse

from agents.config import AGENT_KINDS
from app.settings import ServerSettings
from env.config import PRESETS as ENV_PRESETS


def parse_args(argv: list[str] | None = None) -> ServerSettings:
    """Settings from the command line."""
    d = ServerSettings()
    p = argparse.ArgumentParser(prog="python -m app", description=__doc__)
    p.add_argument("--host", default=d.host, help="interface to listen on (default: localhost only)")
    p.add_argument("--port", type=int, default=d.port, help="TCP port")
    p.add_argument("--checkpoint", default=None, help="checkpoint folder, model.safetensors or run folder")
    p.add_argument("--agent", default=d.agent, choices=AGENT_KINDS, help="agent kind without a checkpoint")
    p.add_argument("--preset", default=d.preset, choices=sorted(ENV_PRESETS), help="room preset without a checkpoint")
    p.add_argument("--max-sessions", type=int, default=d.max_sessions, help="most sessions at once")
    p.add_argument("--seed", type=int, default=None, help="seed of the untrained agent and the rooms")
    a = p.parse_args(argv)
    return ServerSettings(
        host=a.host, port=a.port, checkpoint=a.checkpoint, agent=a.agent, preset=a.preset,
        max_sessions=a.max_sessions, seed=a.seed,
    )


def main(settings: ServerSettings) -> None:
    """Run the server until interrupted."""
    import uvicorn

    from app.main import create_app

    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, timeout_graceful_shutdown=5)


def cli() -> None:
    main(parse_args())


if __name__ == "__main__":
    cli()

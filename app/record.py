"""``python -m app.record``: record one episode of the agent to a rerun ``.rrd`` file, without the server.

    python -m app.record --checkpoint C --seed S --question Q --out X.rrd [--steps N] [--level L]

The episode runs in a :class:`~app.sessions.Session` exactly as the server's would, recorded by
the same :class:`~app.recording_service.RecordingService` (so the file has the server's entities
and blueprint, and a ``X.json`` summary beside it), answering ``Q`` at every step.  Without
``--checkpoint`` the agent and its probe are untrained (they act and answer at random), and the
command says so.  A question the probe cannot take fails at once with the API's message.  Open
the file with ``rerun X.rrd`` or, with the server running, from the page's recordings list.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from agents.checkpoint import CheckpointError
from agents.config import PRESETS as TRAIN_PRESETS
from agents.config import AgentKind
from app.paths import UnsafeNameError, check_name
from app.questions import QuestionRejected, check_question
from app.settings import DEFAULT_CHECKPOINT, default_checkpoint
from env.cli import config_arguments, given_arguments
from env.config import PRESETS as ENV_PRESETS
from env.questions.templates import LEVELS


@dataclass(frozen=True)
class RecordConfig:
    """One recorded episode."""

    out: str
    """The ``.rrd`` file to write; its name (without ``.rrd``) uses letters, digits, ``_`` or ``-``."""
    question: str
    """The question the probe answers at every step."""
    checkpoint: str | None = None
    """Checkpoint folder, its ``model.safetensors`` or a run folder; None records an untrained agent."""
    seed: int = 0
    """Seed of the room (and of an untrained agent's weights)."""
    steps: int | None = None
    """Steps to record after the first frame; none: the whole episode."""
    level: str | None = None
    """Question level of the room's suggested question (``color``, ...); none draws one."""
    agent: AgentKind = "lstm"
    """Agent kind without a checkpoint."""
    preset: str = "cpu"
    """Training preset (agents.config) whose network and probe an agent without a checkpoint has."""
    room: str | None = None
    """Room preset (env.config) of an agent without a checkpoint; none: the training preset's room."""
    overwrite: bool = False
    """Replace ``out`` if it exists (else refuse)."""

    def __post_init__(self) -> None:
        path = Path(self.out)
        if path.suffix != ".rrd":
            raise ValueError(f"--out must name an .rrd file, got {self.out!r}")
        check_name(path.stem, "--out file name")
        if self.steps is not None and self.steps < 0:
            raise ValueError(f"--steps must be >= 0, got {self.steps}")
        if self.level is not None and self.level not in LEVELS:
            raise ValueError(f"unknown level {self.level!r}; choose one of {', '.join(LEVELS)}")


def record(cfg: RecordConfig) -> dict:
    """Record the episode; the recording's summary (name, steps, size, ...).

    Raises :class:`~app.questions.QuestionRejected` for a question the probe cannot take and
    ``FileExistsError`` when ``cfg.out`` exists and ``overwrite`` is off.
    """
    from app.agent import load_inspected_agent
    from app.recording_service import RecordingService
    from app.sessions import Session
    from app.settings import ServerSettings

    torch.set_num_threads(1)
    out = Path(cfg.out)
    if out.exists() and not cfg.overwrite:
        raise FileExistsError(f"{out} exists; pass --overwrite to replace it")
    settings = ServerSettings(
        checkpoint=cfg.checkpoint,
        agent=cfg.agent,
        preset=cfg.preset,
        room=cfg.room,
        seed=cfg.seed,
        start_playing=False,
        display_scale=1,
        recordings_dir=str(out.parent),
        rerun_viewer=False,
        max_recording_steps=10**9,
    )
    agent = load_inspected_agent(settings)
    question = check_question(cfg.question, agent.vocab, settings.max_question_chars)
    if not agent.trained:
        print("python -m app.record: recording an untrained agent (it acts and answers at random)")
    service = RecordingService(settings)
    if out.exists():
        service.delete(out.stem)
    session = Session("record", agent, settings, cfg.seed, cfg.level)
    session.start()
    try:
        service.start(session, out.stem, question)
        steps = agent.env_config.episode_steps if cfg.steps is None else cfg.steps
        for _ in range(steps):
            if session.snapshot().done:
                break
            session.control("step")
            session.wait_idle()
        return service.stop(session.id)
    finally:
        session.close()
        service.close()


def parse_args(argv: Sequence[str] | None = None) -> RecordConfig:
    """The config from the command line (a usage error for a bad value)."""
    p = argparse.ArgumentParser(prog="python -m app.record", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--untrained",
        action="store_true",
        help="record an untrained --agent (network of --preset, room of --room) instead",
    )
    options = {
        "out": {"required": True},
        "question": {
            "required": True,
            "help": "The question the probe answers at every step, e.g. 'What is the color of the chair?'",
        },
        "checkpoint": {"help": f"checkpoint folder (default: the shipped checkpoints/{DEFAULT_CHECKPOINT.name})"},
        "level": {"choices": LEVELS},
        "preset": {"choices": sorted(TRAIN_PRESETS)},
        "room": {"choices": sorted(ENV_PRESETS)},
    }
    config_arguments(p, RecordConfig, options=options, title="the recording")
    a = p.parse_args(argv)
    given = given_arguments(a)
    if a.untrained and given.get("checkpoint"):
        p.error("--untrained and --checkpoint exclude each other")
    try:
        return RecordConfig(**{"checkpoint": None if a.untrained else default_checkpoint(), **given})
    except (ValueError, UnsafeNameError) as e:
        p.error(str(e))


def main(argv: Sequence[str] | None = None) -> None:
    """Parse, record, print where the file is; exit status 2 for a bad question or an existing file."""
    cfg = parse_args(argv)
    try:
        done = record(cfg)
    except QuestionRejected as e:
        print(f"python -m app.record: bad --question: {e.message}", file=sys.stderr)
        raise SystemExit(2) from None
    except (FileExistsError, CheckpointError) as e:
        print(f"python -m app.record: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"wrote {cfg.out}: {done['steps']} steps, {done['size'] / 1e6:.2f} MB (open it with: rerun {cfg.out})")


if __name__ == "__main__":
    main()

"""Command line of the question suite: ``python -m env.questions stats|sample`` (see ``report``)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from env.cli import config_arguments, replace_arguments
from env.config import PRESETS, preset
from env.questions.report import format_room, format_stats, question_stats, room_report
from env.questions.sample import RoomSampler, scene_sampler
from env.questions.split import SPLITS


@dataclass(frozen=True)
class QuestionsConfig:
    """The rooms a command reports on."""

    room: str = "paper"
    """Room preset (env.config)."""
    split: str = "all"
    """Compositional split of shape questions."""
    seed: int = 0
    """Seed of the sampled rooms."""
    rooms: int = 200
    """Rooms sampled for the measured figures."""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The parsed command line: ``command``, ``json`` and the :class:`QuestionsConfig` as ``cfg``."""
    parser = argparse.ArgumentParser(prog="python -m env.questions", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    stats = sub.add_parser("stats", help="per level: template space, questions per room, entropy, ceiling")
    sample = sub.add_parser("sample", help="one room's objects and all its questions with answers")
    options = {"room": {"choices": sorted(PRESETS)}, "split": {"choices": SPLITS}}
    config_arguments(stats, QuestionsConfig, only=("rooms", "seed", "room", "split"), options=options, title="rooms")
    options["seed"] = {"required": True, "help": "Seed of the room."}
    config_arguments(sample, QuestionsConfig, only=("seed", "room", "split"), options=options, title="the room")
    for p in (stats, sample):
        p.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    args.cfg = replace_arguments(QuestionsConfig(), args)
    return args


def run(args: argparse.Namespace, draw_room: RoomSampler = scene_sampler) -> None:
    """Run one parsed command with rooms from ``draw_room``, printing to stdout."""
    cfg: QuestionsConfig = args.cfg
    env_cfg = preset(cfg.room)
    if args.command == "stats":
        report = question_stats(env_cfg, n_rooms=cfg.rooms, seed=cfg.seed, split=cfg.split, draw_room=draw_room)
        text = json.dumps(report, indent=2) if args.json else format_stats(report)
    else:
        room = room_report(cfg.seed, env_cfg, split=cfg.split, draw_room=draw_room)
        text = json.dumps(room, indent=2) if args.json else format_room(room)
    sys.stdout.write(text + "\n")


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m env.questions stats|sample``: parse the command line and run it."""
    run(parse_args(argv))

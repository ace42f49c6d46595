"""Command line of the question suite: ``python -m env.questions stats|sample`` (see ``report``)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from env.config import PRESETS, preset
from env.questions.report import format_room, format_stats, question_stats, room_report
from env.questions.sample import RoomSampler, scene_sampler
from env.questions.split import SPLITS


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The parsed command line."""
    parser = argparse.ArgumentParser(prog="python -m env.questions", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    stats = sub.add_parser("stats", help="per level: template space, questions per room, entropy, ceiling")
    stats.add_argument("--rooms", type=int, default=200, help="rooms sampled for the measured figures")
    stats.add_argument("--seed", type=int, default=0, help="seed of the sampled rooms")
    sample = sub.add_parser("sample", help="one room's objects and all its questions with answers")
    sample.add_argument("--seed", type=int, required=True, help="seed of the room")
    for p in (stats, sample):
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.add_argument("--preset", default="paper", choices=sorted(PRESETS), help="room preset (env.config)")
        p.add_argument("--split", default="all", choices=SPLITS, help="compositional split of shape questions")
    return parser.parse_args(argv)


def run(args: argparse.Namespace, draw_room: RoomSampler = scene_sampler) -> None:
    """Run one parsed command with rooms from ``draw_room``, printing to stdout."""
    env_cfg = preset(args.preset)
    if args.command == "stats":
        report = question_stats(env_cfg, n_rooms=args.rooms, seed=args.seed, split=args.split, draw_room=draw_room)
        text = json.dumps(report, indent=2) if args.json else format_stats(report)
    else:
        room = room_report(args.seed, env_cfg, split=args.split, draw_room=draw_room)
        text = json.dumps(room, indent=2) if args.json else format_room(room)
    sys.stdout.write(text + "\n")


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m env.questions stats|sample``: parse the command line and run it."""
    run(parse_args(argv))

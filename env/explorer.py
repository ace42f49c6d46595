"""A scripted explorer: a persistent random walk that turns away from walls.

Useful as a demo policy and to train auxiliary losses before paying for RL (see the
agents issue).  It reads only the agent's own progress (whether the last move
advanced it), never privileged state beyond the agent's position.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from env.actions import ACTIONS
from env.cli import config_arguments, replace_arguments
from env.config import PRESETS, EnvConfig

FORWARD, LEFT, RIGHT = ACTIONS.index("MOVE_FORWARD"), ACTIONS.index("LOOK_LEFT"), ACTIONS.index("LOOK_RIGHT")
UP, DOWN = ACTIONS.index("LOOK_UP"), ACTIONS.index("LOOK_DOWN")


class RandomWalkExplorer:
    """Scan the room with a full turn, then walk forward for a random while and turn a random amount.

    Blocked means a forward step advanced the agent by less than half a ``move_step``: pushing into a
    wall or an object slides the body a few millimetres a step, which is not progress.  When blocked it
    turns away by a random amount before walking on.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        turn_prob: float = 0.08,
        mean_turn: int = 12,
        move_step: float = 0.1,
        turn_step: float = 9.0,
        opening_scan: bool = True,
    ) -> None:
        if move_step <= 0 or turn_step <= 0:
            raise ValueError(f"move_step and turn_step must be > 0, got {move_step} and {turn_step}")
        self.rng = rng
        self.turn_prob = turn_prob
        self.mean_turn = mean_turn
        self.move_step = move_step
        self.opening_scan = opening_scan
        self.scan_steps = math.ceil(360.0 / turn_step)
        self._queue: list[int] = []
        self._last: np.ndarray | None = None
        self._last_action = -1
        self.reset()

    @classmethod
    def for_room(cls, rng: np.random.Generator, cfg: EnvConfig, **kwargs: Any) -> RandomWalkExplorer:
        """An explorer whose blocked test and opening scan use ``cfg``'s step and turn sizes."""
        return cls(rng, move_step=cfg.agent.move_step, turn_step=cfg.agent.turn_step, **kwargs)

    def reset(self) -> None:
        """Start a new episode: the opening scan (one full turn, a random way) comes first."""
        self._queue.clear()
        self._last = None
        self._last_action = -1
        if self.opening_scan:
            self._queue = [int(self.rng.choice([LEFT, RIGHT]))] * self.scan_steps

    def blocked(self, position: np.ndarray) -> bool:
        """Whether the last action was a forward step that advanced less than half a step."""
        if self._last_action != FORWARD or self._last is None:
            return False
        return float(np.linalg.norm(np.asarray(position, float)[:2] - self._last[:2])) < 0.5 * self.move_step

    def act(self, position: np.ndarray) -> int:
        """The next action, given the agent's current position (its only input)."""
        if self.blocked(position):
            self._queue = [int(self.rng.choice([LEFT, RIGHT]))] * int(self.rng.integers(8, 3 * self.mean_turn))
        self._last = np.array(position, dtype=float)
        if not self._queue:
            if self.rng.random() < self.turn_prob:
                turn = int(self.rng.choice([LEFT, RIGHT]))
                self._queue = [turn] * int(self.rng.geometric(1 / self.mean_turn))
            else:
                self._queue = [FORWARD] * int(self.rng.integers(1, 6))
        self._last_action = self._queue.pop(0)
        return self._last_action


def baseline_returns(preset_name: str = "cpu", episodes: int = 150, seed: int = 0) -> dict[str, dict[str, float]]:
    """Mean exploration return (and its standard error) of a uniform random policy and of the random walk."""
    from env.config import preset
    from env.room_env import RoomEnv

    room = RoomEnv(preset(preset_name))
    rng = np.random.default_rng(seed)
    out = {}
    for name in ("uniform_random", "random_walk"):
        walker, returns = RandomWalkExplorer.for_room(rng, room.cfg), []
        for ep in range(episodes):
            room.reset(seed=seed * 100_000 + ep)
            walker.reset()
            total, done = 0.0, False
            while not done:
                a = int(rng.integers(len(ACTIONS))) if name == "uniform_random" else walker.act(room.physics.position)
                _, r, term, trunc, _ = room.step(a)
                total, done = total + r, term or trunc
            returns.append(total)
        out[name] = {"mean": float(np.mean(returns)), "sem": float(np.std(returns) / np.sqrt(len(returns)))}
    room.close()
    return out


SEEN_PIXELS = 50  # an object counts as seen once this many of its pixels were visible in one frame
BIG_PIXELS = 20  # a frame "shows an object" when its largest object has at least this many pixels


def explorer_stats(preset_name: str = "cpu10_small", episodes: int = 100, seed: int = 0) -> dict[str, Any]:
    """How well the scripted explorer sees its rooms: the stuck share and per-object coverage.

    ``stuck_forward_share``: forward steps that advanced less than half a step; ``stuck_episode_share``:
    episodes in which such steps are at least 30% of all steps; ``frames_with_object``: frames whose largest
    object has at least :data:`BIG_PIXELS` visible pixels; ``objects_seen``: objects with at least
    :data:`SEEN_PIXELS` visible pixels in some frame, ``objects_never_visible``: objects with not one pixel;
    ``rooms_fully_seen``: episodes in which every object was seen.
    """
    from dataclasses import replace

    from env.config import preset
    from env.room_env import RoomEnv

    cfg = replace(preset(preset_name), track_visibility=True)
    room = RoomEnv(cfg)
    forward = stuck = frames = framed = objects = seen = never = full = stuck_episodes = 0
    first_seen: list[int] = []
    try:
        for ep in range(episodes):
            walker = RandomWalkExplorer.for_room(np.random.default_rng([seed, ep]), cfg)
            _, info = room.reset(seed=seed * 100_000 + ep)
            n = int(info["num_objects"])
            best = np.zeros(n, np.int64)
            first = np.full(n, -1)
            ep_stuck, steps, done = 0, 0, False
            while not done:
                before = room.physics.position.copy()
                a = walker.act(room.physics.position)
                _, _, term, trunc, info = room.step(a)
                done = term or trunc
                pixels = np.asarray(info["visible_pixels"][:n])
                if a == FORWARD:
                    forward += 1
                    moved = float(np.linalg.norm(room.physics.position[:2] - before[:2]))
                    if moved < 0.5 * cfg.agent.move_step:
                        stuck, ep_stuck = stuck + 1, ep_stuck + 1
                newly = (pixels >= SEEN_PIXELS) & (first < 0)
                first[newly] = steps
                best = np.maximum(best, pixels)
                frames += 1
                framed += int(pixels.max(initial=0) >= BIG_PIXELS)
                steps += 1
            objects += n
            seen += int((best >= SEEN_PIXELS).sum())
            never += int((best == 0).sum())
            full += int((best >= SEEN_PIXELS).all())
            stuck_episodes += int(ep_stuck >= 0.3 * steps)
            first_seen += [int(f) for f in first if f >= 0]
    finally:
        room.close()
    return {
        "preset": preset_name,
        "episodes": episodes,
        "seed": seed,
        "stuck_forward_share": stuck / max(forward, 1),
        "stuck_episode_share": stuck_episodes / episodes,
        "frames_with_object": framed / max(frames, 1),
        "objects_seen": seen / max(objects, 1),
        "objects_never_visible": never / max(objects, 1),
        "rooms_fully_seen": full / episodes,
        "median_first_seen_step": float(np.median(first_seen)) if first_seen else None,
    }


@dataclass(frozen=True)
class ExplorerRunConfig:
    """Episodes of the scripted explorer or baselines."""

    room: str = "cpu10_small"
    """Room preset (env.config)."""
    episodes: int = 100
    """Episodes to run."""
    seed: int = 0
    """Seed of rooms and policies."""


COMMANDS: dict[str, tuple[str, ExplorerRunConfig]] = {
    "stats": ("stuck share and per-object coverage", ExplorerRunConfig()),
    "baseline": ("returns of scripted baselines", ExplorerRunConfig(room="cpu", episodes=150)),
}
"""Each command of ``python -m env.explorer``: what it prints and its defaults."""


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m env.explorer {stats,baseline}``: the explorer's coverage, or the scripted baselines' returns."""
    import argparse
    import json

    parser = argparse.ArgumentParser(prog="python -m env.explorer", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (what, base) in COMMANDS.items():
        p = sub.add_parser(name, help=what, description=what)
        config_arguments(p, ExplorerRunConfig, base=base, options={"room": {"choices": sorted(PRESETS)}})
        p.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    cfg = replace_arguments(COMMANDS[args.command][1], args)
    run = explorer_stats if args.command == "stats" else baseline_returns
    result = run(cfg.room, cfg.episodes, cfg.seed)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key, value in result.items():
            print(f"{key:<24} {value:.3f}" if isinstance(value, float) else f"{key:<24} {value}")


if __name__ == "__main__":
    main()

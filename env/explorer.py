"""A scripted explorer: a persistent random walk that turns away from walls.

Useful as a demo policy and to train auxiliary losses before paying for RL (see the
agents issue).  It reads only the agent's own progress (whether the last move
advanced it), never privileged state beyond the agent's position.
"""

from __future__ import annotations

import numpy as np

from env.actions import ACTIONS

FORWARD, LEFT, RIGHT = ACTIONS.index("MOVE_FORWARD"), ACTIONS.index("LOOK_LEFT"), ACTIONS.index("LOOK_RIGHT")
UP, DOWN = ACTIONS.index("LOOK_UP"), ACTIONS.index("LOOK_DOWN")


class RandomWalkExplorer:
    """Walk forward for a random while, then turn a random amount; turn harder when blocked."""

    def __init__(self, rng: np.random.Generator, turn_prob: float = 0.08, mean_turn: int = 12) -> None:
        self.rng = rng
        self.turn_prob = turn_prob
        self.mean_turn = mean_turn
        self._queue: list[int] = []
        self._last: np.ndarray | None = None
        self._last_action = -1

    def reset(self) -> None:
        self._queue.clear()
        self._last = None
        self._last_action = -1

    def act(self, position: np.ndarray) -> int:
        moved = self._last is None or not np.allclose(position, self._last)
        blocked = self._last_action == FORWARD and not moved
        self._last = np.array(position, dtype=float)
        if blocked:
            self._queue = [self.rng.choice([LEFT, RIGHT])] * int(self.rng.integers(8, 3 * self.mean_turn))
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
        walker, returns = RandomWalkExplorer(rng), []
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


if __name__ == "__main__":
    import argparse
    import json

    parser = argparse.ArgumentParser(description="Exploration return of scripted baselines (no learning).")
    parser.add_argument("--preset", default="cpu", help="environment preset")
    parser.add_argument("--episodes", type=int, default=150, help="episodes per policy")
    parser.add_argument("--seed", type=int, default=0, help="seed of rooms and policies")
    args = parser.parse_args()
    print(json.dumps(baseline_returns(args.preset, args.episodes, args.seed)))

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

"""The scripted explorer (env.explorer): its blocked test, its opening scan and its coverage report."""

from __future__ import annotations

import numpy as np
import pytest

from env.config import preset
from env.explorer import FORWARD, LEFT, RIGHT, RandomWalkExplorer, explorer_stats, main


def walker(**kwargs) -> RandomWalkExplorer:
    return RandomWalkExplorer(np.random.default_rng(0), move_step=0.1, turn_step=15.0, **kwargs)


def test_the_episode_opens_with_one_full_turn() -> None:
    w = walker()
    actions = [w.act(np.zeros(2)) for _ in range(w.scan_steps)]
    assert w.scan_steps == 24  # 360 / 15 degrees
    assert len(set(actions)) == 1 and actions[0] in (LEFT, RIGHT)
    w.reset()
    assert len(w._queue) == 24  # every episode scans again


def test_sliding_along_a_wall_counts_as_blocked() -> None:
    """A forward step that advanced less than half a step (the body slides mm along a wall) turns it away."""
    w = walker(opening_scan=False)
    position = np.zeros(2)
    while w.act(position) != FORWARD:
        pass
    assert w.blocked(position + [0.008, 0.0])  # 8 mm: the old allclose test took this for a move
    assert not w.blocked(position + [0.06, 0.0])
    w._queue = [FORWARD] * 5
    assert w.act(position + [0.008, 0.0]) in (LEFT, RIGHT)
    assert len(w._queue) >= 7  # a turn of at least 8 steps, one taken


def test_a_turn_is_never_taken_for_a_blocked_step() -> None:
    w = walker(opening_scan=False)
    w._last, w._last_action = np.zeros(2), LEFT
    assert not w.blocked(np.zeros(2))


def test_explorer_for_room_uses_the_rooms_steps() -> None:
    cfg = preset("cpu10_small")
    w = RandomWalkExplorer.for_room(np.random.default_rng(0), cfg)
    assert w.move_step == cfg.agent.move_step and w.scan_steps == 24


def test_bad_steps_are_refused() -> None:
    with pytest.raises(ValueError, match="move_step"):
        RandomWalkExplorer(np.random.default_rng(0), move_step=0.0)


def test_stats_report_coverage(capsys) -> None:
    stats = explorer_stats("cpu10_small", episodes=3, seed=0)
    assert 0 <= stats["stuck_forward_share"] <= 1 and 0 <= stats["objects_seen"] <= 1
    assert stats["objects_seen"] + stats["objects_never_visible"] <= 1
    main(["stats", "--episodes", "1", "--json"])
    assert '"objects_seen"' in capsys.readouterr().out

"""The paper's action set (Appendix, Table "Environment action set"): 26 discrete actions.

9 body movement and look actions, 9 the same with GRAB held, and 8 manipulations of
a held object.  The paper's table lists "GRAB + MOVE_BACKWARD" twice; the second is
read as GRAB + MOVE_LEFT, mirroring the first column.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ActionSpec:
    """What one discrete action does in one step (unit steps; sizes in ``AgentConfig``)."""

    name: str
    grab: bool = False
    forward: int = 0  # +1 forward, -1 backward
    right: int = 0  # +1 right, -1 left
    turn: int = 0  # +1 look right, -1 look left
    tilt: int = 0  # +1 look up, -1 look down
    spin: tuple[int, int] = (0, 0)  # (axis 0 yaw / 1 pitch / 2 roll, sign)
    push: int = 0  # +1 push away, -1 pull close


_MOVES = [
    ("NOOP", {}),
    ("MOVE_FORWARD", {"forward": 1}),
    ("MOVE_BACKWARD", {"forward": -1}),
    ("MOVE_RIGHT", {"right": 1}),
    ("MOVE_LEFT", {"right": -1}),
    ("LOOK_RIGHT", {"turn": 1}),
    ("LOOK_LEFT", {"turn": -1}),
    ("LOOK_UP", {"tilt": 1}),
    ("LOOK_DOWN", {"tilt": -1}),
]
_MANIPULATIONS = [
    ("SPIN_OBJECT_RIGHT", {"spin": (0, -1)}),
    ("SPIN_OBJECT_LEFT", {"spin": (0, 1)}),
    ("SPIN_OBJECT_UP", {"spin": (1, -1)}),
    ("SPIN_OBJECT_DOWN", {"spin": (1, 1)}),
    ("SPIN_OBJECT_FORWARD", {"spin": (2, 1)}),
    ("SPIN_OBJECT_BACKWARD", {"spin": (2, -1)}),
    ("PUSH_OBJECT_AWAY", {"push": 1}),
    ("PULL_OBJECT_CLOSE", {"push": -1}),
]

ACTION_SPECS: list[ActionSpec] = (
    [ActionSpec(name, **kw) for name, kw in _MOVES]
    + [ActionSpec("GRAB" if name == "NOOP" else f"GRAB+{name}", grab=True, **kw) for name, kw in _MOVES]
    + [ActionSpec(f"GRAB+{name}", grab=True, **kw) for name, kw in _MANIPULATIONS]
)
#: Action names in index order.
ACTIONS: list[str] = [a.name for a in ACTION_SPECS]
NUM_ACTIONS = len(ACTIONS)


def action_spec(index: int) -> ActionSpec:
    """The spec of an action index; anything but an int in 0..25 raises a ``ValueError``."""
    is_int = isinstance(index, int | np.integer) and not isinstance(index, bool | np.bool_)
    if isinstance(index, np.ndarray) and index.shape == () and np.issubdtype(index.dtype, np.integer):
        index, is_int = int(index), True  # a 0-d integer array, as gymnasium's spaces sample
    if not is_int or not 0 <= int(index) < NUM_ACTIONS:
        raise ValueError(f"action must be an integer in 0..{NUM_ACTIONS - 1}, got {index!r}")
    return ACTION_SPECS[int(index)]

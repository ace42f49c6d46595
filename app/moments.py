"""Moments you can link to (issue 32, item 3): an episode step named by what a URL can hold.

An episode of a session is a function of the agent, the room's seed (and the question level it was drawn for, where
the session named one), the seed of the policy's action sampler and the actions a person took in place of the
policy's draws; the probe and the question say what was asked at the step.  :class:`Moment` holds those and writes
them as the page's query string (``/?agent=...&seed=...&policy_seed=...&actions=...&q=...&step=...``), with no
session token in it: opening it makes a new session that replays the episode to the step
(:meth:`app.sessions.Session.start` with a :class:`Replay`).

The policy draws an action at every frame whoever drives (:class:`agents.act.AgentStepper`), so a person's action
replaces one draw and changes nothing in the sampler's sequence: the actions are encoded per step as "the policy's
draw" or the person's action, run-length encoded (:func:`encode_actions`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from urllib.parse import urlencode

from app.questions import TypedQuestion
from env.actions import ACTIONS

POLICY = "-"
"""The code of a step whose action was the policy's own draw."""
ACTION_CODES = "abcdefghijklmnopqrstuvwxyz"
"""The code of each action of :data:`env.actions.ACTIONS`, by index."""
assert len(ACTION_CODES) >= len(ACTIONS), "one letter per room action"
MAX_ACTIONS_CHARS = 4000
"""Longest encoded actions accepted (a URL stays well under browsers' limits)."""
_RUN = re.compile(r"(\d*)(.)")


def encode_actions(actions: Sequence[int | None]) -> str:
    """The steps' actions as a short string: per step ``-`` (the policy's draw) or the letter of a person's action
    (``a`` NOOP, ``b`` MOVE_FORWARD, ... in :data:`env.actions.ACTIONS` order), a run of n > 1 equal codes written
    ``n`` then the code; the trailing policy steps are left out (a shorter string means the policy's draws)."""
    codes = [POLICY if a is None else ACTION_CODES[a] for a in actions]
    while codes and codes[-1] == POLICY:
        codes.pop()
    out, i = [], 0
    while i < len(codes):
        j = i
        while j < len(codes) and codes[j] == codes[i]:
            j += 1
        out.append(f"{j - i if j - i > 1 else ''}{codes[i]}")
        i = j
    return "".join(out)


def decode_actions(text: str, steps: int | None = None) -> list[int | None]:
    """The per-step actions of :func:`encode_actions`'s string (None: the policy's draw), padded with the policy's
    draws to ``steps`` when given; ``ValueError`` saying what is wrong."""
    if len(text) > MAX_ACTIONS_CHARS:
        raise ValueError(f"actions must be at most {MAX_ACTIONS_CHARS} characters, got {len(text)}")
    valid = POLICY + ACTION_CODES[: len(ACTIONS)]
    out: list[int | None] = []
    for pos, m in enumerate(_RUN.finditer(text)):
        count, code = m.group(1), m.group(2)
        if code not in valid:
            raise ValueError(
                f"actions: {code!r} (run {pos + 1}) is no action code; use '-' for the policy's draw or a letter "
                f"a-{ACTION_CODES[len(ACTIONS) - 1]} for an action of GET /api/vocabulary's 'actions', in order"
            )
        n = int(count) if count else 1
        if n < 1 or len(out) + n > 100_000:
            raise ValueError(f"actions: run {pos + 1} repeats {n} times; runs must be 1..100000 steps long")
        out.extend([None if code == POLICY else ACTION_CODES.index(code)] * n)
    if steps is not None:
        if len(out) > steps:
            raise ValueError(f"actions encode {len(out)} steps, more than the moment's step {steps}")
        out.extend([None] * (steps - len(out)))
    return out


@dataclass(frozen=True)
class Replay:
    """What a new session replays before its first frame is shown: the actions of steps 1..``step`` (None: the
    policy's draw) and the question to follow from step 0 (its timeline then covers every replayed step)."""

    step: int
    actions: tuple[int | None, ...]
    question: TypedQuestion | None = None
    """The question, checked (:func:`app.questions.check_question`), or None."""

    def __post_init__(self) -> None:
        if self.step < 0 or len(self.actions) != self.step:
            raise ValueError(f"a replay to step {self.step} needs {self.step} actions, got {len(self.actions)}")


@dataclass(frozen=True)
class Moment:
    """One step of one episode as a link holds it (no token: anyone who can open the page can open it)."""

    agent: str
    probe: str
    seed: int
    policy_seed: int
    level: str | None
    """The question level the session drew its rooms for; None where it drew one at random (the seed decides)."""
    actions: str
    """:func:`encode_actions` of steps 1..``step``."""
    step: int
    question: str | None

    def query(self) -> dict[str, str]:
        """The page's query parameters, in a fixed order (the level and actions only where there are some)."""
        q: dict[str, str] = {"agent": self.agent, "probe": self.probe, "seed": str(self.seed)}
        q["policy_seed"] = str(self.policy_seed)
        if self.level is not None:
            q["level"] = self.level
        if self.actions:
            q["actions"] = self.actions
        if self.question:
            q["q"] = self.question
        q["step"] = str(self.step)
        return q

    def url(self) -> str:
        """The page's path and query string that reopen this moment (relative to the server's root)."""
        return "/?" + urlencode(self.query())

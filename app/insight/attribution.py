"""Which steps an answer rests on: the probe's answer at step t with one earlier frame blanked at a time.

Occlusion, exactly: the agent's network is re-run over the kept steps up to t (their frames rendered again from a
copy of the room as each step left it, :mod:`app.insight.room_copy`; the actions and rewards as they were), once
as it ran and once per earlier step s with frame s replaced by a blank, a uniform frame at the network's pixel
mean (zero once standardised: no input).  The change in the probability of the top answer at step t is frame s's
attribution; negative where the answer rests on it.  Only the core is re-run per blanked step (the frames'
embeddings are computed once, the blank's once), so it costs one encoder pass over the frames and a small LSTM
over ``steps x steps`` inputs, at most :data:`MAX_WINDOW` steps back.

The clean re-run must give the state the session had at t: ``rerun_error`` (the largest difference of ``h`` and
``c``) says it did, so the frames rendered again are the frames the agent saw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from agents.nets import CoreState
from app.agent import InspectedAgent, ProbeKind
from app.insight.room_copy import ego_frame, rebuild
from app.sessions.history import KeptStep
from env.room_env import RoomEnv

MAX_WINDOW = 100
"""The most steps before t (t included) whose frames are blanked one at a time."""


@dataclass(frozen=True)
class Attribution:
    """The probe's answers at step t as it ran and with each earlier frame blanked."""

    step: int
    steps: tuple[int, ...]
    """The steps blanked, one at a time, oldest first (``t`` last)."""
    probabilities: np.ndarray
    """``[1 + len(steps), answers]``: row 0 as the agent ran, row 1 + j with ``steps[j]``'s frame blanked."""
    rerun_error: float
    """The largest difference between the clean re-run's state at t and the state the session kept."""
    first_kept: int
    """The oldest step kept (earlier ones cannot be re-run)."""


def blank_frame(agent: InspectedAgent) -> np.ndarray:
    """A uniform frame at the network's pixel mean ``(H, W, 3)`` uint8: what the encoder reads as no input."""
    cfg = agent.env_config
    value = int(round(float(agent.model.cfg.pixel_mean) * 255))
    return np.full((cfg.height, cfg.width, 3), value, np.uint8)


def window(kept: Sequence[KeptStep], step: int, size: int = MAX_WINDOW) -> tuple[list[KeptStep], CoreState | None]:
    """The kept steps to re-run for step ``step`` (at most ``size``, ending at it) and the state before the first
    (None: the episode's start, a zero state)."""
    by_step = {k.snapshot.step: k for k in kept}
    first = max(step - size + 1, 0)
    while first not in by_step or (first > 0 and first - 1 not in by_step):
        first += 1  # the state before the window must be kept too (or the window starts the episode)
        if first > step:
            raise ValueError(f"step {step} and the one before it are not kept")
    before = None if first == 0 else by_step[first - 1].snapshot.state
    return [by_step[s] for s in range(first, step + 1)], before


def kept_frames(room: RoomEnv, steps: Sequence[KeptStep]) -> np.ndarray:
    """The egocentric frames of kept steps ``[T, H, W, 3]``, rendered again from a copy of the room at each."""
    frames = []
    for k in steps:
        rebuild(room, k.snapshot)
        frames.append(ego_frame(room))
    return np.stack(frames)


def rerun_blanked(
    agent: InspectedAgent,
    frames: np.ndarray,
    steps: Sequence[KeptStep],
    before: CoreState | None,
    blanked: np.ndarray,
) -> CoreState:
    """The agent's state after the last of ``steps`` when it consumed ``frames`` ``[T, H, W, 3]`` with the frames of
    ``blanked`` ``[B, T]`` (bool) replaced by :func:`blank_frame`, one run per row: ``[layers, B, hidden]`` each.

    The actions and rewards are the kept steps' own; the run starts from ``before`` (None: the episode's start)."""
    model = agent.model
    n, batch = len(steps), len(blanked)
    emb = model.encode(torch.from_numpy(frames)[:, None])  # [T, 1, E]
    blank = model.encode(torch.from_numpy(blank_frame(agent))[None, None])[0, 0]  # [E]
    mask = torch.from_numpy(np.asarray(blanked, bool)).t()[..., None]  # [T, B, 1]
    columns = torch.where(mask, blank, emb.expand(n, batch, -1))  # [T, B, E]
    prev_action = torch.tensor([0 if k.action is None else k.action for k in steps])[:, None].expand(n, batch)
    prev_reward = torch.tensor([k.snapshot.reward for k in steps], dtype=torch.float32)[:, None].expand(n, batch)
    notdone = torch.tensor([k.snapshot.step > 0 for k in steps])[:, None].expand(n, batch)
    if before is None:
        start = model.initial_state(batch)
    else:
        start = CoreState(before.h.expand(-1, batch, -1).contiguous(), before.c.expand(-1, batch, -1).contiguous())
    return model.core(model.core_inputs(columns, prev_action, prev_reward, notdone), notdone, start).final_state


def attribute(
    agent: InspectedAgent,
    room: RoomEnv,
    kept: Sequence[KeptStep],
    step: int,
    question_ids: np.ndarray,
    probe: ProbeKind,
    size: int = MAX_WINDOW,
) -> Attribution:
    """Blank each frame of the window ending at ``step`` in turn (on the thread owning ``room``)."""
    steps, before = window(kept, step, size)
    frames = kept_frames(room, steps)
    n = len(steps)
    blanked = np.concatenate([np.zeros((1, n), bool), np.eye(n, dtype=bool)])  # row 0 as it ran, 1 + j: j blanked
    final = rerun_blanked(agent, frames, steps, before, blanked)  # [layers, n + 1, hidden]
    kept_state = steps[-1].snapshot.state
    error = max(float((final.h[:, :1] - kept_state.h).abs().max()), float((final.c[:, :1] - kept_state.c).abs().max()))
    probs = agent.answer_probabilities_of_states(final, question_ids, probe).numpy()
    first_kept = min(k.snapshot.step for k in kept)
    return Attribution(step, tuple(k.snapshot.step for k in steps), probs, error, first_kept)


def describe(att: Attribution, answers: Sequence[str], truth: str | None) -> dict[str, object]:
    """The reply of ``GET .../attribution``: the top answer and, per blanked step, the change in its probability
    (and in the right answer's, where the question has one)."""
    clean = att.probabilities[0]
    top = int(clean.argmax())
    right = answers.index(truth) if truth is not None and truth in answers else None
    per_step = []
    for j, s in enumerate(att.steps):
        row = att.probabilities[1 + j]
        per_step.append(
            {
                "step": s,
                "delta": round(float(row[top] - clean[top]), 6),
                "delta_truth": None if right is None else round(float(row[right] - clean[right]), 6),
                "top_answer": answers[int(row.argmax())],
            }
        )
    return {
        "step": att.step,
        "method": "occlusion",
        "blank": "a uniform frame at the network's pixel mean",
        "top_answer": answers[top],
        "p_top": round(float(clean[top]), 6),
        "ground_truth": truth,
        "p_truth": None if right is None else round(float(clean[right]), 6),
        "steps": per_step,
        "window": [att.steps[0], att.steps[-1]],
        "first_kept": att.first_kept,
        "rerun_error": att.rerun_error,
    }

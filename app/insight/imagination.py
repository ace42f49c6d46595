"""What a SimCore agent imagines: its generative model's frames for the next k steps, beside the true ones.

From the agent's belief state after step t (its core state ``(h, c)``), the simulation network is unrolled open
loop on k actions and ConvDRAW draws each predicted frame from its prior (Gregor et al. 2019; paper, Section 4):
the model's frames ``x_{t+1} .. x_{t+k}``.  The true frames come from a copy of the room as step t left it
(:mod:`app.insight.room_copy`) taking the same actions.  The error is SimCore's own ``err``: the squared error per
pixel and colour value at the modelled resolution (the frame average-pooled by ``target_downsample``).

How much the state knows: the same prediction from the agent's state in *another* room (after as many steps of
its own policy there, at most :data:`OTHER_ROOM_STEPS`), scored against this room's true frames; the gap between
the two errors is what this room's state is worth to the prediction (``lab.diagnostics.prediction`` measures the
same over many episodes).  A copy of the current frame (nothing moves) is the naive baseline.

The picture is Dreamer's open-loop rows: truth, model, error (per pixel, the mean absolute error over colours).
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import torch
from matplotlib import colormaps
from PIL import Image, ImageDraw

from agents.act import AgentStepper
from agents.nets import ActionSampler, CoreState, frames_to_float
from agents.predictive.simcore import downsample_frames
from app.agent import InspectedAgent
from app.insight.room_copy import RoomWorker, ego_frame, rebuild
from app.sessions.snapshot import Snapshot
from env.actions import ACTIONS
from env.room_env import RoomEnv

MAX_STEPS = 32
"""The most steps ahead the view imagines (each is a render of the copy and a ConvDRAW draw)."""
MAX_SAMPLES = 8
"""The most prior draws the error is averaged over."""
OTHER_ROOM_STEPS = 100
"""The most steps the agent acts in the other room before its state is taken."""
OTHER_ROOMS_KEPT = 16
"""Other rooms whose per-step states are kept (about 4 kB a step each)."""
_OTHER_ROOMS: dict[tuple[int, int], list[CoreState]] = {}  # (model, seed) -> state after each step; worker thread only
DEFAULT_ACTION = "LOOK_LEFT"
"""The default action sequence turns on the spot: what the agent expects behind it."""
TILE_SCALE = 3
"""Upscaling of the modelled frames in the picture (nearest neighbour)."""
ERROR_SCALE = 0.5
"""The absolute error (mean over colours, pixels in [0, 1]) at the top of the error row's colour map: one fixed
scale, so pictures of different steps and rooms compare."""


def full_turn(turn_step_degrees: float) -> int:
    """The steps of one full turn on the spot, the default k (24 at 15 degrees a step), at most :data:`MAX_STEPS`."""
    return min(MAX_STEPS, max(1, round(360.0 / turn_step_degrees)))


@dataclass(frozen=True)
class Imagination:
    """One open-loop imagination of k steps from one step's state."""

    step: int
    """The step whose state the imagination starts from."""
    actions: tuple[int, ...]
    """The k actions taken (indices of :data:`env.actions.ACTIONS`)."""
    truth: np.ndarray
    """The copy's true frames at the modelled resolution ``[k, 3, h, w]`` in [0, 1]."""
    model: np.ndarray
    """The model's frames from the agent's state, one per draw ``[samples, k, 3, h, w]`` in [0, 1]."""
    other: np.ndarray
    """The model's frames from the other room's state ``[samples, k, 3, h, w]``."""
    current: np.ndarray
    """The frame at the start step, at the modelled resolution ``[3, h, w]``."""
    other_seed: int
    other_steps: int
    trained_overshoot: int
    """The longest offset the simulation network was trained on (SimulationConfig.overshoot)."""

    def errors(self) -> dict[str, list[float]]:
        """Per step ahead: SimCore's ``err`` (squared error per pixel and colour value, mean over draws) of the
        agent's own state, of the other room's state and of copying the current frame."""
        own = ((self.model - self.truth[None]) ** 2).mean(axis=(0, 2, 3, 4))
        other = ((self.other - self.truth[None]) ** 2).mean(axis=(0, 2, 3, 4))
        copy = ((self.current[None] - self.truth) ** 2).mean(axis=(1, 2, 3))
        return {"own_state": own.tolist(), "other_room_state": other.tolist(), "copy_current_frame": copy.tolist()}

    def describe(self) -> dict[str, object]:
        errs = self.errors()
        mean = {k: float(np.mean(v)) for k, v in errs.items()}
        return {
            "step": self.step,
            "k": len(self.actions),
            "actions": [ACTIONS[a] for a in self.actions],
            "samples": int(self.model.shape[0]),
            "resolution": [int(self.truth.shape[3]), int(self.truth.shape[2])],
            "errors": [
                {"ahead": i + 1, **{name: round(errs[name][i], 6) for name in errs}} for i in range(len(self.actions))
            ],
            "mean": {k: round(v, 6) for k, v in mean.items()},
            "state_gain": round(mean["other_room_state"] - mean["own_state"], 6),
            "other_room": {"seed": self.other_seed, "steps": self.other_steps},
            "trained_overshoot": self.trained_overshoot,
        }


def parse_actions(text: str | None, k: int | None, turn_step_degrees: float) -> list[int]:
    """The action sequence of the query: comma-separated names (``actions=``), else ``k`` turns on the spot
    (default: one full turn); ``ValueError`` saying what to fix."""
    if text is None or not text.strip():
        steps = full_turn(turn_step_degrees) if k is None else k
        names = [DEFAULT_ACTION] * steps
    else:
        names = [n.strip() for n in text.split(",")]
        unknown = sorted({n for n in names if n not in ACTIONS})
        if unknown:
            shown = ", ".join(repr(n[:30]) for n in unknown[:3])
            raise ValueError(
                f"unknown actions {shown}; use names of GET /api/vocabulary's actions: {', '.join(ACTIONS)}"
            )
        if k is not None and k != len(names):
            raise ValueError(
                f"k={k} but {len(names)} actions were given: give as many actions as steps, or leave k out"
            )
    if not 1 <= len(names) <= MAX_STEPS:
        raise ValueError(f"imagine 1 to {MAX_STEPS} steps ahead, not {len(names)}")
    return [ACTIONS.index(n) for n in names]


def no_model(agent: InspectedAgent) -> str:
    """What the views say for an agent without a generative model (the route's 409, the viser panel's note)."""
    return (
        f"agent {agent.name!r} ({agent.kind}) has no generative model to imagine with: only SimCore agents predict "
        "frames (GET /api/agents says `imagination` for each)"
    )


def imagine_on(
    worker: RoomWorker,
    agent: InspectedAgent,
    snap: Snapshot,
    actions: list[int],
    samples: int = 1,
    seed: int = 0,
    other_seed: int | None = None,
) -> Imagination:
    """:func:`imagine` on ``worker``'s thread with its copy of the agent's room (the route's and the viser panel's
    way in); ``concurrent.futures.TimeoutError`` if it takes longer than the worker waits."""
    return worker.run(agent.env_config, lambda room: imagine(agent, room, snap, actions, samples, seed, other_seed))


def imagine(
    agent: InspectedAgent,
    room: RoomEnv,
    snap: Snapshot,
    actions: list[int],
    samples: int = 1,
    seed: int = 0,
    other_seed: int | None = None,
) -> Imagination:
    """Imagine ``actions`` from ``snap``'s state (on the thread owning ``room``, a room of the agent's config)."""
    head = agent.generative
    if head is None:
        raise ValueError(no_model(agent))
    factor = head.simcore.cfg.target_downsample
    rebuild(room, snap)
    frames = [ego_frame(room)] + [room.step(a)[0]["rgb"] for a in actions]  # the start frame, then k true ones
    modelled = downsample_frames(frames_to_float(torch.from_numpy(np.stack(frames))), factor).numpy()
    other_seed = (snap.seed + 1) % (2**31 - 1) if other_seed is None else other_seed
    other_state, other_steps = _state_in_room(agent, room, other_seed, min(snap.step, OTHER_ROOM_STEPS))
    return Imagination(
        step=snap.step,
        actions=tuple(actions),
        truth=modelled[1:],
        model=_draw(agent, snap.state, actions, samples, seed),
        other=_draw(agent, other_state, actions, samples, seed),
        current=modelled[0],
        other_seed=other_seed,
        other_steps=other_steps,
        trained_overshoot=head.simulation.cfg.overshoot,
    )


def _draw(agent: InspectedAgent, state: CoreState, actions: list[int], samples: int, seed: int) -> np.ndarray:
    """``samples`` prior draws of the k frames from ``state`` ``[samples, k, 3, h, w]`` (reproducible by ``seed``)."""
    head = agent.generative
    assert head is not None
    acts = torch.tensor(actions, dtype=torch.long)[:, None]  # [k, 1]
    sims = head.simulation.simulate((state.h, state.c), acts)[:, 0]  # [k, hidden]: s^1 .. s^k
    with torch.random.fork_rng():  # ConvDRAW draws from torch's global stream: seed it, leave the caller's alone
        torch.manual_seed(seed)
        return torch.stack([head.simcore.draw.sample(sims) for _ in range(samples)]).numpy()


def _state_in_room(agent: InspectedAgent, room: RoomEnv, seed: int, steps: int) -> tuple[CoreState, int]:
    """The agent's state after ``steps`` steps of its own policy in the room of ``seed`` (a fresh episode; fewer
    where the episode ends first), and how many it took."""
    key = (id(agent.model), seed)
    states = _OTHER_ROOMS.get(key)
    if states is None:  # one episode per other room, its state at every step kept: a later ask is a look-up
        sampler = ActionSampler(generator=torch.Generator().manual_seed(seed))
        loop = AgentStepper(agent.model, [room], sampler, on_end="stop")
        loop.reset([seed])
        loop.act()
        assert loop.out is not None
        states = [loop.out.state]
        while len(states) <= OTHER_ROOM_STEPS and loop.running:
            loop.step()
            states.append(loop.out.state)
        if len(_OTHER_ROOMS) >= OTHER_ROOMS_KEPT:
            _OTHER_ROOMS.pop(next(iter(_OTHER_ROOMS)))
        _OTHER_ROOMS[key] = states
    done = min(steps, len(states) - 1)
    return states[done], done


def picture(im: Imagination) -> bytes:
    """The rows truth, model (the first draw) and error of each step ahead, labelled, as PNG."""
    truth, model = im.truth, im.model[0]
    k, _, h, w = truth.shape
    error = np.abs(model - truth).mean(axis=1)  # [k, h, w]
    heat = colormaps["magma"](np.clip(error / ERROR_SCALE, 0, 1))[..., :3]  # [k, h, w, 3]
    rows = [truth.transpose(0, 2, 3, 1), model.transpose(0, 2, 3, 1), heat]
    s, gap, left, top = TILE_SCALE, 2, 52, 14
    tile_w, tile_h = w * s, h * s
    canvas = Image.new("RGB", (left + k * (tile_w + gap), top + 3 * (tile_h + gap)), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    for r, (label, row) in enumerate(zip(("truth", "model", "error"), rows, strict=True)):
        y = top + r * (tile_h + gap)
        draw.text((4, y + tile_h // 2 - 5), label, fill=(40, 40, 40))
        for i in range(k):
            tile = Image.fromarray((np.clip(row[i], 0, 1) * 255).astype(np.uint8)).resize(
                (tile_w, tile_h), Image.NEAREST
            )
            canvas.paste(tile, (left + i * (tile_w + gap), y))
    for i in range(k):
        draw.text((left + i * (tile_w + gap) + 2, 1), f"+{i + 1}", fill=(40, 40, 40))
    buf = io.BytesIO()
    canvas.save(buf, format="PNG")
    return buf.getvalue()

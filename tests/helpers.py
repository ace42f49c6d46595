"""Shared test helpers: put the agent where a test needs it."""

from __future__ import annotations

import math

import numpy as np

from env.room_env import RoomEnv
from env.scene import ObjectSpec, Scene, footprint_radius


def obj(
    shape: str, color: str, xy: tuple[float, float], size: str = "medium", yaw: float = 0.0, env=None
) -> ObjectSpec:
    """An ObjectSpec with the right footprint radius for the env's room."""
    room = env.cfg.room if env is not None else None
    from env.config import RoomConfig

    r = footprint_radius(shape, size, room or RoomConfig())
    return ObjectSpec(shape, color, size, xy, yaw, r)


def set_scene(env: RoomEnv, objects: list[ObjectSpec], agent_xy=(1.0, 1.0), yaw: float = 0.0, seed: int = 0):
    """Reset ``env`` to exactly these objects and agent pose."""
    return env.reset(seed=seed, options={"scene": Scene(objects, agent_xy, yaw)})


def teleport(env: RoomEnv, xy, yaw: float, pitch: float | None = None) -> None:
    """Move the agent (and refresh MuJoCo) without a step."""
    p = env.physics
    p.position = np.asarray(xy, dtype=float)
    p.yaw = float(yaw)
    if pitch is not None:
        p.pitch = float(pitch)
    p.sync()


def face(env: RoomEnv, index: int, distance: float, from_angle: float = 180.0) -> None:
    """Stand ``distance`` metres from object ``index``'s centre, looking at it."""
    p = env.physics
    centre = p.object_centres()[index]
    a = math.radians(from_angle)
    xy = centre[:2] + distance * np.array([math.cos(a), math.sin(a)])
    yaw = math.degrees(math.atan2(centre[1] - xy[1], centre[0] - xy[0]))
    pitch = math.degrees(math.atan2(centre[2] - env.cfg.agent.eye_height, distance))
    teleport(env, xy, yaw, pitch)


def saved_run(
    folder,
    room,
    agent: str = "simcore",
    unroll_length: int | None = None,
    simcore_cost: float = 1.0,
    seen_steps: bool = True,
):
    """A training run of the ``cpu`` preset saved at its initial weights (seed 0) in ``room``: a checkpoint the
    measuring tools (``lab.diagnostics.prediction``, ``.gradients``) can read without a training run."""
    from dataclasses import replace

    import torch

    from agents.auxiliary import make_auxiliary_losses
    from agents.checkpoint import TrainingCounters, save_checkpoint
    from agents.config import preset
    from agents.nets import make_agent
    from agents.training.learner import make_optimizer

    cfg = preset("cpu", agent=agent, out_dir=str(folder))
    impala = cfg.impala if unroll_length is None else replace(cfg.impala, unroll_length=unroll_length)
    auxiliary = replace(cfg.auxiliary, simcore_cost=simcore_cost, qa_seen_steps=seen_steps)
    cfg = replace(cfg, impala=impala, auxiliary=auxiliary)
    torch.manual_seed(0)
    model = make_agent(agent, cfg.net, room.height, room.width)
    aux = make_auxiliary_losses(cfg, model)
    optimizer = make_optimizer(model, aux, cfg.impala)
    frames = cfg.impala.unroll_length * cfg.impala.batch_size
    save_checkpoint(folder, cfg, room.to_dict(), model, optimizer, aux, TrainingCounters(updates=1, frames=frames))
    return folder

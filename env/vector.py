"""Vectorised rooms for trainers: gymnasium's ``AsyncVectorEnv`` with shared-memory observations.

Each env lives in its own process with its own GL context (contexts cannot be shared
across processes), started with ``spawn`` so that no parent GL state is forked.
"""

from __future__ import annotations

import gymnasium as gym

from env.config import EnvConfig


def _maker(cfg: EnvConfig):
    def make() -> gym.Env:
        import env  # noqa: F401  (sets MUJOCO_GL in the child)
        from env.room_env import RoomEnv

        return RoomEnv(cfg)

    return make


def make_vector_env(cfg: EnvConfig, num_envs: int, asynchronous: bool = True) -> gym.vector.VectorEnv:
    """``num_envs`` rooms stepping in parallel processes (or in this process with ``asynchronous=False``)."""
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    fns = [_maker(cfg) for _ in range(num_envs)]
    if not asynchronous:
        return gym.vector.SyncVectorEnv(fns)
    return gym.vector.AsyncVectorEnv(fns, shared_memory=True, context="spawn")

"""The Ray backend of the actors: the process backend's unrolls, a killed actor replaced, resumes across backends."""

from __future__ import annotations

import os
import signal
from dataclasses import replace
from pathlib import Path

import pytest
import torch

pytest.importorskip("ray")

from agents.checkpoint import load_checkpoint  # noqa: E402
from agents.nets import LSTMAgent  # noqa: E402
from agents.rollout import Batch  # noqa: E402
from agents.training import train  # noqa: E402
from agents.training.actors import ActorError, ActorSetup, RolloutSpec  # noqa: E402
from agents.training.ray_actors import RayActorPool, init_ray  # noqa: E402
from env.config import preset as env_preset  # noqa: E402
from tests.agents.helpers import TINY_NET, B, T, metrics_lines, tiny_config  # noqa: E402
from tests.agents.training.test_train import make_pool  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def ray_instance():
    """One local Ray instance for the module (its start-up is most of a test's time); the pools reuse it."""
    import ray

    started = init_ray(num_cpus=2)
    yield
    if started:
        ray.shutdown()


def ray_pool(model: LSTMAgent, envs: int = 2) -> RayActorPool:
    """The Ray twin of ``test_train.make_pool``: one actor, ``envs`` rooms of 7-step episodes."""
    env_cfg = env_preset("cpu", episode_steps=7)
    spec = RolloutSpec(T, env_cfg.height, env_cfg.width, model.cfg.lstm_layers, model.cfg.lstm_size)
    setup = ActorSetup(env_cfg, questions=True, num_envs=envs, unroll_length=T, seed=(0,))
    return RayActorPool(model, spec, setup, num_actors=1, batch_timeout_seconds=60)


def test_ray_actors_send_the_process_actors_unrolls() -> None:
    """One actor loop, one unroll format: with the same weights and seeds both backends give the same unrolls."""
    torch.manual_seed(0)
    model = LSTMAgent(TINY_NET, 36, 48)
    with make_pool(model) as pool:
        expected = [pool.next_batch(2), pool.next_batch(2)]
    with ray_pool(model) as pool:
        got = [pool.next_batch(2), pool.next_batch(2)]
        episodes = pool.episode_stats()
    for a, b in zip(expected, got, strict=True):
        for name in Batch._fields:
            x, y = getattr(a, name), getattr(b, name)
            if name == "initial_state":
                assert torch.equal(x.h, y.h) and torch.equal(x.c, y.c)
            else:
                assert (x is None) == (y is None), name
                assert x is None or (x.dtype == y.dtype and torch.equal(x, y)), name
    assert len(episodes) >= 4 and {e.length for e in episodes} == {7}


def test_ray_actor_error_is_raised_by_the_learner() -> None:
    torch.manual_seed(0)
    model = LSTMAgent(TINY_NET, 72, 96)  # the paper's frame size in the cpu room: the actor's forward fails
    with ray_pool(model) as pool, pytest.raises(ActorError, match="actor 0 failed"):
        pool.next_batch(2)


class KillOneActor:
    """An actor pool that SIGKILLs its first Ray actor before the learner asks for its second batch."""

    def __init__(self, pool: RayActorPool) -> None:
        self.pool, self.batches = pool, 0

    def next_batch(self, batch_size: int) -> Batch:
        self.batches += 1
        if self.batches == 2:
            os.kill(self.pool.actor_pids()[0], signal.SIGKILL)
        return self.pool.next_batch(batch_size)

    def __getattr__(self, name: str):
        return getattr(self.pool, name)


def ray_config(out: Path, updates: int):
    cfg = tiny_config(out, updates=updates)
    return replace(cfg, actor=replace(cfg.actor, backend="ray"))


def test_a_killed_ray_actor_is_replaced_and_the_run_completes(tmp_path: Path, monkeypatch) -> None:
    pools: list[KillOneActor] = []

    def make_actor_pool(state):
        pools.append(KillOneActor(make(state)))
        return pools[-1]

    make = train.make_actor_pool
    monkeypatch.setattr(train, "make_actor_pool", make_actor_pool)
    updates = 6  # at most 2 unroll calls (2 updates) finished before the kill: the death is met before the end
    summary = train.run(ray_config(tmp_path, updates))
    assert summary["updates"] == updates and summary["frames"] == updates * T * B
    assert isinstance(pools[0].pool, RayActorPool) and pools[0].pool.replacements == 1


def test_a_run_resumes_across_backends(tmp_path: Path) -> None:
    """Started on processes, continued on Ray, finished on processes; the checkpoint loads for evaluation."""
    from agents.loading import load_agent

    process = tiny_config(tmp_path, updates=2)
    assert train.run(process)["updates"] == 2
    summary = train.run(ray_config(tmp_path, updates=4), resume=True)
    assert summary["updates"] == 4 and summary["resumed_from"] is not None
    assert load_checkpoint(tmp_path).config.actor.backend == "ray"
    summary = train.run(tiny_config(tmp_path, updates=5), resume=True)
    assert summary["updates"] == 5 and summary["frames"] == 5 * T * B
    assert load_checkpoint(tmp_path).config.actor.backend == "process"
    assert [line["updates"] for line in metrics_lines(tmp_path)] == [1, 2, 3, 4, 5]
    assert load_agent(str(tmp_path)).model.cfg == process.net

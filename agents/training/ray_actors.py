"""IMPALA actors as Ray actors (Espeholt et al. 2018; paper, Appendix A): the actors of a run on many machines.

:class:`RayActorPool` is an :class:`~agents.training.actors.ActorPool` like
:class:`~agents.training.actors.ProcessActorPool`, with the same :class:`~agents.training.actors.ActorLoop`
stepping each actor's rooms and the same unroll layout (:class:`~agents.training.actors.RolloutSpec`): each
:class:`RolloutWorker` fills its own ``[envs_per_actor, *shape]`` slots and returns them as numpy arrays
(Ray moves numpy through its object store without pickling; torch tensors cost more, ../shared/REFERENCE.md).
The learner stays in the driver.  After each update the driver puts the weights in the object store once
(numpy, CPU) and every later unroll call carries a reference to them with a version number; a worker loads
them only when the version changed, so it acts with the weights of the last update before its unroll began.
Each worker has ``IN_FLIGHT`` unroll calls queued, so it starts its next unroll while the driver learns.

Faults: a worker that dies (its process killed, its machine lost) is replaced by a fresh one with the same
actor id and rooms seeded anew (the seed gains the replacement's number), and the run goes on; an exception
raised by a worker's code is an :class:`~agents.training.actors.ActorError` of the learner, as with processes.
A worker that dies ``MAX_DEATHS_WITHOUT_UNROLL`` times in a row before delivering an unroll ends the run.

Where it runs: ``address=None`` starts a Ray instance on this machine sized to it (its CPU count), with
token auth off; otherwise the driver joins the cluster at ``address`` (``"auto"`` for the cluster this
machine belongs to, or ``host:port`` of the head started by ``ray start --head``); every machine of the
cluster needs this project installed.  If Ray is already initialised in the driver (a test, a notebook)
the pool uses it and leaves it running.  Each worker asks for one CPU, or ``CPUs / num_actors`` when the
cluster has fewer CPUs than actors (they then share cores, as the process backend's actors would).
"""

from __future__ import annotations

import copy
import logging
import os
import time
import warnings
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.nets import LSTMAgent
from agents.rollout import Batch
from agents.training.actors import (
    ActorError,
    ActorLoop,
    ActorSetup,
    EpisodeStats,
    RolloutSpec,
    allocate_buffers,
    batch_from_slots,
)

IN_FLIGHT = 2  # unroll calls queued per worker: one running, one to start as soon as it returns
MAX_DEATHS_WITHOUT_UNROLL = 3  # a worker that dies this often in a row before any unroll is not replaced again
_POLL_SECONDS = 0.2
LOCAL_RAY_ENV = {"RAY_AUTH_MODE": "disabled", "RAY_USAGE_STATS_ENABLED": "0"}
"""Environment of a local Ray instance: Ray 2.60 turns token auth on by default and writes a token file."""
PROJECT_ROOT = str(Path(__file__).resolve().parents[2])


def init_ray(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Start (``address`` None: a local instance of ``num_cpus``, default the machine's) or join Ray; False if it
    was running already (the caller then must not shut it down)."""
    import ray

    if ray.is_initialized():
        return False
    quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address is not None:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        ray.init(address=address, **quiet)
        return True
    saved = {name: os.environ.get(name) for name in (*LOCAL_RAY_ENV, "PYTHONPATH")}
    os.environ.update({k: v for k, v in LOCAL_RAY_ENV.items() if saved[k] is None})
    # The workers import the project: this checkout, whether or not it is installed (Ray starts them from
    # the environment the local instance inherits now; a sys.path edit of the driver never reaches them).
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (PROJECT_ROOT, saved["PYTHONPATH"]) if p)
    try:
        # address="local": a new instance even where another one runs on this machine (a bare init would join it).
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False, **quiet)
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    return True


def numpy_weights(state_dict: Mapping[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """A state dict as CPU numpy arrays (what goes through the object store)."""
    return {name: tensor.detach().cpu().numpy() for name, tensor in state_dict.items()}


class _EpisodeList(list):
    """The ``stats`` of an :class:`ActorLoop` in a worker: its episodes, returned with each unroll."""

    def put(self, message: tuple[str, EpisodeStats]) -> None:
        self.append(message[1])


class _NeverStop:
    """A worker's unroll is never cut short: the driver stops a worker by killing it."""

    @staticmethod
    def is_set() -> bool:
        return False


class RolloutWorker:
    """A Ray actor: one :class:`ActorLoop` over ``setup.num_envs`` rooms (the body of a ``ray.remote`` class)."""

    def __init__(self, actor_id: int, setup: ActorSetup, spec: RolloutSpec, model: LSTMAgent) -> None:
        torch.set_num_threads(1)
        self.model, self.version = model.eval(), 0
        self.episodes = _EpisodeList()
        self.loop = ActorLoop(actor_id, setup, self.model, self.episodes)
        self.buffers = allocate_buffers(spec, setup.num_envs, shared=False)
        self.slots = torch.arange(setup.num_envs)
        self.unroll_length = setup.unroll_length

    def unroll(self, version: int, weights: list[Any]) -> tuple[dict[str, np.ndarray], list[EpisodeStats]]:
        """One unroll of every room with the weights of ``version`` (``weights``: ``[ObjectRef]``, fetched only
        when the version is new); the slots ``[num_envs, *shape]`` as numpy and the episodes finished since."""
        import ray

        if version != self.version:
            with warnings.catch_warnings():  # the object store's arrays are read-only; load_state_dict copies them
                warnings.simplefilter("ignore", UserWarning)
                state = {name: torch.from_numpy(array) for name, array in ray.get(weights[0]).items()}
            self.model.load_state_dict(state)
            self.version = version
        self.loop.unroll(self.buffers, self.slots, self.unroll_length, _NeverStop())
        episodes = list(self.episodes)
        self.episodes.clear()
        return {name: buf.numpy() for name, buf in self.buffers.items()}, episodes

    def pid(self) -> int:
        """The worker's process id (for the fault tests)."""
        return os.getpid()


class RayActorPool:
    """Ray actors anywhere in a cluster, sending unrolls to the learner in the driver (see the module docstring)."""

    def __init__(
        self,
        model: LSTMAgent,
        spec: RolloutSpec,
        setup: ActorSetup,
        num_actors: int,
        address: str | None = None,
        batch_timeout_seconds: float = 300.0,
    ) -> None:
        if setup.unroll_length != spec.unroll_length:
            raise ValueError(f"unroll lengths differ: setup {setup.unroll_length}, spec {spec.unroll_length}")
        self.spec, self.setup, self.num_actors, self.address = spec, setup, num_actors, address
        self.batch_timeout_seconds = batch_timeout_seconds
        self.model = copy.deepcopy(model).cpu()
        self.replacements = 0
        """Workers replaced after dying, over the pool's life."""
        self._owns_ray = False
        self._workers: dict[int, Any] = {}  # actor id -> its current worker
        self._incarnation = [0] * num_actors  # how many workers of each actor id died before the current one
        self._deaths_without_unroll = [0] * num_actors
        self._pending: dict[Any, tuple[int, int]] = {}  # unroll ObjectRef -> (actor id, incarnation)
        self._ready: list[dict[str, np.ndarray]] = []  # unrolls received, one env's slots each, not yet batched
        self._episodes: list[EpisodeStats] = []
        self._weights: tuple[int, list[Any]] = (0, [])
        self._worker_class: Any = None
        self._closed = False

    def start(self) -> None:
        """Start (or join) Ray, check the cluster can hold the actors, and start them with unrolls queued."""
        import ray

        if self._worker_class is not None:
            raise RuntimeError("RayActorPool.start() called twice")
        self._owns_ray = init_ray(self.address)
        cpus = float(ray.cluster_resources().get("CPU", 0.0))
        if cpus <= 0:
            raise ActorError(f"the Ray cluster at {self.address or 'this machine'} has no CPUs for actors")
        cpus_per_actor = min(1.0, cpus / self.num_actors)
        self._worker_class = ray.remote(num_cpus=cpus_per_actor, max_restarts=0)(RolloutWorker)
        self.update_weights(self.model.state_dict())
        for actor_id in range(self.num_actors):
            self._start_worker(actor_id)

    def _start_worker(self, actor_id: int) -> None:
        incarnation = self._incarnation[actor_id]
        # The first worker of an actor id steps the rooms a process actor of that id would; a replacement new ones.
        setup = self.setup if incarnation == 0 else replace(self.setup, seed=(*self.setup.seed, incarnation))
        self._workers[actor_id] = self._worker_class.remote(actor_id, setup, self.spec, self.model)
        for _ in range(IN_FLIGHT):
            self._submit(actor_id)

    def _submit(self, actor_id: int) -> None:
        version, weights = self._weights
        ref = self._workers[actor_id].unroll.remote(version, weights)
        self._pending[ref] = (actor_id, self._incarnation[actor_id])

    def _replace(self, actor_id: int, incarnation: int, error: Exception) -> None:
        """A worker died: start its successor (once per death: its other queued calls fail too)."""
        import ray

        if incarnation != self._incarnation[actor_id]:
            return  # another call of the same dead worker, already replaced
        self._deaths_without_unroll[actor_id] += 1
        if getattr(error, "actor_init_failed", False) or self._deaths_without_unroll[actor_id] >= (
            MAX_DEATHS_WITHOUT_UNROLL
        ):
            raise ActorError(f"actor {actor_id} failed:\n{error}")
        for ref, (owner, _) in list(self._pending.items()):
            if owner == actor_id:
                del self._pending[ref]
        ray.kill(self._workers[actor_id], no_restart=True)
        self._incarnation[actor_id] += 1
        self.replacements += 1
        self._start_worker(actor_id)

    def _receive(self, timeout: float) -> bool:
        """Take one finished unroll call, if one finishes within ``timeout``; False if none did."""
        import ray
        from ray.exceptions import RayActorError, RayTaskError

        done, _ = ray.wait(list(self._pending), num_returns=1, timeout=timeout)
        if not done:
            return False
        actor_id, incarnation = self._pending.pop(done[0])
        try:
            slots, episodes = ray.get(done[0])
        except RayActorError as e:
            self._replace(actor_id, incarnation, e)
            return True
        except RayTaskError as e:
            raise ActorError(f"actor {actor_id} failed:\n{e}") from None
        self._deaths_without_unroll[actor_id] = 0
        self._episodes.extend(episodes)
        self._ready.extend({name: array[i] for name, array in slots.items()} for i in range(self.setup.num_envs))
        self._submit(actor_id)
        return True

    def next_batch(self, batch_size: int) -> Batch:
        """The next ``batch_size`` unrolls received, as a :class:`Batch` (the rest wait for the next batch)."""
        waited = 0.0
        while len(self._ready) < batch_size:
            started = time.monotonic()
            if not self._receive(_POLL_SECONDS):
                waited += time.monotonic() - started
                if waited > self.batch_timeout_seconds:
                    raise TimeoutError(f"no batch of {batch_size} unrolls within {self.batch_timeout_seconds} s")
        unrolls, self._ready = self._ready[:batch_size], self._ready[batch_size:]
        with warnings.catch_warnings():  # read-only object-store arrays; np.stack copies them
            warnings.simplefilter("ignore", UserWarning)
            slots = {name: torch.from_numpy(np.stack([u[name] for u in unrolls])) for name in unrolls[0]}
        return batch_from_slots(slots)

    def update_weights(self, state_dict: Mapping[str, torch.Tensor]) -> None:
        """Put the weights in the object store; unroll calls submitted from now on carry them."""
        import ray

        self._weights = (self._weights[0] + 1, [ray.put(numpy_weights(state_dict))])

    def episode_stats(self) -> list[EpisodeStats]:
        """Episodes of the unrolls received since the last call."""
        episodes, self._episodes = self._episodes, []
        return episodes

    def actor_pids(self) -> list[int]:
        """Process ids of the current workers, by actor id."""
        import ray

        return ray.get([self._workers[i].pid.remote() for i in range(self.num_actors)])

    def close(self) -> None:
        """Kill the workers, and shut Ray down if this pool started it; idempotent."""
        if self._closed:
            return
        self._closed = True
        if not self._workers and not self._owns_ray:
            return
        import ray

        for worker in self._workers.values():
            ray.kill(worker, no_restart=True)
        self._workers.clear()
        self._pending.clear()
        self._ready.clear()
        if self._owns_ray:
            ray.shutdown()

    def __enter__(self) -> RayActorPool:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

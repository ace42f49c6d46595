"""Where a training update's time goes, per agent kind: the learner's phases and the actor's step.

    python -m lab.benchmarks.profile [--kinds lstm,cpca,simcore] [--preset cpu] [--repeats 5] [--json]

For each kind the learner's update (:func:`agents.training.learner.learn_step`) is split into its phases
on a synthetic batch of the preset's shape (T x B frames; random pixels, actions and questions,
an episode boundary inside), each timed on its own with one torch thread, median of
``--repeats`` runs after one warm-up:

* ``forward``: the agent's replay of the unroll (encoder, LSTM core, policy and value heads);
* ``impala``: V-trace and the policy-gradient, baseline and entropy losses;
* ``aux/<name>``: each auxiliary loss's forward (simulation network + CPC|A / SimCore, QA probe);
* ``backward``: the backward pass of the total;
* ``optimizer``: gradient-norm clipping and Adam's step.

The actor's side (one process stepping ``envs_per_actor`` rooms with one batched policy forward
per step) is timed too: ``actor/env_step`` (the rooms: kinematics, visit test, render) and
``actor/policy`` (the batched forward), per step of all envs.  The figures say which side bounds
end-to-end throughput: with one actor process and one learner process on two cores, frames/s
is about ``min(T x B / learner_seconds, envs / actor_seconds_per_step)``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from agents.act import AgentStepper
from agents.auxiliary import AuxiliaryOutput, make_auxiliary_losses
from agents.config import AGENT_KINDS, PRESETS, TrainConfig
from agents.config import preset as train_preset
from agents.nets import ActionSampler, CoreState, make_agent
from agents.rollout import Batch
from agents.training.learner import compute_losses, impala_losses, keep_freed_memory, make_optimizer
from env.actions import NUM_ACTIONS
from env.cli import config_arguments, replace_arguments
from env.config import preset as env_preset
from env.questions.vocab import MAX_QUESTION_TOKENS


def synthetic_batch(cfg: TrainConfig, seed: int = 0) -> Batch:
    """A batch of the run's shape: T + 1 steps of B unrolls, random content, one episode boundary."""
    env_cfg = env_preset(cfg.env_preset)
    T, B = cfg.impala.unroll_length, cfg.impala.batch_size
    gen = torch.Generator().manual_seed(seed)
    notdone = torch.ones(T + 1, B, dtype=torch.bool)
    notdone[T // 2, 0] = False
    layers, hidden = cfg.net.lstm_layers, cfg.net.lstm_size
    return Batch(
        rgb=torch.randint(0, 256, (T + 1, B, env_cfg.height, env_cfg.width, 3), generator=gen, dtype=torch.uint8),
        question=torch.randint(1, cfg.probe.vocab_size, (T + 1, B, MAX_QUESTION_TOKENS), generator=gen),
        answer_id=torch.randint(0, cfg.probe.vocab_size, (T + 1, B), generator=gen),
        notdone=notdone,
        prev_action=torch.randint(0, NUM_ACTIONS, (T + 1, B), generator=gen),
        prev_reward=(torch.rand(T + 1, B, generator=gen) < 0.05).float(),
        action=torch.randint(0, NUM_ACTIONS, (T + 1, B), generator=gen),
        behaviour_logits=torch.randn(T + 1, B, NUM_ACTIONS, generator=gen),
        initial_state=CoreState(torch.zeros(layers, B, hidden), torch.zeros(layers, B, hidden)),
    )


def _median_seconds(fn: Callable[[], Any], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _config(kind: str, preset: str, unroll_length: int | None = None, batch_size: int | None = None) -> TrainConfig:
    cfg = train_preset(preset, agent=kind)  # type: ignore[arg-type]
    impala = replace(
        cfg.impala,
        unroll_length=unroll_length or cfg.impala.unroll_length,
        batch_size=batch_size or cfg.impala.batch_size,
    )
    envs = min(cfg.actor.envs_per_actor, impala.batch_size)
    actor = replace(cfg.actor, envs_per_actor=envs, num_buffers=max(cfg.actor.num_buffers, impala.batch_size + envs))
    return replace(cfg, impala=impala, actor=actor)


def profile_learner(
    kind: str, preset: str = "cpu", repeats: int = 5, unroll_length: int | None = None, batch_size: int | None = None
) -> dict[str, float]:
    """Median seconds of each learner phase for ``kind`` on a synthetic batch (see the module docstring)."""
    cfg = _config(kind, preset, unroll_length, batch_size)
    env_cfg = env_preset(cfg.env_preset)
    torch.manual_seed(0)
    model = make_agent(cfg.agent, cfg.net, env_cfg.height, env_cfg.width)
    aux_losses = make_auxiliary_losses(cfg, model)
    optimizer = make_optimizer(model, aux_losses, cfg.impala)
    batch = synthetic_batch(cfg)
    imp = cfg.impala

    def forward():
        return model(batch.rgb, batch.prev_action, batch.prev_reward, batch.notdone, batch.initial_state)

    phases: dict[str, float] = {}
    with torch.no_grad():
        phases["forward"] = _median_seconds(forward, repeats)
    output = forward()

    def impala():
        return impala_losses(output, batch, imp)

    phases["impala"] = _median_seconds(impala, repeats)
    for aux in aux_losses:
        result = aux(batch, output)
        names = result.losses if isinstance(result, AuxiliaryOutput) else result
        label = "aux/" + "+".join(names)
        phases[label] = _median_seconds(lambda aux=aux: aux(batch, output), repeats)

    def backward():
        losses = compute_losses(model, aux_losses, batch, imp)
        optimizer.zero_grad(set_to_none=True)
        losses["total_loss"].backward()

    # compute_losses repeats forward, impala and the aux losses: subtract them to isolate backward.
    full = _median_seconds(backward, repeats)
    phases["backward"] = max(0.0, full - sum(phases.values()))

    def step():
        for group in optimizer.param_groups:
            torch.nn.utils.clip_grad_norm_(group["params"], imp.grad_norm_clip)
        optimizer.step()

    phases["optimizer"] = _median_seconds(step, repeats)
    phases["total"] = sum(phases.values())
    phases["frames_per_update"] = float(batch.frames)
    phases["learner_frames_per_second"] = batch.frames / phases["total"]
    return phases


def profile_actor(kind: str, preset: str = "cpu", steps: int = 100, batch_size: int | None = None) -> dict[str, float]:
    """Seconds per lock-step of the actor's ``envs_per_actor`` rooms: the rooms' step and the batched policy."""
    from env.questions.wrapper import QuestionWrapper
    from env.room_env import RoomEnv

    cfg = _config(kind, preset, batch_size=batch_size)
    env_cfg = env_preset(cfg.env_preset)
    n = cfg.actor.envs_per_actor
    model = make_agent(cfg.agent, cfg.net, env_cfg.height, env_cfg.width)
    model.eval()
    envs = [QuestionWrapper(RoomEnv(env_cfg)) for _ in range(n)]
    try:
        rng = np.random.default_rng(0)
        sampler = ActionSampler(generator=torch.Generator().manual_seed(0))
        stepper = AgentStepper(model, envs, sampler, on_end="reset", reset_seed=lambda i: int(rng.integers(1 << 30)))
        stepper.reset(list(range(n)))
        env_times, policy_times = [], []
        for _ in range(steps):
            start = time.perf_counter()
            stepper.act()
            mid = time.perf_counter()
            stepper.step_rooms()
            env_times.append(time.perf_counter() - mid)
            policy_times.append(mid - start)
    finally:
        for e in envs:
            e.close()
    env_s, policy_s = statistics.median(env_times), statistics.median(policy_times)
    return {
        "envs": float(n),
        "actor/env_step": env_s,
        "actor/policy": policy_s,
        "actor_frames_per_second": n / (env_s + policy_s),
    }


def profile(
    kinds: Sequence[str],
    preset: str = "cpu",
    repeats: int = 5,
    unroll_length: int | None = None,
    batch_size: int | None = None,
    actor_steps: int = 100,
) -> dict[str, dict[str, float]]:
    """``{kind: {phase: seconds, ..., "learner_frames_per_second", "actor_frames_per_second", "end_to_end_bound"}}``.

    ``unroll_length`` and ``batch_size`` override the preset's (a quick look; the figures then are not the preset's).
    """
    torch.set_num_threads(1)
    keep_freed_memory()  # as agents.train's learner does
    out: dict[str, dict[str, float]] = {}
    actor: dict[str, float] | None = None
    for kind in kinds:
        phases = profile_learner(kind, preset, repeats, unroll_length, batch_size)
        if actor is None:  # the actor's cost does not depend on the agent's head
            actor = profile_actor(kind, preset, actor_steps, batch_size)
        phases.update(actor)
        phases["end_to_end_bound"] = min(phases["learner_frames_per_second"], phases["actor_frames_per_second"])
        out[kind] = phases
    return out


def format_table(result: dict[str, dict[str, float]]) -> str:
    """Phases as rows (milliseconds), kinds as columns."""
    kinds = list(result)
    rows = sorted({k for phases in result.values() for k in phases}, key=lambda k: (not k[0].isalpha(), k))
    order = [
        k
        for k in ("forward", "impala")
        + tuple(r for r in rows if r.startswith("aux/"))
        + ("backward", "optimizer", "total", "actor/env_step", "actor/policy")
        if k in rows
    ]
    lines = [f"{'phase (ms)':<28}" + "".join(f"{k:>12}" for k in kinds)]
    for name in order:
        cells = [result[k].get(name) for k in kinds]
        lines.append(f"{name:<28}" + "".join(f"{'' if v is None else f'{1000 * v:.0f}':>12}" for v in cells))
    for name in ("learner_frames_per_second", "actor_frames_per_second", "end_to_end_bound"):
        lines.append(f"{name:<28}" + "".join(f"{result[k][name]:>12.0f}" for k in kinds))
    return "\n".join(lines)


@dataclass(frozen=True)
class ProfileConfig:
    """What :func:`profile` times."""

    kinds: tuple[str, ...] = ("lstm", "cpca", "simcore")
    """Agent kinds profiled."""
    preset: str = "cpu"
    """Training preset (cpu or paper)."""
    repeats: int = 5
    """Timed repeats per phase (median reported)."""
    unroll_length: int | None = None
    """Override the preset's T (quick looks only)."""
    batch_size: int | None = None
    """Override the preset's B (quick looks only)."""
    actor_steps: int = 100
    """Lock-steps of the actor's rooms timed."""


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.benchmarks.profile [--kinds lstm,cpca] [--json]``."""
    parser = argparse.ArgumentParser(prog="python -m lab.benchmarks.profile", description=__doc__.split("\n\n")[0])
    config_arguments(parser, ProfileConfig, options={"preset": {"choices": sorted(PRESETS)}})
    parser.add_argument("--json", action="store_true", help="print one JSON object (default: a table)")
    args = parser.parse_args(argv)
    cfg = replace_arguments(ProfileConfig(), args)
    unknown = [k for k in cfg.kinds if k not in AGENT_KINDS]
    if unknown or not cfg.kinds:
        parser.error(f"unknown kinds {unknown}; choose from {', '.join(AGENT_KINDS)}")
    if cfg.repeats < 1:
        parser.error("--repeats must be >= 1")
    result = profile(list(cfg.kinds), cfg.preset, cfg.repeats, cfg.unroll_length, cfg.batch_size, cfg.actor_steps)
    print(json.dumps(result, indent=2) if args.json else format_table(result))


if __name__ == "__main__":
    main()

"""Timings of the probe and the predictive heads on one learner batch (a benchmark: it prints, it never asserts).

``python -m lab.benchmarks.heads [--threads 1] [--repeats 5]`` times forward + backward + Adam of
each head on random tensors shaped like a learner batch (T=50, B=16 of the agent state
protocol), at the settings proposed for the ``cpu`` preset below, and SimCore at a few
alternative grids.  The settings here are a proposal to copy into the central presets.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import nn

from agents.predictive.cpca import CpcA, CpcConfig
from agents.predictive.simcore import SimCore, SimCoreConfig
from agents.predictive.simulation import SimulationConfig, SimulationNetwork, gather_time
from agents.probe import ProbeConfig, QAProbe, qa_loss
from env.cli import config_arguments, replace_arguments

STEPS, BATCH, LAYERS, HIDDEN, EMBEDDING, ACTIONS = 50, 16, 2, 256, 256, 26
FRAME_HEIGHT, FRAME_WIDTH = 36, 48

CPU_SIMULATION = SimulationConfig(overshoot=4)
CPU_CPC = CpcConfig(embedding_dim=EMBEDDING)
CPU_SIMCORE = SimCoreConfig(
    frame_height=FRAME_HEIGHT, frame_width=FRAME_WIDTH, target_downsample=2, latent_downsample=3, hidden_channels=16
)
SIMCORE_ALTERNATIVES = {
    "coarser grid": dict(target_downsample=2, latent_downsample=6, hidden_channels=32),
    "finer grid": dict(target_downsample=2, latent_downsample=2, hidden_channels=16),
    "lower resolution": dict(target_downsample=4, latent_downsample=3, hidden_channels=32),
}


def time_update(modules: list[nn.Module], loss_fn: Callable[[], torch.Tensor], repeats: int) -> float:
    """Median seconds of one forward, backward and Adam step."""
    opt = torch.optim.Adam([p for m in modules for p in m.parameters()], lr=1e-4)
    times = []
    for i in range(repeats + 1):
        start = time.perf_counter()
        loss = loss_fn()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:  # the first pass warms up allocators and kernels
            times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def agent_batch(grad: bool = True) -> tuple[tuple[torch.Tensor, torch.Tensor], torch.Tensor]:
    h = torch.randn(STEPS, LAYERS, BATCH, HIDDEN, requires_grad=grad)
    c = torch.randn(STEPS, LAYERS, BATCH, HIDDEN, requires_grad=grad)
    return (h, c), torch.randint(ACTIONS, (STEPS, BATCH))


def run(threads: int = 1, repeats: int = 5) -> dict[str, float]:
    """Print and return the seconds per learner batch of each head."""
    torch.set_num_threads(threads)
    state, actions = agent_batch()
    notdone = torch.ones(STEPS, BATCH, dtype=torch.bool)
    questions = torch.randint(1, ProbeConfig().vocab_size, (BATCH, 15))
    answers = torch.randint(ProbeConfig().vocab_size, (STEPS, BATCH))
    frames = torch.rand(STEPS, BATCH, 3, FRAME_HEIGHT, FRAME_WIDTH)
    embeddings = torch.randn(STEPS, BATCH, EMBEDDING, requires_grad=True)
    results: dict[str, float] = {}

    probe = QAProbe()
    results["probe, every step (800 states)"] = time_update(
        [probe], lambda: qa_loss(probe(state, questions), answers), repeats
    )
    last = (state[0][-1], state[1][-1])
    results["probe, last step (16 states)"] = time_update(
        [probe], lambda: qa_loss(probe(last, questions), answers[-1]), repeats
    )
    sim, cpc = SimulationNetwork(CPU_SIMULATION), CpcA(CPU_CPC)
    results["simulation + CPC|A"] = time_update(
        [sim, cpc], lambda: cpc(sim(state, actions, notdone), embeddings)[0], repeats
    )

    def simcore_loss(head: SimCore) -> torch.Tensor:
        out = sim(state, actions, notdone)
        return head(out.states, gather_time(frames, out.target_time), out.valid).loss

    for name, overrides in {"cpu": {}, **SIMCORE_ALTERNATIVES}.items():
        cfg = (
            CPU_SIMCORE
            if name == "cpu"
            else SimCoreConfig(frame_height=FRAME_HEIGHT, frame_width=FRAME_WIDTH, **overrides)
        )
        head = SimCore(cfg)
        label = (
            f"simulation + SimCore, {name}: {cfg.target_width}x{cfg.target_height} on "
            f"{cfg.latent_width}x{cfg.latent_height}, {cfg.hidden_channels} ch"
        )
        results[label] = time_update([sim, head], lambda head=head: simcore_loss(head), repeats)
    m = CPU_SIMULATION.predictions_per_trajectory * BATCH
    print(f"one learner batch, T={STEPS}, B={BATCH} ({m} predictions), {threads} thread(s), median of {repeats}:")
    for label, seconds in results.items():
        print(f"  {seconds * 1000:7.1f} ms  {label}")
    return results


@dataclass(frozen=True)
class BenchHeadsConfig:
    """How the heads are timed."""

    threads: int = 1
    """Torch threads."""
    repeats: int = 5
    """Timed updates per head (the median is reported)."""


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.benchmarks.heads [--threads 1] [--repeats 5]``."""
    parser = argparse.ArgumentParser(prog="python -m lab.benchmarks.heads", description=__doc__.splitlines()[0])
    config_arguments(parser, BenchHeadsConfig)
    cfg = replace_arguments(BenchHeadsConfig(), parser.parse_args(argv))
    run(cfg.threads, cfg.repeats)


if __name__ == "__main__":
    main()

"""Evaluate a trained agent's QA probe on held-out episodes (paper, Section 5: top-1 accuracy at the episode's end).

    python -m agents.evaluate --checkpoint runs/lstm-cpu-0 --episodes 1000 --seed 0 [--greedy] [--json]

``--checkpoint`` is a checkpoint folder, its ``model.safetensors`` (or any ``.safetensors`` in it),
a run folder (its latest checkpoint) or an exported serving folder (:mod:`agents.training.export`).  The
agent and the probe trained online beside it (:class:`agents.auxiliary.ProbeAuxLoss`, saved in the
checkpoint's auxiliary state or in an export's ``probe.safetensors``) are loaded; a checkpoint
trained without questions has no probe and raises :class:`CheckpointError`.

For every level, ``--episodes`` episodes of the checkpoint's room are played in-process by the
agent's own policy -- by default *sampled* from its softmax, the paper's behaviour policy, with a
generator seeded per block from ``--seed``; ``--greedy`` takes the arg-max action instead.  The
episodes of a block run ``--batch-size`` rooms at a time in lock-step with one batched forward pass
per step (:func:`agents.rollout.rollout`).  At the episode's last step the probe answers the
episode's question from the agent's state after it consumed the last frame (the state the online
probe's ``qa_accuracy`` reads in training; :func:`play_episode` is the batch-1 reference of the
same thing).  Two more blocks of ``--episodes`` ``shape`` episodes are drawn from the
compositional split's train and test pairs.

Held-out seeds: the training actors seed their rooms with 32-bit values
(``np.random.SeedSequence(...).generate_state``, all below 2**32); evaluation rooms get
``EVAL_SEED_OFFSET + u`` with ``EVAL_SEED_OFFSET = 2**32`` and ``u`` a 32-bit value of
``SeedSequence([seed, block])``, so an evaluation room can never repeat a training room.

Output: one JSON object ``{"overall": {"accuracy", "ci95": [lo, hi], "n"}, "<level>": {...}, ...,
"compositional": {"train": {...}, "test": {...}}, "checkpoint", "policy", "seed"}``; ``overall``
pools the per-level episodes (not the compositional ones); intervals are Wilson score intervals.  Every entry
also holds ``"seen": {"accuracy", "ci95", "n"}``, the same over the episodes whose question is about objects the
agent saw (each had at least 50 visible pixels in some frame of the episode; every object of the room for the
room-wide levels; :mod:`env.questions.seen`): a question about an object never in view has no answer to read.
Every level and ``overall`` also holds ``"calibration": {"temperature", "before": {"ece", "reliability", "n"},
"after": {...}}``: the expected calibration error of the probe's top-1 probability and its reliability bins
(``[{"confidence", "accuracy", "n"}]``, :func:`agents.probing.stats.calibration`) at ``T = 1`` and at the probe's
fitted temperature for the level (:mod:`agents.probing.temperature`; ``python -m agents.probe calibrate`` fits it
on other held-out rooms; 1 where it was never fitted, and then before and after agree); the top level's
``temperature`` and ``temperatures`` say which were used.  Where the calibration records ``"answer_mask":
"level"`` (so does the output), "after" scores the probabilities the app serves
(:func:`agents.probing.served.served_probabilities`: each question's softmax over the answers its level can have,
at the level's temperature), whose top answer can differ from the probe's over the vocabulary (an impossible one
gives way), and every level and ``overall`` also holds ``"served_accuracy"`` (``{"accuracy", "ci95", "n"}`` of the
served top answer); ``"accuracy"`` stays the probe's own top-1 over the vocabulary (the paper's protocol) and
"before" its softmax at ``T = 1`` over the vocabulary.  With fewer than about 1,000 episodes per level the ECE is
biased upward.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from agents.act import AgentStepper
from agents.checkpoint import CheckpointError
from agents.loading import LoadedAgent, load_agent
from agents.nets import ActionSampler
from agents.probing.saved_probe import POSTHOC_DIR, load_probe
from agents.probing.served import LevelAnswers, served_probabilities
from agents.probing.temperature import Temperatures, before_after, online_temperatures, posthoc_temperatures
from agents.rollout import Rollout, rollout
from env.cli import config_arguments, replace_arguments
from env.questions import LEVELS
from env.questions.seen import question_seen
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv

EVAL_SEED_OFFSET = 2**32  # every training room seed is a uint32 below this
Z_95 = 1.959963984540054  # two-sided 95% normal quantile
COMPOSITIONAL_SPLITS = ("train", "test")
PROBES = ("online", "posthoc")


def wilson_interval(correct: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; ``(0, 1)`` when ``n`` is 0."""
    if n == 0:
        return 0.0, 1.0
    p = correct / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if correct == 0 else max(0.0, centre - half)  # exact at the ends (rounding would leave 1 - 1e-16)
    hi = 1.0 if correct == n else min(1.0, centre + half)
    return lo, hi


def summarise(outcomes: Sequence[bool]) -> dict[str, Any]:
    """``{"accuracy", "ci95", "n"}`` of a list of right/wrong answers (accuracy None when empty)."""
    n, correct = len(outcomes), int(sum(outcomes))
    lo, hi = wilson_interval(correct, n)
    return {"accuracy": correct / n if n else None, "ci95": [lo, hi], "n": n}


def eval_seeds(seed: int, block: int, count: int) -> list[int]:
    """``count`` held-out room seeds for block ``block`` (a level or a split), all >= EVAL_SEED_OFFSET."""
    raw = np.random.SeedSequence([seed, block]).generate_state(count, dtype=np.uint32)
    return [EVAL_SEED_OFFSET + int(u) for u in raw]


@torch.no_grad()
def play_episode(
    agent: LoadedAgent, env: QuestionWrapper, room_seed: int, level: str, policy: torch.Generator | None
) -> bool:
    """Play one episode with the agent's policy (sampled with ``policy``, greedy if None); True if answered right."""
    assert agent.probe is not None, "load the agent with its probe"
    stepper = AgentStepper(agent.model, [env], ActionSampler(greedy=policy is None, generator=policy), on_end="drop")
    stepper.reset([room_seed], {"level": level})
    stepper.act()
    while True:
        assert stepper.out is not None
        state, obs, info = stepper.out.state, stepper.obs[0], stepper.info[0]  # after consuming the current frame
        (transition,) = stepper.step_rooms()
        if transition.done:  # the state that consumed the last frame answers, as in training
            question = torch.from_numpy(np.asarray(obs["question"], dtype=np.int64))[None]
            answer = agent.probe(state, question).argmax(-1)
            return int(answer) == int(info["answer_id"])
        stepper.act()


def _policy_generator(seed: int, block: int, greedy: bool) -> torch.Generator | None:
    """The sampling generator of one block (None: greedy), so a block's actions do not depend on the others."""
    if greedy:
        return None
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, block, 1]).generate_state(1)[0]))


def play_level(
    model: torch.nn.Module,
    envs: Sequence[QuestionWrapper],
    level: str,
    seeds: list[int],
    policy: torch.Generator | None,
    bar: tqdm | None = None,
) -> Rollout:
    """Play one episode of ``level`` per seed in batches of ``len(envs)`` with the agent's policy (sampled with
    ``policy``, greedy if None): the state after each episode's last frame, its question and its answer."""
    done = rollout(
        model,
        envs,
        seeds,
        options={"level": level},
        greedy=policy is None,
        generator=policy,
        on_episodes=None if bar is None else bar.update,
    )
    assert done.questions is not None and done.answer_ids is not None
    return done


@torch.no_grad()
def answer_logits(probe: torch.nn.Module, done: Rollout) -> torch.Tensor:
    """The probe's logits ``[N, V]`` on each episode's question, read from the state after its last frame."""
    return probe(done.state, done.questions).float()


def _run_block(
    agent: LoadedAgent,
    envs: Sequence[QuestionWrapper],
    level: str,
    seeds: list[int],
    policy: torch.Generator | None,
    bar: tqdm,
) -> tuple[list[bool], list[bool], torch.Tensor, torch.Tensor]:
    """Play a block's episodes in batches of ``len(envs)``: True where the probe answered right, True where
    the agent saw every object the question ranges over (:mod:`env.questions.seen`), and the probe's logits
    ``[N, V]`` with the answers ``[N]`` (for its calibration)."""
    assert agent.probe is not None, "load the agent with its probe"
    done = play_level(agent.model, envs, level, seeds, policy, bar)
    logits = answer_logits(agent.probe, done)
    assert done.levels is not None and done.slots is not None and done.best_pixels is not None
    seen = [
        question_seen(lv, sl, objs, px)
        for lv, sl, objs, px in zip(done.levels, done.slots, done.objects, done.best_pixels, strict=True)
    ]
    return (logits.argmax(-1) == done.answer_ids).tolist(), seen, logits, done.answer_ids


def _served(
    served: LevelAnswers, logits: torch.Tensor, answers: torch.Tensor, level: str, temperatures: Temperatures
) -> tuple[torch.Tensor, torch.Tensor]:
    """The served probabilities ``[N, answers]`` of a block's probe logits over the vocabulary ``[N, V]``
    (:func:`agents.probing.served.served_probabilities`, the app's), and the right answers' indices ``[N]``."""
    answer_logits, truth = served.answer_logits(logits.double(), answers)
    return served_probabilities(answer_logits, [level] * len(truth), temperatures, served), truth


def summarise_seen(outcomes: Sequence[bool], seen: Sequence[bool]) -> dict[str, Any]:
    """:func:`summarise` of all answers, with ``"seen"``: the same of the answers to questions about seen objects."""
    return {**summarise(outcomes), "seen": summarise([o for o, s in zip(outcomes, seen, strict=True) if s])}


def evaluate(
    checkpoint_path: str | Path,
    episodes: int,
    seed: int,
    levels: Sequence[str] = LEVELS,
    greedy: bool = False,
    batch_size: int = 32,
    probe: str = "online",
) -> dict[str, Any]:
    """Top-1 QA accuracy of a checkpoint's probe per level, overall and on the compositional split (see module doc).

    ``probe``: ``online`` (trained beside the agent) or ``posthoc`` (``<checkpoint>/posthoc``)."""
    if probe not in PROBES:
        raise ValueError(f"probe must be one of {', '.join(PROBES)}, got {probe!r}")
    if episodes < 1 or batch_size < 1:
        raise ValueError(f"episodes and batch_size must be >= 1, got {episodes} and {batch_size}")
    unknown = [level for level in levels if level not in LEVELS]
    if unknown or not levels:
        raise ValueError(f"unknown or no levels {unknown}; known levels: {', '.join(LEVELS)}")
    if probe == "online":
        agent = load_agent(checkpoint_path, probe="trained")
        temperatures = online_temperatures(agent.checkpoint.folder)
    else:
        agent = load_agent(checkpoint_path)
        folder = agent.checkpoint.folder / POSTHOC_DIR
        if not folder.is_dir():
            raise CheckpointError(
                f"{folder}: no post-hoc probe beside the checkpoint (agents.probe run --checkpoint C --out {folder}, "
                "or agents.export --probe DIR)"
            )
        agent.probe = load_probe(folder)
        temperatures = posthoc_temperatures(folder)
    result: dict[str, Any] = {}
    pooled: list[bool] = []
    pooled_seen: list[bool] = []
    pooled_logits: list[torch.Tensor] = []
    pooled_answers: list[torch.Tensor] = []
    pooled_t: list[torch.Tensor] = []
    pooled_served: list[tuple[torch.Tensor, torch.Tensor]] = []
    # Where the calibration masks, the bars the app shows are not softmax(logits / T) over the vocabulary.
    served = LevelAnswers.for_env(agent.env_cfg) if temperatures.answer_mask else None
    total = episodes * (len(levels) + len(COMPOSITIONAL_SPLITS))
    # Visibility tracked (a segmentation render per step) for the seen-object protocol; the frames are the same.
    rooms = [RoomEnv(replace(agent.env_cfg, track_visibility=True)) for _ in range(min(batch_size, episodes))]
    try:
        with tqdm(total=total, desc="evaluate", unit="episode", file=sys.stderr, dynamic_ncols=True) as bar:
            envs = [QuestionWrapper(room, levels=tuple(levels)) for room in rooms]
            for level in levels:
                block = LEVELS.index(level)
                policy = _policy_generator(seed, block, greedy)
                seeds = eval_seeds(seed, block, episodes)
                outcomes, seen, logits, answers = _run_block(agent, envs, level, seeds, policy, bar)
                result[level] = summarise_seen(outcomes, seen)
                after = None
                if served is not None:  # scored as the app serves it: the level's answers at its temperature
                    after = _served(served, logits, answers, level, temperatures)
                    result[level]["served_accuracy"] = summarise((after[0].argmax(-1) == after[1]).tolist())
                    pooled_served.append(after)
                result[level]["calibration"] = before_after(logits, answers, temperatures.of(level), after=after)
                pooled, pooled_seen = pooled + outcomes, pooled_seen + seen
                pooled_logits.append(logits)
                pooled_answers.append(answers)
                pooled_t.append(torch.full((len(answers),), temperatures.of(level)))
            result["compositional"] = {}
            for block, split in enumerate(COMPOSITIONAL_SPLITS, start=len(LEVELS)):
                envs = [QuestionWrapper(room, levels=("shape",), split=split) for room in rooms]
                policy = _policy_generator(seed, block, greedy)
                seeds = eval_seeds(seed, block, episodes)
                outcomes, seen, _, _ = _run_block(agent, envs, "shape", seeds, policy, bar)
                result["compositional"][split] = summarise_seen(outcomes, seen)
    finally:
        for room in rooms:
            room.close()
    info = {
        "checkpoint": str(agent.checkpoint.folder),
        "probe": probe,
        **temperatures.to_json(),
        "policy": "greedy" if greedy else "sampled",
        "seed": seed,
    }
    overall = summarise_seen(pooled, pooled_seen)
    after = None
    if served is not None:
        after = (torch.cat([p for p, _ in pooled_served]), torch.cat([t for _, t in pooled_served]))
        overall["served_accuracy"] = summarise((after[0].argmax(-1) == after[1]).tolist())
    overall["calibration"] = before_after(
        torch.cat(pooled_logits), torch.cat(pooled_answers), torch.cat(pooled_t), after=after
    )
    return {"overall": overall, **result, **info}


@dataclass(frozen=True)
class EvaluateConfig:
    """What :func:`evaluate` plays: held-out episodes of every level and compositional split."""

    episodes: int = 100
    """Held-out episodes per level and per compositional split."""
    seed: int = 0
    """Evaluation seed (rooms and sampled actions)."""
    levels: tuple[str, ...] = LEVELS
    """Level codenames evaluated."""
    greedy: bool = False
    """Arg-max actions instead of the sampled policy."""
    batch_size: int = 32
    """Rooms stepped in lock-step (one forward pass)."""
    probe: str = "online"
    """Which probe answers: ``online`` (trained beside the agent) or ``posthoc`` (saved in ``<checkpoint>/posthoc``)."""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The evaluation command line: the checkpoint, a flag per :class:`EvaluateConfig` field, the output."""
    parser = argparse.ArgumentParser(prog="python -m agents.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", required=True, help="checkpoint folder, its .safetensors file, or a run folder")
    config_arguments(parser, EvaluateConfig)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", action="store_true", help="print one JSON object (default: a table)")
    return parser.parse_args(argv)


def format_table(result: dict[str, Any]) -> str:
    """A human-readable table of :func:`evaluate`'s result."""
    rows = [(k, v) for k, v in result.items() if isinstance(v, dict) and "accuracy" in v]
    rows += [(f"compositional/{k}", v) for k, v in result["compositional"].items()]
    head = f"{'level':<22} {'accuracy':>8}  {'95% CI':<15} {'n':>6}   {'seen':>6}  {'95% CI':<15} {'n':>6}"
    calibrated = any("calibration" in s for _, s in rows)
    lines = [head + (f"   {'ECE T=1':>7} {'ECE T':>7}" if calibrated else "")]
    for name, s in rows:
        lo, hi = s["ci95"]
        line = f"{name:<22} {s['accuracy']:>8.3f}  [{lo:.3f}, {hi:.3f}] {s['n']:>6}"
        if "seen" in s:
            v = s["seen"]
            acc = "   n/a" if v["accuracy"] is None else f"{v['accuracy']:>6.3f}"
            line += f"   {acc}  [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}] {v['n']:>6}"
        if "calibration" in s:
            line += "   " + " ".join(f"{_ece(s['calibration'][k]):>7}" for k in ("before", "after"))
        lines.append(line)
    if "temperature" in result:
        own = ", ".join(f"{k} {v}" for k, v in result.get("temperatures", {}).items())
        per_level = f"; per level: {own}" if own else ""
        lines.append(f"temperature T = {result['temperature']} (1: not calibrated){per_level}")
    if result.get("answer_mask"):
        served = ", ".join(f"{k} {s['served_accuracy']['accuracy']:.3f}" for k, s in rows if "served_accuracy" in s)
        lines.append(f"ECE T: as served, over each level's own answers (answer_mask); served accuracy: {served}")
    return "\n".join(lines)


def _ece(figures: dict[str, Any]) -> str:
    return "-" if figures.get("ece") is None else f"{figures['ece']:.3f}"


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line, evaluate, print JSON or a table; a bad checkpoint exits with its message."""
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = replace_arguments(EvaluateConfig(), args)
    try:
        result = evaluate(args.checkpoint, cfg.episodes, cfg.seed, cfg.levels, cfg.greedy, cfg.batch_size, cfg.probe)
    except (CheckpointError, ValueError) as e:
        sys.exit(f"error: {e}")
    print(json.dumps(result, indent=2) if args.json else format_table(result))


if __name__ == "__main__":
    main()

"""Calibrate a checkpoint's probes on held-out rooms: ``python -m agents.probe calibrate --checkpoint C``.

The agent plays ``--episodes`` held-out episodes per level in the protocol of :mod:`agents.probing.evaluate` (the
episode sampler's balanced rooms and question, the sampled policy, the answer read from the state after the last
frame), and every probe the checkpoint has (the online one, and the post-hoc one in ``C/posthoc``) answers the
same episodes.  Each probe's temperatures, one per level and a pooled one
(:func:`agents.probing.temperature.fit_temperatures`), are fitted on these pairs and written beside it
(:mod:`agents.probing.temperature` says where); ``--check-episodes`` more episodes per level, on other rooms,
measure each level's ECE and reliability bins before and after (and, in ``pooled_t``, what the one pooled
temperature would give each level).  With ``--answer-mask`` each level's temperature is fitted over the answers
its level can have (:mod:`agents.probing.served`: the app's level-masked softmax, ``"answer_mask": "level"``), and
"after" and the NLLs score the served probabilities; "before" is always ``T = 1`` over the whole vocabulary.

Rooms: the fit uses ``eval_seeds(seed, CALIBRATION_BLOCK + i, n)`` and the check ``eval_seeds(seed, CHECK_BLOCK + i,
n)`` for the i-th level of :data:`env.questions.LEVELS`: apart from ``agents.evaluate``'s blocks (0 to 10, whose
rooms the reported figures use) and the post-hoc probe's training and test rooms (blocks 100 and 101), and, as every
evaluation room, from the training rooms (seeds of 2**32 and above).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from agents.checkpoint import CheckpointError
from agents.loading import load_agent
from agents.probe import QAProbe
from agents.probing.evaluate import PROBES, _policy_generator, answer_logits, eval_seeds, play_level
from agents.probing.saved_probe import POSTHOC_DIR, load_probe
from agents.probing.served import LevelAnswers, fit_level_temperature, nll, served_probabilities
from agents.probing.temperature import (
    MIN_LEVEL_PAIRS,
    Temperatures,
    before_after,
    fit_temperature,
    fit_temperatures,
    temperature_nll,
    write_online_temperature,
    write_posthoc_temperature,
)
from env.cli import config_arguments, replace_arguments
from env.config import EnvConfig
from env.questions import LEVELS
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv

CALIBRATION_BLOCK = 200
"""Seed block of the fit's rooms of level i: ``CALIBRATION_BLOCK + i``."""
CHECK_BLOCK = 300
"""Seed block of the check's rooms of level i: ``CHECK_BLOCK + i``."""
METHOD = (
    "temperature scaling (Guo et al. 2017) per question level: each level's T > 0 minimises the NLL of "
    f"softmax(logits / T) on its fit pairs (levels with fewer than {MIN_LEVEL_PAIRS} keep the pooled T)"
)

MASKED_METHOD = (
    "temperature scaling per question level over the level's own answers (issue 33; app.recalibrate's method): each "
    "level's softmax runs over the answers a question of that level can have in the agent's rooms, its T > 0 "
    f"minimising the NLL of that softmax on its fit pairs (levels with fewer than {MIN_LEVEL_PAIRS} keep the pooled "
    "T); questions of no template: the pooled T over every answer"
)


@dataclass(frozen=True)
class CalibrateConfig:
    """What ``agents.probe calibrate`` plays and fits."""

    episodes: int = 200
    """Held-out episodes per level the temperature is fitted on (one question each)."""
    check_episodes: int = 200
    """Other held-out episodes per level on which each level's ECE is measured before and after; 0: no check."""
    seed: int = 0
    """Seed of the rooms and of the sampled actions."""
    levels: tuple[str, ...] = LEVELS
    """Levels whose episodes are played."""
    probes: tuple[str, ...] = ()
    """Probes to calibrate (online, posthoc); empty: every probe the checkpoint has."""
    greedy: bool = False
    """Arg-max actions instead of the sampled policy."""
    batch_size: int = 32
    """Rooms stepped in lock-step (one forward pass)."""
    bins: int = 10
    """Equal-width confidence bins of the ECE."""
    write: bool = True
    """Write each fitted temperature beside its probe (--no-write: report only)."""
    answer_mask: bool = False
    """Fit each level's temperature over the answers its level can have (written as "answer_mask": "level", served so
    by the app), instead of over the whole vocabulary."""

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.check_episodes < 0 or self.batch_size < 1 or self.bins < 1:
            raise ValueError("episodes, batch_size and bins must be >= 1 and check_episodes >= 0")
        unknown = [lv for lv in self.levels if lv not in LEVELS]
        if unknown or not self.levels:
            raise ValueError(f"unknown or no levels {unknown}; known levels: {', '.join(LEVELS)}")
        bad = [p for p in self.probes if p not in PROBES]
        if bad:
            raise ValueError(f"unknown probes {bad}; choose from {', '.join(PROBES)}")


def _probes(checkpoint: str | Path, wanted: tuple[str, ...]) -> tuple[Any, dict[str, QAProbe]]:
    """The agent and its probes by name; :class:`CheckpointError` for one asked for that it does not have."""
    agent = load_agent(checkpoint, probe="any")
    folder = agent.checkpoint.folder
    probes: dict[str, QAProbe] = {}
    if agent.probe_trained:
        assert agent.probe is not None
        probes["online"] = agent.probe
    if (folder / POSTHOC_DIR).is_dir():
        probes["posthoc"] = load_probe(folder / POSTHOC_DIR)
    missing = [p for p in wanted if p not in probes]
    if missing or not probes:
        raise CheckpointError(f"{folder}: no trained {' or '.join(missing or PROBES)} probe to calibrate")
    return agent, {name: probes[name] for name in (wanted or tuple(probes))}


def collect_logits(
    model: torch.nn.Module,
    probes: dict[str, QAProbe],
    env_cfg: EnvConfig,
    cfg: CalibrateConfig,
    first_block: int,
    episodes: int,
    desc: str,
) -> dict[str, tuple[dict[str, torch.Tensor], torch.Tensor]]:
    """Per level: every probe's logits ``[episodes, V]`` on the same held-out episodes, and their answers."""
    rooms = [RoomEnv(env_cfg) for _ in range(min(cfg.batch_size, episodes))]
    out = {}
    try:
        envs = [QuestionWrapper(room) for room in rooms]
        with tqdm(total=episodes * len(cfg.levels), desc=desc, unit="episode", file=sys.stderr) as bar:
            for level in cfg.levels:
                block = first_block + LEVELS.index(level)
                seeds = eval_seeds(cfg.seed, block, episodes)
                done = play_level(model, envs, level, seeds, _policy_generator(cfg.seed, block, cfg.greedy), bar)
                out[level] = ({name: answer_logits(p, done) for name, p in probes.items()}, done.answer_ids)
    finally:
        for room in rooms:
            room.close()
    return out


def _pooled(
    per_level: dict[str, tuple[dict[str, torch.Tensor], torch.Tensor]], name: str, t: Temperatures
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every level's logits and answers of probe ``name`` pooled, and each row's temperature ``[N]``."""
    logits = torch.cat([lg[name] for lg, _ in per_level.values()])
    answers = torch.cat([a for _, a in per_level.values()])
    rows = torch.cat([torch.full((len(a),), t.of(lv), dtype=torch.float64) for lv, (_, a) in per_level.items()])
    return logits, answers, rows


def _nll(logits: torch.Tensor, answers: torch.Tensor, rows: torch.Tensor) -> float:
    return round(temperature_nll(logits.double() / rows.unsqueeze(-1), answers, 1.0), 4)


Logits = dict[str, tuple[dict[str, torch.Tensor], torch.Tensor]]
"""Per level: each probe's logits over the vocabulary ``[N, V]``, and the right answers' entry ids ``[N]``."""


def fit_probe(per_level: Logits, name: str, served: LevelAnswers | None) -> Temperatures:
    """Probe ``name``'s temperatures: over the whole vocabulary (:func:`fit_temperatures`), or with ``served``
    each level's over its own answers (:func:`agents.probing.served.fit_level_temperature`, as ``app.recalibrate``
    fits) and the pooled one, for questions of no template, over every answer."""
    if served is None:
        return fit_temperatures({lv: (lg[name], a) for lv, (lg, a) in per_level.items()})
    answer_logits = {lv: served.answer_logits(lg[name].double(), a) for lv, (lg, a) in per_level.items()}
    pooled = fit_temperature(torch.cat([z for z, _ in answer_logits.values()]),
                             torch.cat([y for _, y in answer_logits.values()]))  # fmt: skip
    own = {
        lv: fit_level_temperature(z, y, lv, served) for lv, (z, y) in answer_logits.items() if len(y) >= MIN_LEVEL_PAIRS
    }
    return Temperatures(pooled, own, answer_mask=True)


def served_after(
    per_level: Logits, name: str, t: Temperatures, served: LevelAnswers | None, levels: list[str]
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Where ``t`` masks: the served probabilities ``[N, answers]`` of probe ``name`` on ``levels``' questions
    pooled (:func:`agents.probing.served.served_probabilities`, the app's) and the right answers' indices; else
    None (the logits at ``t`` are what is served, over the vocabulary)."""
    if not t.answer_mask:
        return None
    if served is None:
        raise ValueError("a level-masked calibration needs the room's level answers")
    probs, truth = [], []
    for lv in levels:
        lg, a = per_level[lv]
        z, y = served.answer_logits(lg[name].double(), a)
        probs.append(served_probabilities(z, [lv] * len(y), t, served))
        truth.append(y)
    return torch.cat(probs), torch.cat(truth)


def _figures(per_level: Logits, name: str, t: Temperatures, served: LevelAnswers | None, bins: int) -> dict:
    """Per level and ``overall``: :func:`before_after` of probe ``name`` at ``t`` (as served where it masks)."""
    out = {
        lv: before_after(lg[name], a, t.of(lv), bins, after=served_after(per_level, name, t, served, [lv]))
        for lv, (lg, a) in per_level.items()
    }
    logits, answers, rows = _pooled(per_level, name, t)
    out["overall"] = before_after(logits, answers, rows, bins, after=served_after(per_level, name, t, served,
                                                                                   list(per_level)))  # fmt: skip
    return out


def _nll_at(per_level: Logits, name: str, t: Temperatures, served: LevelAnswers | None) -> float:
    """The NLL of probe ``name``'s right answers at ``t``, as served."""
    after = served_after(per_level, name, t, served, list(per_level))
    if after is not None:
        return round(nll(*after), 4)
    logits, answers, rows = _pooled(per_level, name, t)
    return _nll(logits, answers, rows)


def calibrate(checkpoint: str | Path, cfg: CalibrateConfig | None = None) -> dict[str, Any]:
    """Fit each probe's temperature on held-out rooms, check it on others, write it (module docstring)."""
    cfg = cfg or CalibrateConfig()
    start = time.perf_counter()
    agent, probes = _probes(checkpoint, cfg.probes)
    folder = agent.checkpoint.folder
    served = LevelAnswers.for_env(agent.env_cfg) if cfg.answer_mask else None
    method = MASKED_METHOD if cfg.answer_mask else METHOD
    fit = collect_logits(agent.model, probes, agent.env_cfg, cfg, CALIBRATION_BLOCK, cfg.episodes, "fit rooms")
    check = None
    if cfg.check_episodes:
        check = collect_logits(agent.model, probes, agent.env_cfg, cfg, CHECK_BLOCK, cfg.check_episodes, "check rooms")
    policy = "greedy" if cfg.greedy else "sampled"
    report: dict[str, Any] = {"checkpoint": str(folder), "method": method, "config": asdict(cfg), "probes": {}}
    for name in probes:
        t = fit_probe(fit, name, served)
        one_t = Temperatures(t.default, {}, t.answer_mask)  # the pooled T for every level
        overall = _figures(fit, name, t, served, cfg.bins)["overall"]
        details: dict[str, Any] = {
            "method": method,
            **t.to_json(),
            "fit": {
                "seed": cfg.seed,
                "blocks": [CALIBRATION_BLOCK + LEVELS.index(lv) for lv in cfg.levels],
                "episodes_per_level": cfg.episodes,
                "n": overall["before"]["n"],
                "policy": policy,
                "nll_before": _nll_at(fit, name, Temperatures(), served),
                "nll_after": _nll_at(fit, name, t, served),
                "nll_pooled_t": _nll_at(fit, name, one_t, served),
                **overall,
            },
        }
        if check is not None:
            pooled_t = _figures(check, name, one_t, served, cfg.bins)
            details["check"] = {
                "seed": cfg.seed,
                "blocks": [CHECK_BLOCK + LEVELS.index(lv) for lv in cfg.levels],
                "episodes_per_level": cfg.check_episodes,
                "policy": policy,
                **_figures(check, name, t, served, cfg.bins),
                # each level at the one pooled T: what a single temperature would give
                "pooled_t": {lv: pooled_t[lv]["after"] for lv in check},
            }
        if cfg.write:
            write = write_online_temperature if name == "online" else write_posthoc_temperature
            details["written_to"] = str(write(folder if name == "online" else folder / POSTHOC_DIR, t, details))
        report["probes"][name] = details
    report["seconds"] = round(time.perf_counter() - start, 1)
    return report


def format_report(report: dict[str, Any]) -> str:
    """A table per probe: its temperature, and per level of the check rooms the ECE before and after."""
    lines = []
    for name, r in report["probes"].items():
        fit = r["fit"]
        lines.append(
            f"== {name}: pooled T = {r['temperature']} (fit on {fit['n']} pairs, NLL {fit['nll_before']} -> "
            f"{fit['nll_after']} per level, {fit['nll_pooled_t']} pooled; ECE {fit['before']['ece']} -> "
            f"{fit['after']['ece']})"
        )
        check = r.get("check")
        if check:
            lines.append(f"{'check level':<18} {'T':>7} {'n':>6} {'ECE T=1':>8} {'ECE T':>8} {'pooled T':>8}")
            for lv in (*report["config"]["levels"], "overall"):
                if lv in check:
                    c, t = check[lv], r["temperatures"].get(lv, r["temperature"]) if lv != "overall" else "-"
                    pooled = check["pooled_t"][lv]["ece"] if lv in check["pooled_t"] else "-"
                    lines.append(
                        f"{lv:<18} {t:>7} {c['before']['n']:>6} {c['before']['ece']:>8} {c['after']['ece']:>8} "
                        f"{pooled:>8}"
                    )
        if "written_to" in r:
            lines.append(f"written to {r['written_to']}")
    lines.append(f"{report['seconds']} s")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``calibrate``'s flags: the checkpoint, a flag per :class:`CalibrateConfig` field, the output's."""
    parser.add_argument("--checkpoint", required=True, help="checkpoint folder, run folder or exported folder")
    config_arguments(parser, CalibrateConfig, title="calibration")
    parser.add_argument("--json", action="store_true", help="print one JSON object (default: a table)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")


def run(args: argparse.Namespace) -> None:
    """``agents.probe calibrate``: calibrate, then print the report (JSON or a table)."""
    report = calibrate(args.checkpoint, replace_arguments(CalibrateConfig(), args))
    print(json.dumps(report, indent=2) if args.json else format_report(report))

"""How far to trust the served probes: an audit on held-out rooms, played exactly as a session plays them.

    nice -n 10 python -m app.audit --checkpoint checkpoints/simcore_cpu_distinct --episodes 1000 \\
        --out checkpoints/simcore_cpu_distinct/audit.json [--save-logits runs/audit/simcore.npz]

The page's bars are the served probabilities: ``softmax(answer logits / T)`` over the answer entries, T the
temperature of the question's level (:meth:`app.agent.InspectedAgent.answer_probabilities`).  This tool measures
those very numbers, not a proxy: every episode is played by the app's own :class:`~app.sessions.stepping.EpisodeStepper`
(the room of the seed and level a session would draw, the policy sampled with the generator a session seeds with the
room's seed), so each scored question is a moment the page can open by starting a session on that seed and level
and stepping to that step.  The question is the episode's own, answered (as :mod:`agents.probing.evaluate`'s
protocol) from the state after the frame at which the agent took its last action: step ``L - 1`` of an ``L``-step
episode.  Every probe the agent has (online, post hoc) answers the same moments.

Rooms: ``eval_seeds(seed, AUDIT_BLOCK + i, n)`` for the i-th level of :data:`env.questions.LEVELS`, apart from the
evaluation's (blocks 0 to 10), the post-hoc probe's (100, 101) and the calibration's fit and check rooms (200+,
300+), and from every training room (seeds of 2**32 and above).  Episodes are played round-robin over the levels,
so an audit stopped early (Ctrl-C, or ``--minutes``) still has as many questions of every level; the output is
rewritten every ``--write-every`` seconds and at the end, with ``"complete"`` saying whether it played them all.

Output (``--out``, beside the checkpoint as ``audit.json``; :mod:`app.accuracy` reads it): per probe, per level and
``overall``, the top-1 accuracy, the calibration before (``T = 1``) and after (the served temperatures) as
``{"temperature", "before": {"ece", "reliability", "n"}, "after": {...}}``, the accuracy by recency bin
(:mod:`agents.probing.recency`: the steps since the question's objects were last in view), and ``failures``: the
``--top`` most confident wrong answers (seed, level, step, question, answer, truth, confidence, recency).
``--save-logits`` keeps every answer logit for refitting a calibration offline (not meant to be committed).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from agents.act import AgentStepper, Recorder, Transition
from agents.nets import CoreState
from agents.probing.evaluate import eval_seeds, summarise
from agents.probing.recency import NOT_SEEN, by_recency, question_recency, steps_since_in_view
from agents.probing.stats import calibration
from app.accuracy import AUDIT_FILE, AUDIT_FORMAT
from app.agent import InspectedAgent, ProbeKind, checkpoint_agent
from app.sessions.stepping import EpisodeStepper
from env.cli import config_arguments, replace_arguments
from env.questions import LEVELS
from env.questions.seen import question_objects
from env.questions.wrapper import QuestionWrapper
from env.room_env import RoomEnv

AUDIT_BLOCK = 400
"""Seed block of the audit's rooms of level i: ``AUDIT_BLOCK + i``."""


@dataclass(frozen=True)
class AuditConfig:
    """What ``python -m app.audit`` plays and keeps."""

    episodes: int = 1000
    """Held-out episodes per level (one question each)."""
    seed: int = 0
    """Seed of the held-out rooms."""
    levels: tuple[str, ...] = LEVELS
    """Levels whose episodes are played."""
    top: int = 40
    """Confident wrong answers kept per probe (the failures gallery)."""
    bins: int = 10
    """Equal-width confidence bins of the ECE."""
    batch_size: int = 16
    """Rooms of one level stepped in lock-step (one forward pass); each round plays this many of every level."""
    minutes: float = 0.0
    """Stop after this many minutes (0: play every episode); the output says how many were played."""
    write_every: float = 120.0
    """Seconds between rewrites of the output while it plays."""

    def __post_init__(self) -> None:
        if (
            self.episodes < 1
            or self.batch_size < 1
            or self.top < 0
            or self.bins < 1
            or self.minutes < 0
            or self.write_every <= 0
        ):
            raise ValueError("episodes, batch_size and bins must be >= 1, top and minutes >= 0, write_every > 0")
        unknown = [lv for lv in self.levels if lv not in LEVELS]
        if unknown or not self.levels:
            raise ValueError(f"unknown or no levels {unknown}; known levels: {', '.join(LEVELS)}")


@dataclass
class Moment:
    """One scored question: where it was asked, and each probe's answer logits there."""

    seed: int
    level: str
    step: int
    question: str
    truth: int
    """The right answer's index among the vocabulary's answers."""
    recency: int
    """Steps since the question's objects were last in view (:data:`NOT_SEEN`: one never was)."""
    logits: dict[str, np.ndarray]
    """Probe -> ``[answers]`` float32 logits at that step."""


def _moment(
    agent: InspectedAgent, state: Any, question: Any, objects: Sequence[Any], pixels: list, seed: int
) -> Moment:
    """A :class:`Moment` from the state after frame ``len(pixels) - 1`` and each frame's visible pixels so far."""
    step = len(pixels) - 1
    since = steps_since_in_view(np.stack(pixels), step)
    about = question_objects(question.level, question.slots, list(objects))
    ids = agent.vocab.encode(question.text)[None]
    logits = {k: agent.answer_logits(state, ids, k)[0].float().numpy() for k in agent.probe_kinds}
    return Moment(
        seed, question.level, step, question.text, agent.vocab.answers.index(question.answer),
        question_recency(since, about), logits,
    )  # fmt: skip


def play_moment(agent: InspectedAgent, stepper: EpisodeStepper, seed: int, level: str) -> Moment:
    """Play the session's episode of ``seed`` and ``level`` one step at a time, as a session does, and read every
    probe at its last action's frame (the reference :func:`play_moments` is checked against)."""
    start = stepper.reset(seed, level)
    question = stepper.env.question
    pixels = [stepper.visible_pixels]
    state = stepper.state
    while not stepper.step().done:
        state = stepper.state
        pixels.append(stepper.visible_pixels)
    assert state is not None and all(p is not None for p in pixels), "the stepper must track visibility"
    return _moment(agent, state, question, start.objects, pixels, seed)


class SessionSampler:
    """A session's draws for each room of a batch: room i's action from the generator a session seeds with room
    i's seed (:class:`~app.sessions.stepping.EpisodeStepper`), one ``[1, A]`` draw per room and step as there."""

    def __init__(self, seeds: Sequence[int]) -> None:
        self.generators = [torch.Generator().manual_seed(int(s)) for s in seeds]
        self.rows: Any = np.arange(len(seeds))
        """The batch's rooms (the stepper's ``rows``), read at every draw."""

    def __call__(self, logits: torch.Tensor) -> torch.Tensor:
        probs = torch.softmax(logits, -1)
        draws = [torch.multinomial(probs[j : j + 1], 1, generator=self.generators[int(i)]) for j, i in
                 enumerate(self.rows)]  # fmt: skip
        return torch.cat(draws).reshape(-1)


class _Moments(Recorder):
    """Each room's frames' visible pixels and, at its episode's end, its :class:`Moment`."""

    def __init__(self, agent: InspectedAgent, seeds: Sequence[int], sampler: SessionSampler) -> None:
        self.agent, self.seeds, self.sampler = agent, list(seeds), sampler
        self.pixels: list[list[np.ndarray]] = [[] for _ in seeds]
        self.asked: list[tuple[Any, tuple]] = []
        self.moments: list[Moment | None] = [None] * len(seeds)

    def acted(self, stepper: AgentStepper) -> None:
        if stepper.t == 0:  # the rooms were just reset: their questions and objects
            self.asked = [(env.question, tuple(info["objects"])) for env, info in zip(stepper.envs, stepper.info,
                          strict=True)]  # fmt: skip
        for j, i in enumerate(stepper.rows):
            self.pixels[i].append(np.asarray(stepper.info[j]["visible_pixels"], dtype=np.int64))

    def stepped(self, stepper: AgentStepper, transitions: Sequence[Transition]) -> None:
        assert stepper.out is not None
        for j, tr in enumerate(transitions):
            if tr.done:  # the state after the frame of the last action answers (evaluation's protocol)
                i = tr.env
                state = CoreState(stepper.out.state.h[:, j : j + 1], stepper.out.state.c[:, j : j + 1])
                question, objects = self.asked[i]
                self.moments[i] = _moment(self.agent, state, question, objects, self.pixels[i], self.seeds[i])
        self.sampler.rows = stepper.rows[[j for j, tr in enumerate(transitions) if not tr.done]]


def play_moments(
    agent: InspectedAgent, envs: Sequence[QuestionWrapper], seeds: Sequence[int], level: str
) -> list[Moment]:
    """:func:`play_moment` for the episodes of ``level`` in ``len(seeds)`` rooms at once (at most ``len(envs)``),
    one batched forward per step, each room's actions drawn as its session would draw them."""
    sampler = SessionSampler(seeds)
    recorder = _Moments(agent, seeds, sampler)
    stepper = AgentStepper(agent.model, envs[: len(seeds)], sampler, on_end="drop", recorders=[recorder])  # type: ignore[arg-type]
    with torch.inference_mode():
        stepper.run([int(s) for s in seeds], {"level": level})
    assert all(m is not None for m in recorder.moments)
    return recorder.moments  # type: ignore[return-value]


def served(agent: InspectedAgent, moments: Sequence[Moment], probe: ProbeKind) -> torch.Tensor:
    """The probabilities ``[N, answers]`` the page's bars show at these moments (the probe's served transform)."""
    logits = torch.from_numpy(np.stack([m.logits[probe] for m in moments])).double()
    return agent.served_probabilities(logits, [m.level for m in moments], probe)


def failures(
    agent: InspectedAgent,
    moments: Sequence[Moment],
    probe: ProbeKind,
    top: int,
    look_up: Callable[[Moment], Moment] | None = None,
) -> list[dict[str, Any]]:
    """The ``top`` most confident wrong answers of ``probe`` as served, most confident first (``look_up``: where a
    moment's question and step must be read again, e.g. by replaying its episode)."""
    if not moments or top == 0:
        return []
    probs = served(agent, moments, probe)
    conf, answer = probs.max(-1)
    wrong = [i for i, m in enumerate(moments) if int(answer[i]) != m.truth]
    wrong.sort(key=lambda i: -float(conf[i]))
    out = []
    for i in wrong[:top]:
        m = moments[i] if look_up is None else look_up(moments[i])
        out.append(
            {
                "seed": m.seed,
                "level": m.level,
                "step": m.step,
                "question": m.question,
                "answer": agent.vocab.answers[int(answer[i])],
                "truth": agent.vocab.answers[m.truth],
                "confidence": round(float(conf[i]), 4),
                "p_truth": round(float(probs[i, m.truth]), 4),
                "recency": None if m.recency == NOT_SEEN else m.recency,
            }
        )
    return out


def _figures(confidence: torch.Tensor, hits: list[bool], bins: int) -> dict[str, Any]:
    c = calibration(confidence.tolist(), hits, bins)
    return {"ece": c["ece"], "reliability": c["bins"], "n": c["n"]}


def score(
    agent: InspectedAgent,
    moments: Sequence[Moment],
    probe: ProbeKind,
    cfg: AuditConfig,
    held_out: torch.Tensor | None = None,
    look_up: Callable[[Moment], Moment] | None = None,
) -> dict[str, Any]:
    """Per level and ``overall``: accuracy, calibration before (``T = 1`` over every answer) and after (as served;
    or ``held_out`` ``[N, answers]``, each moment's probabilities from a calibration fitted without it) and the
    accuracy by recency of ``probe``, and its confident wrong answers."""
    out: dict[str, Any] = {**agent.temperatures_for(probe).to_json()}
    if not moments:
        return out | {"failures": []}
    logits = torch.from_numpy(np.stack([m.logits[probe] for m in moments])).double()
    probs = served(agent, moments, probe)
    after = probs if held_out is None else held_out
    truth = torch.tensor([m.truth for m in moments])
    levels = np.asarray([m.level for m in moments])
    groups = {lv: levels == lv for lv in cfg.levels} | {"overall": np.ones(len(moments), bool)}
    t = agent.temperatures_for(probe)
    for name, rows in groups.items():
        if not rows.any():
            continue
        index = torch.from_numpy(np.flatnonzero(rows))
        hits = (probs[index].argmax(-1) == truth[index]).tolist()
        out[name] = {
            **summarise(hits),
            "calibration": {
                "temperature": round(t.of(name), 4) if name != "overall" else None,
                "before": _figures(
                    logits[index].softmax(-1).max(-1).values,
                    (logits[index].argmax(-1) == truth[index]).tolist(),
                    cfg.bins,
                ),
                "after": _figures(
                    after[index].max(-1).values, (after[index].argmax(-1) == truth[index]).tolist(), cfg.bins
                ),
            },
            "by_recency": by_recency(hits, [moments[i].recency for i in index.tolist()]),
        }
    out["failures"] = failures(agent, moments, probe, cfg.top, look_up)
    return out


def report(agent: InspectedAgent, moments: Sequence[Moment], cfg: AuditConfig, **info: Any) -> dict[str, Any]:
    """The audit's JSON (module docstring)."""
    per_level = {lv: sum(m.level == lv for m in moments) for lv in cfg.levels}
    return {
        "format": AUDIT_FORMAT,
        "agent": agent.name,
        "protocol": (
            "held-out rooms played as a session plays them (app.sessions.stepping.EpisodeStepper: the seed's room and "
            "level, the policy sampled with the room seed's generator); the episode's question answered at its last "
            "action's frame (step L - 1) with the served probabilities (InspectedAgent.served_probabilities: the "
            "softmax of the answer logits over the level's temperature, over the level's answers where it masks)"
        ),
        "config": asdict(cfg),
        "blocks": {lv: AUDIT_BLOCK + LEVELS.index(lv) for lv in cfg.levels},
        "episodes_per_level": per_level,
        "complete": all(n >= cfg.episodes for n in per_level.values()),
        **info,
        "probes": {k: score(agent, moments, k, cfg) for k in agent.probe_kinds},
    }


def save_logits(path: Path, agent: InspectedAgent, moments: Sequence[Moment]) -> None:
    """Every moment's logits per probe with its level, truth, recency and seed (for refitting offline)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {
        "levels": np.asarray([m.level for m in moments]),
        "truth": np.asarray([m.truth for m in moments], np.int64),
        "recency": np.asarray([m.recency for m in moments], np.int64),
        "seeds": np.asarray([m.seed for m in moments], np.int64),
        "steps": np.asarray([m.step for m in moments], np.int64),
        "questions": np.asarray([m.question for m in moments]),
        "answers": np.asarray(agent.vocab.answers),
    }
    for k in agent.probe_kinds:
        arrays[f"logits_{k}"] = np.stack([m.logits[k] for m in moments]) if moments else np.zeros((0, 0), np.float32)
    tmp = path.with_name(f".{path.stem}.tmp.npz")  # a reader never sees half a file
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def _write(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def audit(
    checkpoint: str | Path, cfg: AuditConfig, out: Path | None = None, logits_path: Path | None = None
) -> dict[str, Any]:
    """Play the audit (module docstring), writing ``out`` (and ``logits_path``) as it goes; returns the report."""
    agent = checkpoint_agent(checkpoint)
    seeds = {lv: eval_seeds(cfg.seed, AUDIT_BLOCK + LEVELS.index(lv), cfg.episodes) for lv in cfg.levels}
    # The rooms a session builds (app.sessions.stepping.EpisodeStepper), tracking visibility for the recency.
    env_config = replace(agent.env_config, track_visibility=True)
    envs = [QuestionWrapper(RoomEnv(env_config), qcfg=agent.qcfg) for _ in range(min(cfg.batch_size, cfg.episodes))]
    moments: list[Moment] = []
    start = last_write = time.monotonic()
    stop = {"asked": False}
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.update(asked=True))

    commit = _commit()  # the code that plays the episodes: HEAD when the audit starts

    def flush() -> dict[str, Any]:
        data = report(agent, moments, cfg, seconds=round(time.monotonic() - start, 1), commit=commit)
        if out is not None:
            _write(out, data)
        if logits_path is not None:
            save_logits(logits_path, agent, moments)
        return data

    try:
        with tqdm(total=cfg.episodes * len(cfg.levels), desc="audit", unit="episode", file=sys.stderr) as bar:
            for first in range(0, cfg.episodes, len(envs)):
                for lv in cfg.levels:
                    moments += play_moments(agent, envs, seeds[lv][first : first + len(envs)], lv)
                    bar.update(len(seeds[lv][first : first + len(envs)]))
                now = time.monotonic()
                if stop["asked"] or (cfg.minutes and now - start > 60 * cfg.minutes):
                    break
                if now - last_write > cfg.write_every:
                    flush()
                    last_write = now
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        for env in envs:
            env.close()
    return flush()


def _commit() -> str | None:
    import subprocess

    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True, timeout=5
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def format_table(data: dict[str, Any]) -> str:
    """Per probe and level: n, accuracy, ECE before and after."""
    lines = []
    for name, r in data["probes"].items():
        lines.append(f"== {data['agent']} {name} (pooled T {r['temperature']})")
        lines.append(f"{'level':<18} {'n':>6} {'accuracy':>8} {'ECE T=1':>8} {'ECE T':>8}")
        for lv in (*data["config"]["levels"], "overall"):
            if lv in r:
                c = r[lv]["calibration"]
                lines.append(
                    f"{lv:<18} {r[lv]['n']:>6} {r[lv]['accuracy']:>8.3f} {c['before']['ece']:>8} {c['after']['ece']:>8}"
                )
    lines.append(f"{data['seconds']} s, complete: {data['complete']}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="python -m app.audit", description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", required=True, help="checkpoint folder (an exported agent)")
    config_arguments(parser, AuditConfig)
    parser.add_argument("--out", type=Path, help=f"where to write the audit (beside the checkpoint: {AUDIT_FILE})")
    parser.add_argument("--save-logits", type=Path, help="also keep every answer logit here (.npz)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", action="store_true", help="print the JSON (default: a table)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    data = audit(args.checkpoint, replace_arguments(AuditConfig(), args), args.out, args.save_logits)
    print(json.dumps(data, indent=1) if args.json else format_table(data))
    return data


if __name__ == "__main__":
    main()

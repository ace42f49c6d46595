"""agents.evaluate and agents.probe calibrate score the probabilities the app serves (agents.probing.served).

A probe whose calibration records ``"answer_mask": "level"`` is served over each level's own answers: the
evaluation's and the calibration's "after" figures must then be the ECE of the app's own bars
(``app.agent.InspectedAgent``) on the very same states and questions, and a checkpoint that does not mask must be
scored as before (softmax(logits / T) over the whole vocabulary).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from agents.checkpoint import load_checkpoint
from agents.nets import CoreState
from agents.probing import calibrate as calibrate_module
from agents.probing import evaluate
from agents.probing.calibrate import CalibrateConfig, calibrate
from agents.probing.served import LevelAnswers, served_probabilities
from agents.probing.stats import calibration
from agents.probing.temperature import Temperatures, online_temperatures, write_online_temperature
from agents.rollout import Rollout
from app.agent import checkpoint_agent
from app.recalibrate import fit_level

pytestmark = pytest.mark.usefixtures("one_thread")
LEVELS = ("color", "count_shape")
MASKED = Temperatures(1.3, {"color": 2.0, "count_shape": 0.5}, answer_mask=True)


def recorded(monkeypatch: pytest.MonkeyPatch, module) -> list[tuple[str, Rollout]]:
    """Every block ``module.play_level`` plays, as ``(level, rollout)`` in order."""
    blocks: list[tuple[str, Rollout]] = []
    play = module.play_level

    def play_and_keep(model, envs, level, seeds, policy, bar=None):
        done = play(model, envs, level, seeds, policy, bar)
        blocks.append((level, done))
        return done

    monkeypatch.setattr(module, "play_level", play_and_keep)
    return blocks


def app_figures(agent, done: Rollout, probe: str = "online") -> tuple[dict, float]:
    """The calibration of the app's bars (``InspectedAgent.answer_probabilities``, one episode's state and question
    at a time, the level read from the question's text as the page does) and their top answer's accuracy."""
    conf, hits = [], []
    state = done.state
    for i in range(len(done.seeds)):
        one = CoreState(state.h[:, i : i + 1], state.c[:, i : i + 1])
        p = agent.answer_probabilities(one, done.questions[i : i + 1].numpy(), probe)[0]
        truth = agent.vocab.answers.index(agent.vocab.entries[int(done.answer_ids[i])])
        conf.append(float(p.max()))
        hits.append(int(p.argmax()) == truth)
    return calibration(conf, hits), sum(hits) / len(hits)


def test_a_masked_probes_evaluation_is_the_ece_of_the_apps_bars(run_dir: Path, monkeypatch) -> None:
    folder = load_checkpoint(run_dir).folder
    write_online_temperature(folder, MASKED, {})
    blocks = recorded(monkeypatch, evaluate)
    result = evaluate.evaluate(run_dir, 6, seed=0, levels=LEVELS, batch_size=6)
    assert result["answer_mask"] == "level" and result["temperatures"] == MASKED.levels
    agent = checkpoint_agent(run_dir)
    assert agent.temperatures == MASKED  # the app serves what the evaluation scored
    for level, done in blocks[: len(LEVELS)]:  # the levels' blocks (then the compositional split's)
        served, accuracy = app_figures(agent, done)
        after = result[level]["calibration"]["after"]
        assert after["ece"] == pytest.approx(served["ece"], abs=1e-4)
        assert after["reliability"] == served["bins"] and after["n"] == served["n"] == 6
        assert result[level]["served_accuracy"]["accuracy"] == pytest.approx(accuracy)
        # what it reported before: softmax(logits / T) over the whole vocabulary, which the page does not show
        logits = evaluate.answer_logits(agent.probe, done).double()
        unmasked = calibration(
            (logits / MASKED.of(level)).softmax(-1).max(-1).values.tolist(),
            (logits.argmax(-1) == done.answer_ids).tolist(),
        )
        assert abs(unmasked["ece"] - after["ece"]) > 0.01
        # "before" stays T = 1 over the vocabulary
        assert result[level]["calibration"]["before"]["ece"] == pytest.approx(
            calibration(logits.softmax(-1).max(-1).values.tolist(), (logits.argmax(-1) == done.answer_ids).tolist())[
                "ece"
            ],
            abs=1e-4,
        )
    assert result["overall"]["calibration"]["after"]["n"] == 6 * len(LEVELS)


def test_an_unmasked_checkpoint_is_scored_as_before(run_dir: Path, monkeypatch) -> None:
    folder = load_checkpoint(run_dir).folder
    unmasked = Temperatures(1.3, {"color": 2.0, "count_shape": 0.5})
    write_online_temperature(folder, unmasked, {})
    blocks = recorded(monkeypatch, evaluate)
    result = evaluate.evaluate(run_dir, 6, seed=0, levels=LEVELS, batch_size=6)
    assert "answer_mask" not in result
    agent = checkpoint_agent(run_dir)
    for level, done in blocks[: len(LEVELS)]:
        assert "served_accuracy" not in result[level]
        logits = evaluate.answer_logits(agent.probe, done).double()
        expected = calibration(
            (logits / unmasked.of(level)).softmax(-1).max(-1).values.tolist(),
            (logits.argmax(-1) == done.answer_ids).tolist(),
        )
        after = result[level]["calibration"]["after"]
        assert after["ece"] == expected["ece"] and after["reliability"] == expected["bins"]


def test_calibrate_fits_over_each_levels_answers_and_checks_the_served_bars(run_dir: Path, monkeypatch) -> None:
    monkeypatch.setattr(calibrate_module, "MIN_LEVEL_PAIRS", 4)  # a level's own T from 4 pairs, for a fast test
    blocks = recorded(monkeypatch, calibrate_module)
    cfg = CalibrateConfig(episodes=5, check_episodes=5, levels=LEVELS, batch_size=5, probes=("online",))
    report = calibrate(run_dir, replace(cfg, answer_mask=True))
    r = report["probes"]["online"]
    assert r["answer_mask"] == "level" and set(r["temperatures"]) == set(LEVELS)
    folder = load_checkpoint(run_dir).folder
    written = online_temperatures(folder)
    assert written.answer_mask and written.levels == pytest.approx(r["temperatures"], abs=1e-4)
    agent = checkpoint_agent(run_dir)
    answers = LevelAnswers.for_env(agent.env_config)
    fit_blocks, check_blocks = blocks[: len(LEVELS)], blocks[len(LEVELS) :]
    for level, done in fit_blocks:  # each level's T is app.recalibrate's fit on the same pairs
        logits, truth = answers.answer_logits(evaluate.answer_logits(agent.probe, done).double(), done.answer_ids)
        assert r["temperatures"][level] == pytest.approx(fit_level(agent, logits, truth, level), rel=1e-3)
    for level, done in check_blocks:  # the check's "after" is the ECE of the app's bars at the written T
        served, _ = app_figures(agent, done)
        assert r["check"][level]["after"]["ece"] == pytest.approx(served["ece"], abs=2e-4)
        assert r["check"][level]["after"]["n"] == 5
    # NLL after the masked fit is the served one and no worse than one pooled T over the levels' answers
    assert r["fit"]["nll_after"] <= r["fit"]["nll_pooled_t"] + 1e-4
    # without the option the fit is over the vocabulary, as before, and no mask is written
    plain = calibrate(run_dir, cfg)["probes"]["online"]
    assert "answer_mask" not in plain and not online_temperatures(folder).answer_mask


def test_served_probabilities_mask_only_where_the_temperatures_say_so() -> None:
    from env.config import preset

    answers = LevelAnswers.for_env(preset("cpu"))
    logits = torch.randn(2, len(answers.vocab.answers), dtype=torch.float64)
    levels = ["count_shape", None]
    p = served_probabilities(logits, levels, MASKED, answers)
    assert (p[0][~answers.allowed("count_shape")] == 0).all() and p[0].sum() == pytest.approx(1.0)
    assert int(answers.allowed("count_shape").sum()) < len(answers.vocab.answers)
    assert torch.allclose(p[1], (logits[1] / MASKED.default).softmax(-1))  # no template: every answer
    plain = served_probabilities(logits, levels, replace(MASKED, answer_mask=False), answers)
    assert torch.allclose(plain[0], (logits[0] / 0.5).softmax(-1))
    with pytest.raises(ValueError, match="levels"):
        served_probabilities(logits, ["color"], MASKED, answers)

"""The learner's auxiliary losses: CPC|A, SimCore and the online QA probe, wired into training."""

from __future__ import annotations

import multiprocessing
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from agents.auxiliary import (
    CpcAuxLoss,
    ProbeAuxLoss,
    SimCoreAuxLoss,
    gather_states,
    make_auxiliary_losses,
    sample_steps,
)
from agents.checkpoint import TrainingCounters, load_checkpoint, restore, save_checkpoint
from agents.config import AGENT_KINDS, DERIVED_FIELDS, TrainConfig, preset
from agents.nets import LSTMAgent, make_agent
from agents.training.learner import compute_losses, learn_step, make_optimizer
from agents.training.train import build_run, parse_args
from agents.training.train import run as train
from tests.agents.helpers import SMALL_UPDATES, TINY_NET, B, T, metrics_lines, random_batch, small_config

UPDATES = SMALL_UPDATES
VOCAB = 150
STOP_GRADIENT_KINDS = ("lstm", "question_only", "cpca", "simcore")


pytestmark = pytest.mark.usefixtures("one_thread")


def question_batch(seed: int = 0):
    """test_train's random batch with real-looking questions and answers (one episode ends at slot 3 of column 0)."""
    gen = torch.Generator().manual_seed(seed)
    batch = random_batch(seed=seed)
    return batch._replace(
        question=torch.randint(1, VOCAB, batch.question.shape, generator=gen),
        answer_id=torch.randint(0, VOCAB, batch.answer_id.shape, generator=gen),
    )


def build(agent: str, **overrides) -> tuple[TrainConfig, LSTMAgent, list]:
    cfg = replace(small_config(agent), **overrides)
    torch.manual_seed(0)
    model = make_agent(agent, cfg.net, 36, 48)
    return cfg, model, make_auxiliary_losses(cfg, model)


def replay(model: LSTMAgent, batch):
    return model(batch.rgb, batch.prev_action, batch.prev_reward, batch.notdone, batch.initial_state)


# ----------------------------------------------------------------------------- config
def test_heads_follow_the_network_the_room_and_the_kind() -> None:
    cfg = small_config("cpca")
    assert (cfg.simulation.layers, cfg.simulation.hidden) == (TINY_NET.lstm_layers, TINY_NET.lstm_size)
    assert (cfg.cpca.state_dim, cfg.cpca.embedding_dim) == (TINY_NET.lstm_size, TINY_NET.embedding_size)
    assert (cfg.simcore.frame_height, cfg.simcore.frame_width) == (36, 48)
    assert (cfg.probe.decoder_layers, cfg.probe.decoder_hidden, cfg.probe.vocab_size) == (2, 8, VOCAB)
    assert cfg.probe.stop_gradient and not small_config("nosg").probe.stop_gradient
    assert preset("paper").simcore.frame_width == 96 and preset("paper").simulation.overshoot == 16
    with pytest.raises(ValueError, match="nosg"):
        replace(cfg, agent="nosg", questions=False)
    parsed, _ = parse_args(["--agent", "simcore", "--simcore.hidden_channels", "8", "--auxiliary.qa_cost", "0.5"])
    assert parsed.simcore.hidden_channels == 8 and parsed.auxiliary.qa_cost == 0.5
    for name in DERIVED_FIELDS:  # derived fields have no flag
        with pytest.raises(SystemExit):
            parse_args([f"--{name}", "1"])


@pytest.mark.parametrize("agent", AGENT_KINDS)
def test_every_parameter_is_in_the_optimizer_once(agent: str) -> None:
    cfg, model, aux = build(agent)
    heads = {"cpca": [CpcAuxLoss], "simcore": [SimCoreAuxLoss]}.get(agent, [])
    assert [type(a) for a in aux] == [*heads, ProbeAuxLoss]
    optimizer = make_optimizer(model, aux, cfg.impala)
    groups = {g["name"]: [id(p) for p in g["params"]] for g in optimizer.param_groups}
    agent_side = [id(p) for p in model.parameters()] + [id(p) for a in aux[:-1] for p in a.parameters()]
    probe = [id(p) for p in aux[-1].parameters()]
    if agent == "nosg":  # the oracle's probe trains the agent, its own parameters at the cpu preset's probe rate
        assert groups == {"agent": agent_side, "qa": probe}
        same_rate = replace(cfg, auxiliary=replace(cfg.auxiliary, qa_learning_rate=None))
        one = make_optimizer(model, make_auxiliary_losses(same_rate, model), cfg.impala).param_groups
        assert [(g["name"], len(g["params"])) for g in one] == [("agent", len(agent_side) + len(probe))]
    else:
        assert groups == {"agent": agent_side, "observers": probe}
    assert not make_auxiliary_losses(replace(cfg, agent="lstm", questions=False), model)


# ----------------------------------------------------------------------------- the losses
def test_cpca_and_simcore_losses_are_weighted_means_per_frame() -> None:
    batch = question_batch()
    for agent, name, mean in (("cpca", "cpca_loss", "cpca_bce"), ("simcore", "simcore_loss", None)):
        cfg, model, aux = build(agent)
        head = aux[0]
        head.cost = 2.5
        out = head(batch, replay(model, batch))
        if mean is None:  # GECO's Lagrangian over 1 + lambda
            lam = float(out.metrics["simcore_lambda"])
            expected = float(out.metrics["simcore_geco_loss"]) / (1 + lam)
        else:
            expected = float(out.metrics[mean])
            assert 0.0 <= float(out.metrics["cpca_accuracy"]) <= 1.0
        assert float(out.losses[name].detach()) == pytest.approx(2.5 * T * B * expected, rel=1e-5)
    head.normalise = False
    out = head(batch, replay(model, batch))
    geco = float(out.metrics["simcore_geco_loss"])
    assert float(out.losses["simcore_loss"].detach()) == pytest.approx(2.5 * T * B * geco)


def test_predictive_losses_train_the_encoder_and_core() -> None:
    batch = question_batch()
    for agent in ("cpca", "simcore"):
        _, model, aux = build(agent)
        sum(aux[0](batch, replay(model, batch)).losses.values()).backward()
        for name, p in model.named_parameters():
            if name.startswith(("encoder", "core")):
                assert p.grad is not None and p.grad.abs().sum() > 0, (agent, name)
        assert all(p.grad is not None for p in aux[0].parameters())


def test_sample_steps_are_distinct_and_in_range() -> None:
    torch.manual_seed(0)
    chosen = sample_steps(10, 5, 4)
    assert chosen.shape == (4, 5) and chosen.min() >= 0 and chosen.max() <= 9
    assert all(len(set(chosen[:, b].tolist())) == 4 for b in range(5))
    assert torch.equal(sample_steps(10, 2, 50), torch.arange(10).unsqueeze(1).expand(10, 2))
    x = torch.randn(10, 2, 5, 3)  # [T, layers, B, hidden]
    assert torch.equal(gather_states(x, chosen)[1, :, 3], x[chosen[1, 3], :, 3])


def test_sample_steps_draw_preferred_steps_first() -> None:
    torch.manual_seed(0)
    prefer = torch.zeros(10, 3, dtype=torch.bool)
    prefer[[2, 5, 7], 0] = True  # fewer preferred steps than the draw: all of them, then others
    prefer[1:9, 1] = True  # more: only preferred ones
    chosen = sample_steps(10, 3, 4, prefer=prefer)
    assert {2, 5, 7} <= set(chosen[:, 0].tolist()) and len(set(chosen[:, 0].tolist())) == 4
    assert bool(prefer[chosen[:, 1], 1].all())
    assert len(set(chosen[:, 2].tolist())) == 4  # none preferred: uniform as before


def test_the_probe_is_asked_only_where_the_question_was_seen() -> None:
    cfg, model, aux = build("lstm")
    probe_loss = aux[-1]
    batch = question_batch()
    seen = torch.zeros(T + 1, B, dtype=torch.bool)
    seen[T // 2 :, 1:] = True  # column 0 never sees its objects; the others from half-way
    batch = batch._replace(question_seen=seen)
    output = replay(model, batch)
    torch.manual_seed(1)
    out = probe_loss(batch, output)
    torch.manual_seed(1)  # the same draw, recomputed by hand: only the seen steps are asked
    chosen = sample_steps(T, B, cfg.auxiliary.qa_steps_per_trajectory, prefer=seen[:-1])
    h, c = output.states
    pairs = [(int(chosen[s, b]), b) for s in range(chosen.shape[0]) for b in range(B)]
    asked = [(t, b) for t, b in pairs if seen[t, b]]
    assert asked and all(b != 0 and t >= T // 2 for t, b in asked)
    logits = torch.stack([probe_loss.probe((h[t, :, b : b + 1], c[t, :, b : b + 1]), batch.question[t, b : b + 1])[0]
                          for t, b in asked])  # fmt: skip
    answers = torch.tensor([int(batch.answer_id[t, b]) for t, b in asked])
    expected = torch.nn.functional.cross_entropy(logits, answers).detach()
    torch.testing.assert_close(out.metrics["qa_cross_entropy"], expected, rtol=1e-5, atol=1e-6)
    assert float(out.metrics["qa_seen_share"]) == pytest.approx(len(asked) / len(pairs))
    nothing = batch._replace(question_seen=torch.zeros_like(seen))  # nothing seen anywhere: no loss, no gradient
    loss = probe_loss(nothing, replay(model, nothing)).losses["qa_loss"]
    loss.backward()
    assert float(loss.detach()) == 0.0 and all(p.grad is None or not p.grad.any() for p in probe_loss.parameters())


def test_probe_loss_at_sampled_steps_and_accuracy_at_the_last_step() -> None:
    cfg, model, aux = build("lstm")
    probe_loss = aux[-1]
    batch = question_batch()
    output = replay(model, batch)
    torch.manual_seed(1)
    out = probe_loss(batch, output)
    torch.manual_seed(1)  # the same draw, recomputed by hand
    chosen = sample_steps(T, B, cfg.auxiliary.qa_steps_per_trajectory)
    h, c = output.states
    logits = torch.stack(
        [probe_loss.probe((h[t, :, b : b + 1], c[t, :, b : b + 1]), batch.question[t, b : b + 1])[0]
         for t, b in ((int(chosen[s, b]), b) for s in range(chosen.shape[0]) for b in range(B))]
    )  # fmt: skip
    answers = torch.tensor([int(batch.answer_id[chosen[s, b], b]) for s in range(chosen.shape[0]) for b in range(B)])
    expected = torch.nn.functional.cross_entropy(logits, answers).detach()
    torch.testing.assert_close(out.metrics["qa_cross_entropy"], expected, rtol=1e-5, atol=1e-6)
    weighted = cfg.auxiliary.qa_cost * T * B * float(expected)
    assert float(out.losses["qa_loss"].detach()) == pytest.approx(weighted, rel=1e-5)
    # notdone[4, 0] is False: slot 3 ends column 0's episode, the only episode that ends in the batch.
    assert out.metrics["qa_answers"] == 1.0
    last = probe_loss.probe((h[3, :, 0:1], c[3, :, 0:1]), batch.question[3, 0:1])
    assert float(out.metrics["qa_accuracy"]) == float(last.argmax(-1) == batch.answer_id[3, 0])
    no_end = batch._replace(notdone=torch.ones_like(batch.notdone))
    assert "qa_accuracy" not in probe_loss(no_end, replay(model, no_end)).metrics


def test_extra_questions_are_asked_of_each_sampled_state() -> None:
    """The many-questions mode: every state drawn for it answers its episode's K extra questions, and the
    cross-entropy is the mean over all questions asked (the episode's own, then the extra ones)."""
    cfg, model, aux = build("lstm")
    probe_loss, k = aux[-1], 3
    gen = torch.Generator().manual_seed(5)
    batch = question_batch()
    extra_answers = torch.randint(0, VOCAB, (T + 1, B, k), generator=gen)
    extra_answers[:, 1, 2] = -1  # an unfilled slot is never asked
    batch = batch._replace(
        extra_question=torch.randint(1, VOCAB, (T + 1, B, k, 15), generator=gen), extra_answer_id=extra_answers
    )
    output = replay(model, batch)
    torch.manual_seed(1)
    out = probe_loss(batch, output)
    torch.manual_seed(1)  # the same two draws, recomputed by hand
    chosen = sample_steps(T, B, cfg.auxiliary.qa_steps_per_trajectory)
    extra_steps = sample_steps(T, B, cfg.auxiliary.qa_extra_steps_per_trajectory)
    h, c = output.states

    def ask(t: int, b: int, question: torch.Tensor) -> torch.Tensor:
        return probe_loss.probe((h[t, :, b : b + 1], c[t, :, b : b + 1]), question[None])[0]

    rows = [(ask(t, b, batch.question[t, b]), int(batch.answer_id[t, b])) for t, b in
            ((int(chosen[s, b]), b) for s in range(chosen.shape[0]) for b in range(B))]  # fmt: skip
    extra = [(ask(t, b, batch.extra_question[t, b, j]), int(extra_answers[t, b, j]))
             for t, b in ((int(extra_steps[s, b]), b) for s in range(extra_steps.shape[0]) for b in range(B))
             for j in range(k) if extra_answers[t, b, j] >= 0]  # fmt: skip
    assert len(extra) == extra_steps.shape[0] * (B * k - 1)
    logits = torch.stack([r[0] for r in rows + extra])
    answers = torch.tensor([r[1] for r in rows + extra])
    expected = torch.nn.functional.cross_entropy(logits, answers).detach()
    torch.testing.assert_close(out.metrics["qa_cross_entropy"], expected, rtol=1e-5, atol=1e-6)
    hits = [float(r[0].argmax() == r[1]) for r in extra]
    assert float(out.metrics["qa_extra_accuracy"]) == pytest.approx(sum(hits) / len(hits))
    assert out.metrics["qa_answers"] == 1.0  # the paper's accuracy still reads the episode's own question
    unseen = torch.ones(T + 1, B, k, dtype=torch.bool)
    unseen[:, 0, :] = False  # column 0's extra questions were never seen: not asked
    torch.manual_seed(1)
    masked = probe_loss(batch._replace(extra_question_seen=unseen), output)
    kept = [r for r, (t, b) in zip(extra, [(int(extra_steps[s, b]), b) for s in range(extra_steps.shape[0])
            for b in range(B) for j in range(k) if extra_answers[int(extra_steps[s, b]), b, j] >= 0], strict=True)
            if b != 0]  # fmt: skip
    hits = [float(r[0].argmax() == r[1]) for r in kept]
    assert float(masked.metrics["qa_extra_accuracy"]) == pytest.approx(sum(hits) / len(hits))


def test_extra_questions_train_the_agent_only_without_stop_gradient() -> None:
    for agent in ("lstm", "nosg"):
        _, model, aux = build(agent)
        batch = question_batch()
        k = 2
        batch = batch._replace(
            answer_id=torch.full_like(batch.answer_id, -1),  # only the extra questions are asked
            extra_question=torch.randint(1, VOCAB, (T + 1, B, k, 15)),
            extra_answer_id=torch.randint(0, VOCAB, (T + 1, B, k)),
        )
        sum(aux[-1](batch, replay(model, batch)).losses.values()).backward()
        core = [p.grad for n, p in model.named_parameters() if n.startswith("core")]
        reached = any(g is not None and torch.count_nonzero(g) > 0 for g in core)
        assert reached == (agent == "nosg"), agent


def test_the_probes_own_learning_rate_gets_its_own_adam_group() -> None:
    for agent, names in (("lstm", ["agent", "observers"]), ("nosg", ["agent", "qa"])):
        cfg, model, aux = build(agent)
        cfg = replace(cfg, auxiliary=replace(cfg.auxiliary, qa_learning_rate=2e-3))
        aux = make_auxiliary_losses(cfg, model)
        groups = make_optimizer(model, aux, cfg.impala).param_groups
        assert [g["name"] for g in groups] == names
        assert groups[0]["lr"] == cfg.impala.learning_rate and groups[1]["lr"] == 2e-3
        assert {id(p) for p in groups[1]["params"]} == {id(p) for p in aux[-1].parameters()}
        metrics = learn_step(model, aux, make_optimizer(model, aux, cfg.impala), question_batch(), cfg.impala)
        assert f"grad_norm/{names[1]}" in metrics
    unset = make_optimizer(model, make_auxiliary_losses(replace(cfg, agent="nosg"), model), cfg.impala)
    assert [g["name"] for g in unset.param_groups] == ["agent", "qa"]  # cfg still sets 2e-3
    with pytest.raises(ValueError, match="qa_learning_rate"):
        replace(cfg.auxiliary, qa_learning_rate=0.0)


@pytest.mark.parametrize("agent", [*STOP_GRADIENT_KINDS, "nosg"])
def test_qa_loss_alone_reaches_the_agent_only_without_stop_gradient(agent: str) -> None:
    _, model, aux = build(agent)
    probe_loss = aux[-1]
    batch = question_batch()
    sum(probe_loss(batch, replay(model, batch)).losses.values()).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in probe_loss.parameters())
    for a in aux[:-1]:  # the predictive heads are not in the QA loss's graph at all
        assert all(p.grad is None for p in a.parameters())
    for name, p in model.named_parameters():
        if agent != "nosg":
            assert p.grad is None or torch.count_nonzero(p.grad) == 0, name
        elif name.startswith(("encoder", "core")):
            assert p.grad is not None and torch.count_nonzero(p.grad) > 0, name
    assert probe_loss.trains_agent == (agent == "nosg")


def test_the_probe_does_not_change_the_agents_updates_even_through_the_clip() -> None:
    """An observer has its own clip: the LSTM agent trains bit-identically with and without its probe."""
    cfg, model, aux = build("lstm")
    impala = replace(cfg.impala, grad_norm_clip=0.05)  # small enough that every update is clipped
    _, alone, _ = build("lstm")
    probed_opt, alone_opt = make_optimizer(model, aux, impala), make_optimizer(alone, [], impala)
    for seed in range(3):
        batch = question_batch(seed)
        metrics = learn_step(model, aux, probed_opt, batch, impala)
        learn_step(alone, [], alone_opt, batch, impala)
        assert metrics["grad_norm"] > impala.grad_norm_clip and metrics["grad_norm/observers"] > 0
    for (name, a), (_, b) in zip(model.state_dict().items(), alone.state_dict().items(), strict=True):
        assert torch.equal(a, b), name


def test_learn_step_logs_the_heads_metrics() -> None:
    cfg, model, aux = build("simcore")
    losses = compute_losses(model, aux, question_batch(), cfg.impala)
    for key in ("simcore_err", "simcore_kl", "simcore_lambda", "qa_cross_entropy", "qa_accuracy", "qa_answers"):
        assert not losses[key].requires_grad, key  # metrics: logged, never differentiated
    impala = cfg.impala
    total = losses["pg_loss"] + impala.baseline_cost * losses["baseline_loss"]
    total = total + impala.entropy_cost * losses["entropy_loss"] + losses["aux/simcore_loss"] + losses["aux/qa_loss"]
    torch.testing.assert_close(losses["total_loss"], total)


# ----------------------------------------------------------------------------- checkpoints
def test_resume_continues_simcore_bit_exactly(tmp_path: Path) -> None:
    cfg, model, aux = build("simcore")
    optimizer = make_optimizer(model, aux, cfg.impala)
    for seed in range(2):
        learn_step(model, aux, optimizer, question_batch(seed), cfg.impala)
    geco = aux[0].simcore
    assert int(geco.geco_updates) == 2 and float(geco.geco_log_multiplier) != 0.0
    folder = save_checkpoint(tmp_path, cfg, {}, model, optimizer, aux, TrainingCounters(updates=2))
    learn_step(model, aux, optimizer, question_batch(5), cfg.impala)  # the run that was never interrupted

    torch.manual_seed(123)  # another process: other weights, fresh GECO, no Adam state
    fresh = make_agent("simcore", cfg.net, 36, 48)
    fresh_aux = make_auxiliary_losses(cfg, fresh)
    fresh_optimizer = make_optimizer(fresh, fresh_aux, cfg.impala)
    restore(load_checkpoint(folder), fresh, fresh_optimizer, fresh_aux)
    learn_step(fresh, fresh_aux, fresh_optimizer, question_batch(5), cfg.impala)
    for live, restored in ((model, fresh), *zip(aux, fresh_aux, strict=True)):
        for (name, a), (_, b) in zip(live.state_dict().items(), restored.state_dict().items(), strict=True):
            assert torch.equal(a, b), name  # GECO's buffers included


# ----------------------------------------------------------------------------- the entry point
@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory: pytest.TempPathFactory):
    """``run(kind)`` -> (run folder, summary) of a few-update training run, each run once per module."""
    done: dict[str, tuple[Path, dict]] = {}

    def run(agent: str) -> tuple[Path, dict]:
        if agent not in done:
            out = tmp_path_factory.mktemp(agent)
            cfg = small_config(agent, out)
            if agent == "nosg":  # the oracle's run also takes the many-questions mode end to end
                cfg = replace(cfg, auxiliary=replace(cfg.auxiliary, qa_extra_questions=4))
            done[agent] = (out, train(cfg))
        return done[agent]

    return run


HEAD_METRICS = {
    "cpca": ("aux/cpca_loss", "cpca_accuracy", "cpca_bce"),
    "simcore": ("aux/simcore_loss", "simcore_err", "simcore_kl", "simcore_lambda"),
    "nosg": ("qa_extra_accuracy",),
}


@pytest.mark.parametrize("agent", ["cpca", "simcore", "nosg"])
def test_main_smoke_run(smoke_runs, agent: str) -> None:
    out, summary = smoke_runs(agent)
    assert summary["updates"] == UPDATES and summary["frames"] == UPDATES * T * B and summary["agent"] == agent
    lines = metrics_lines(out)
    assert [line["updates"] for line in lines] == list(range(1, UPDATES + 1))
    for key in ("total_loss", "aux/qa_loss", "qa_cross_entropy", *HEAD_METRICS[agent]):
        assert all(torch.isfinite(torch.tensor(line[key])) for line in lines), key
    assert all(("grad_norm/observers" in line) == (agent != "nosg") for line in lines)
    checkpoint = load_checkpoint(summary["checkpoint"])
    assert len(checkpoint.aux_states) == (1 if agent == "nosg" else 2)
    assert multiprocessing.active_children() == []


def test_resume_restores_geco_state(smoke_runs) -> None:
    out, summary = smoke_runs("simcore")
    saved = load_checkpoint(summary["checkpoint"]).aux_states[0]
    assert int(saved["simcore.geco_updates"]) == UPDATES
    state = build_run(small_config("simcore", out, updates=UPDATES + 1), resume=True)
    restored = state.aux_losses[0].state_dict()
    assert sorted(restored) == sorted(saved)
    assert all(torch.equal(restored[k], saved[k]) for k in saved)
    assert float(restored["simcore.geco_log_multiplier"]) != 0.0  # moved from lambda_init = 1

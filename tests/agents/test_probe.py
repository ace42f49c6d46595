"""The QA probe: shapes, stop-gradient, padding invariance, its loss, and that it can read a state."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from agents.probe import ProbeConfig, QAProbe, QuestionEncoder, qa_accuracy, qa_loss
from env.questions.vocab import MAX_QUESTION_TOKENS, vocabulary

pytestmark = pytest.mark.usefixtures("one_thread")


LAYERS, HIDDEN = 2, 16


def small_config(**overrides) -> ProbeConfig:
    base = dict(decoder_hidden=HIDDEN, decoding_steps=3, mlp_hidden=(32,), question_hidden=16, word_dim=8)
    return ProbeConfig(**{**base, **overrides})


def random_questions(*lead: int, vocab: int, generator: torch.Generator) -> torch.Tensor:
    """Ids ``[*lead, 15]``: 1-15 real tokens, then padding."""
    ids = torch.randint(1, vocab, (*lead, MAX_QUESTION_TOKENS), generator=generator)
    lengths = torch.randint(1, MAX_QUESTION_TOKENS + 1, lead, generator=generator)
    return ids * (torch.arange(MAX_QUESTION_TOKENS) < lengths.unsqueeze(-1))


def test_default_config_follows_vocabulary_and_paper():
    cfg = ProbeConfig()
    assert cfg.vocab_size == len(vocabulary()) and cfg.pad_id == 0 and cfg.max_question_tokens == 15
    assert (cfg.word_dim, cfg.question_hidden, cfg.decoder_layers, cfg.decoder_hidden) == (32, 64, 2, 256)
    assert cfg.decoding_steps == 12 and cfg.mlp_hidden == (256, 256) and cfg.stop_gradient
    question = torch.from_numpy(vocabulary().encode("what is the color of the chair"))
    h = torch.zeros(2, 1, 256)
    assert QAProbe(cfg)((h, h), question[None]).shape == (1, cfg.vocab_size)


@pytest.mark.parametrize("timed_questions", [False, True])
def test_shapes_for_a_step_and_an_unroll(timed_questions: bool):
    cfg = small_config()
    probe = QAProbe(cfg)
    g = torch.Generator().manual_seed(0)
    steps, batch = 5, 3
    h, c = torch.randn(LAYERS, batch, HIDDEN), torch.randn(LAYERS, batch, HIDDEN)
    questions = random_questions(batch, vocab=cfg.vocab_size, generator=g)
    assert probe((h, c), questions).shape == (batch, cfg.vocab_size)
    ht, ct = torch.randn(steps, LAYERS, batch, HIDDEN), torch.randn(steps, LAYERS, batch, HIDDEN)
    timed = questions.expand(steps, -1, -1) if timed_questions else questions
    logits = probe((ht, ct), timed)
    assert logits.shape == (steps, batch, cfg.vocab_size)
    # The unroll is the same as probing each step on its own.
    torch.testing.assert_close(logits[2], probe((ht[2], ct[2]), questions))


def test_mismatched_state_is_a_clear_error():
    probe = QAProbe(small_config())
    h = torch.zeros(1, 2, HIDDEN)
    with pytest.raises(ValueError, match="does not match"):
        probe((h, h), torch.ones(2, MAX_QUESTION_TOKENS, dtype=torch.long))


def test_question_embedding_ignores_padding():
    cfg = small_config()
    encoder = QuestionEncoder(cfg)
    words = torch.tensor([[5, 9, 2, 7]])
    padded = torch.cat([words, torch.zeros(1, MAX_QUESTION_TOKENS - 4, dtype=torch.long)], 1)
    longer = torch.cat([words, torch.zeros(1, 20, dtype=torch.long)], 1)
    other = torch.tensor([[3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3]])
    with torch.no_grad():
        alone = encoder(words)
        torch.testing.assert_close(encoder(padded), alone)
        torch.testing.assert_close(encoder(longer), alone)
        torch.testing.assert_close(encoder(torch.cat([padded, other]))[:1], alone)
        assert not torch.allclose(encoder(padded[:, :3]), alone)


def test_qa_loss_value_and_gradient():
    vocab = 7
    logits = torch.zeros(3, 2, vocab, requires_grad=True)
    answers = torch.tensor([[1, 2], [3, 4], [5, 6]])
    loss = qa_loss(logits, answers)
    assert loss.item() == pytest.approx(math.log(vocab))
    loss.backward()
    expected = torch.full((3, 2, vocab), 1 / vocab) - nn.functional.one_hot(answers, vocab)
    torch.testing.assert_close(logits.grad, expected / 6)
    sharp = 50 * nn.functional.one_hot(answers, vocab).float()
    assert qa_loss(sharp, answers).item() < 1e-6 and qa_accuracy(sharp, answers).item() == 1.0


def test_qa_loss_value_and_gradient_on_random_logits():
    g = torch.Generator().manual_seed(0)
    vocab = 7
    logits = torch.randn(4, 3, vocab, generator=g, dtype=torch.float64).requires_grad_()  # [T, B, V]
    answers = torch.randint(vocab, (4, 3), generator=g)
    loss = qa_loss(logits, answers)
    # The mean over the 12 questions of -log p(answer), p the softmax written out.
    z = logits.detach()
    p = z.exp() / z.exp().sum(-1, keepdim=True)
    torch.testing.assert_close(loss, -p.gather(-1, answers[..., None]).log().mean())
    loss.backward()
    torch.testing.assert_close(logits.grad, (p - nn.functional.one_hot(answers, vocab)) / 12)


def _agent_and_probe_loss(stop_gradient: bool) -> tuple[nn.LSTM, tuple[torch.Tensor, torch.Tensor]]:
    """A stand-in agent core unrolled over 4 steps, its per-step states probed with the QA loss."""
    torch.manual_seed(0)
    agent = nn.LSTM(6, HIDDEN, num_layers=LAYERS)
    probe = QAProbe(small_config(stop_gradient=stop_gradient))
    state = (torch.zeros(LAYERS, 3, HIDDEN), torch.zeros(LAYERS, 3, HIDDEN))
    hs, cs = [], []
    for x in torch.randn(4, 3, 6):
        _, state = agent(x[None], state)
        hs.append(state[0])
        cs.append(state[1])
    h, c = torch.stack(hs), torch.stack(cs)  # [T, layers, B, hidden]
    h.retain_grad()
    c.retain_grad()
    questions = torch.randint(1, probe.cfg.vocab_size, (3, MAX_QUESTION_TOKENS))
    qa_loss(probe((h, c), questions), torch.randint(probe.cfg.vocab_size, (4, 3))).backward()
    return agent, (h, c)


def test_stop_gradient_keeps_the_qa_loss_out_of_the_agent():
    agent, (h, c) = _agent_and_probe_loss(stop_gradient=True)
    assert h.grad is None and c.grad is None
    for name, p in agent.named_parameters():
        assert p.grad is None or torch.count_nonzero(p.grad) == 0, name


def test_no_sg_oracle_trains_the_agent():
    agent, (h, c) = _agent_and_probe_loss(stop_gradient=False)
    assert h.grad is not None and torch.count_nonzero(h.grad) > 0 and torch.count_nonzero(c.grad) > 0
    for name, p in agent.named_parameters():
        assert p.grad is not None and torch.count_nonzero(p.grad) > 0, name


def test_probe_learns_to_read_facts_from_the_state():
    """Two facts a, b in 0..3 are written into the state; question 5 asks for a, question 6 for b."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    cfg = small_config()
    probe = QAProbe(cfg)
    codes_a, codes_b = torch.randn(4, HIDDEN, generator=g), torch.randn(4, HIDDEN, generator=g)
    opt = torch.optim.Adam(probe.parameters(), lr=3e-3)

    def batch(n: int) -> tuple[tuple[torch.Tensor, torch.Tensor], torch.Tensor, torch.Tensor]:
        a, b = torch.randint(4, (n,), generator=g), torch.randint(4, (n,), generator=g)
        h = (codes_a[a] + codes_b[b]).expand(LAYERS, -1, -1)  # [layers, n, hidden]
        asks_a = torch.rand(n, generator=g) < 0.5
        questions = torch.zeros(n, MAX_QUESTION_TOKENS, dtype=torch.long)
        questions[:, 0] = torch.where(asks_a, 5, 6)
        questions[:, 1] = torch.randint(7, 20, (n,), generator=g)  # a distracting word
        answers = torch.where(asks_a, 10 + a, 20 + b)
        return (h, torch.zeros_like(h)), questions, answers

    for _ in range(300):
        state, questions, answers = batch(64)
        loss = qa_loss(probe(state, questions), answers)
        opt.zero_grad()
        loss.backward()
        opt.step()
    state, questions, answers = batch(512)
    with torch.no_grad():
        assert qa_accuracy(probe(state, questions), answers).item() > 0.95


def _existence_batch(n: int, shapes: int, g: torch.Generator) -> tuple[tuple[torch.Tensor, torch.Tensor], ...]:
    """Rooms of 3 of ``shapes`` shapes written as a presence code in the first layer's cell; question token
    ``5 + s`` asks "is there shape s?" and half the questions ask for a shape the room holds, so neither the
    room alone nor the question alone tells the answer (1 = yes, 2 = no): only their interaction does."""
    rooms = torch.rand(n, shapes, generator=g).argsort(-1)[:, :3]
    c = torch.zeros(LAYERS, n, HIDDEN)
    c[0].scatter_(1, rooms, 1.0)
    present = torch.rand(n, generator=g) < 0.5
    absent = torch.rand(n, shapes, generator=g).scatter(1, rooms, -1.0).argmax(-1)
    asked = torch.where(present, rooms[:, 0], absent)
    questions = torch.zeros(n, MAX_QUESTION_TOKENS, dtype=torch.long)
    questions[:, 0] = 5 + asked
    return (torch.zeros_like(c), c), questions, torch.where(present, 1, 2)


def _train_existence(cfg: ProbeConfig, updates: int) -> float:
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    probe = QAProbe(cfg)
    opt = torch.optim.Adam(probe.parameters(), lr=1e-3)
    for _ in range(updates):
        state, questions, answers = _existence_batch(64, 12, g)
        loss = qa_loss(probe(state, questions), answers)
        opt.zero_grad()
        loss.backward()
        opt.step()
    state, questions, answers = _existence_batch(1000, 12, g)
    with torch.no_grad():
        return qa_accuracy(probe(state, questions), answers).item()


def test_probe_learns_a_question_state_interaction():
    """Balanced existence from a presence code (the paper's levels are balanced like this): the default
    initialisation learns it in 1000 updates (0.99 here), PyTorch's stays at chance (0.53; README, "Probe
    validation")."""
    assert _train_existence(small_config(decoding_steps=6), updates=1000) > 0.95
    assert _train_existence(small_config(decoding_steps=6, init_gain=0.0, forget_bias=0.0), updates=1000) < 0.7


def test_default_initialisation_lets_the_state_reach_the_logits():
    """A unit of the agent's cell moves the logits ~100x more than at PyTorch's default initialisation,
    where the signal is too weak for the question-state interaction to be learnt in any budget we have."""

    def effect(**init) -> float:
        torch.manual_seed(0)
        probe = QAProbe(ProbeConfig(**init))
        questions = torch.from_numpy(vocabulary().encode("is there a chair")).expand(8, -1)
        h = torch.zeros(2, 8, 256)
        c = torch.zeros(2, 8, 256)
        c[0, torch.arange(8), torch.arange(8)] = 1.0
        with torch.no_grad():
            return (probe((h, c), questions) - probe((h, torch.zeros_like(c)), questions)).abs().max().item()

    assert effect() > 30 * effect(init_gain=0.0, forget_bias=0.0)


def test_init_gain_sets_weight_scale_and_zero_biases():
    cfg = ProbeConfig(init_gain=2.0, forget_bias=1.5)
    probe = QAProbe(cfg)
    w = probe.decoder.weight_hh_l1
    expected = 2.0 / math.sqrt(cfg.decoder_hidden + cfg.decoder_hidden)
    assert 0.8 * expected < w.std().item() < expected  # truncated at 2 std: std ~0.88 of the nominal
    assert w.abs().max().item() <= 2 * expected + 1e-6
    hidden = cfg.decoder_hidden
    b = probe.decoder.bias_ih_l0
    assert torch.all(b[hidden : 2 * hidden] == 1.5) and torch.all(b[:hidden] == 0) and torch.all(b[2 * hidden :] == 0)
    assert torch.all(probe.decoder.bias_hh_l0 == 0)
    assert torch.all(probe.answer_mlp[0].bias == 0)


@pytest.mark.parametrize("bad", [dict(init_gain=-1.0), dict(init_gain=float("nan")), dict(forget_bias=float("inf"))])
def test_bad_init_is_a_clear_error(bad):
    with pytest.raises(ValueError, match="ProbeConfig"):
        ProbeConfig(**bad)

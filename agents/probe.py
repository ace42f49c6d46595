"""The question-answering probe (paper, Section 4 "Training the QA-decoder"; Appendix "QA network architecture").

A question is embedded by a word-embedding table and a small LSTM whose hidden
states are summed over the non-padding tokens.  A decoder LSTM, started from the
agent's recurrent state ``(h, c)``, is unrolled for a fixed number of steps with
the question embedding as input at every step; an MLP on its final top-layer
hidden state gives logits over the whole vocabulary (answers and words alike,
as in the paper).

The probe reads an agent only through its LSTM state, so any agent that exposes
``(h, c)`` shaped like ``torch.nn.LSTM``'s state can be probed.  By default the
state is detached, so the QA loss never reaches the agent (the paper's
stop-gradient); ``stop_gradient=False`` is the "No SG" oracle.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm import tqdm

from env.questions.vocab import MAX_QUESTION_TOKENS, vocabulary

LSTMState = tuple[Tensor, Tensor]


def _vocabulary_size() -> int:
    return len(vocabulary())


@dataclass(frozen=True)
class ProbeConfig:
    """The QA probe; defaults are the paper's table except where it contradicts its text.

    The answer MLP follows the Appendix text, "a two-layer MLP (sizes 256, 256)", rather than
    the table's "200 units": the text names both layers, the table's 200 looks copied from the
    policy and value MLP rows above it.
    """

    vocab_size: int = field(default_factory=_vocabulary_size)
    """Entries in the shared vocabulary: the word-embedding rows and the answer logits."""
    pad_id: int = 0
    """Token id of padding; masked out of the question embedding."""
    max_question_tokens: int = MAX_QUESTION_TOKENS
    """Length every tokenised question is padded to (the question LSTM's unroll)."""
    word_dim: int = 32
    """Size of a word embedding."""
    question_hidden: int = 64
    """Units of the single-layer question LSTM (also the question embedding's size)."""
    decoder_layers: int = 2
    """Layers of the decoder LSTM; must equal the probed agent's LSTM layers."""
    decoder_hidden: int = 256
    """Units per decoder LSTM layer; must equal the probed agent's LSTM units."""
    decoding_steps: int = 12
    """Steps the decoder is unrolled for (the paper's depth ablation varies it, 12 in the main results)."""
    mlp_hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of the answer MLP (ReLU), followed by a linear layer to ``vocab_size`` logits."""
    stop_gradient: bool = True
    """Detach the agent state so the QA loss cannot train the agent; ``False`` is the No-SG oracle."""
    init_gain: float = 3.0
    """Weights start truncated-normal with std ``init_gain / sqrt(fan_in)`` (LSTMs: fan-in of input plus hidden),
    biases at zero; 0 keeps PyTorch's default initialisation.  At PyTorch's default a unit of the agent's cell
    moves the logits by ~5e-4, so the question-state interaction that balanced questions require is never
    learnt (docs/notes/2026-12-14-probe-validation.md); the paper does not give its initialisation."""
    forget_bias: float = 3.0
    """Start value of the decoder's forget-gate biases (Sonnet's and TensorFlow's LSTMs use 1, PyTorch 0).  At
    ``sigmoid(3) = 0.95`` per step half of the agent's cell survives the 12 decoding steps; at 0, 2^-12."""

    answer_gain: float = 0.1
    """The answer layer (the last linear layer) starts with std ``answer_gain / sqrt(fan_in)``, so that the first
    logits are small and the initial loss is near ln V (a uniform answer): at ``init_gain`` 3 throughout, the
    loss starts at 8.6-12 against ln V = 5.0.  0 leaves the answer layer as ``init_gain`` set it."""

    def __post_init__(self) -> None:
        if not (self.answer_gain >= 0 and math.isfinite(self.answer_gain)):
            raise ValueError(f"ProbeConfig.answer_gain must be a finite number >= 0, got {self.answer_gain}")
        for name in (
            "vocab_size",
            "max_question_tokens",
            "word_dim",
            "question_hidden",
            "decoder_layers",
            "decoder_hidden",
            "decoding_steps",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"ProbeConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not (self.init_gain >= 0 and math.isfinite(self.init_gain)):
            raise ValueError(f"ProbeConfig.init_gain must be a finite number >= 0, got {self.init_gain}")
        if not math.isfinite(self.forget_bias):
            raise ValueError(f"ProbeConfig.forget_bias must be finite, got {self.forget_bias}")
        if not 0 <= self.pad_id < self.vocab_size:
            raise ValueError(f"pad_id {self.pad_id} is outside the vocabulary of {self.vocab_size}")
        object.__setattr__(self, "mlp_hidden", tuple(self.mlp_hidden))


def level_uniform_picks(
    pairs_per_level: Sequence[int], batch: int, generator: torch.Generator
) -> list[tuple[int, Tensor]]:
    """A probe training batch's rows: a level uniformly per row, then a pair uniformly within that level.

    Returns ``(level index, pair indices)`` for each level that got rows, in level order, so that the
    numerous comparison questions do not crowd out the rest.  Used by the post-hoc probe and its validation.
    """
    level_of_row = torch.randint(len(pairs_per_level), (batch,), generator=generator)
    picks = []
    for i, n in enumerate(pairs_per_level):
        count = int((level_of_row == i).sum())
        if count:
            picks.append((i, torch.randint(n, (count,), generator=generator)))
    return picks


class QuestionEncoder(nn.Module):
    """Word embeddings, an LSTM over the padded question, hidden states summed over real tokens."""

    def __init__(self, cfg: ProbeConfig) -> None:
        super().__init__()
        self.pad_id = cfg.pad_id
        self.embed = nn.Embedding(cfg.vocab_size, cfg.word_dim, padding_idx=cfg.pad_id)
        self.lstm = nn.LSTM(cfg.word_dim, cfg.question_hidden)

    def forward(self, questions: Tensor) -> Tensor:
        """Question ids ``[N, L]`` (padded with ``pad_id`` at the end) -> embedding ``[N, question_hidden]``.

        The LSTM is causal and padding comes last, so masking the summed states makes the
        embedding independent of how much padding follows the words.
        """
        tokens = questions.t()  # [L, N]
        outputs, _ = self.lstm(self.embed(tokens))  # [L, N, Q]
        mask = (tokens != self.pad_id).unsqueeze(-1).to(outputs.dtype)  # [L, N, 1]
        return (outputs * mask).sum(0)


class QAProbe(nn.Module):
    """The QA decoder: ``(agent state, question) -> answer logits``."""

    def __init__(self, cfg: ProbeConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or ProbeConfig()
        c = self.cfg
        self.question_encoder = QuestionEncoder(c)
        self.decoder = nn.LSTM(c.question_hidden, c.decoder_hidden, num_layers=c.decoder_layers)
        layers: list[nn.Module] = []
        width = c.decoder_hidden
        for size in c.mlp_hidden:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        layers.append(nn.Linear(width, c.vocab_size))
        self.answer_mlp = nn.Sequential(*layers)
        if c.init_gain > 0:
            init_probe_weights(self, c.init_gain)
        if c.answer_gain > 0:
            answer = self.answer_mlp[-1]
            std = c.answer_gain / math.sqrt(answer.in_features)
            nn.init.trunc_normal_(answer.weight, std=std, a=-2 * std, b=2 * std)
            nn.init.zeros_(answer.bias)
        set_forget_bias(self, c.forget_bias)

    def forward(self, state: LSTMState, questions: Tensor) -> Tensor:
        """Answer logits for each agent state.

        ``state`` is ``(h, c)``, each ``[layers, B, hidden]`` (one step) or ``[T, layers, B, hidden]``
        (an unroll, time-major).  ``questions`` are ids ``[B, L]`` (one question per trajectory, asked at
        every step of an unroll) or ``[T, B, L]``.  Returns logits ``[B, V]`` or ``[T, B, V]``.
        """
        h, c = state
        if self.cfg.stop_gradient:
            h, c = h.detach(), c.detach()
        if h.dim() == 3:
            return self._decode((h, c), self.question_encoder(questions))
        steps, layers, batch, hidden = h.shape
        if questions.dim() == 2:
            q = self.question_encoder(questions).expand(steps, -1, -1)  # [T, B, Q]
        else:
            q = self.question_encoder(questions.reshape(steps * batch, -1))  # [T * B, Q]
        h = h.permute(1, 0, 2, 3).reshape(layers, steps * batch, hidden)
        c = c.permute(1, 0, 2, 3).reshape(layers, steps * batch, hidden)
        logits = self._decode((h, c), q.reshape(steps * batch, -1))
        return logits.view(steps, batch, -1)

    def _decode(self, state: LSTMState, q: Tensor) -> Tensor:
        h, c = state  # [layers, N, hidden] each; q: [N, Q]
        expected = (self.cfg.decoder_layers, q.shape[0], self.cfg.decoder_hidden)
        if tuple(h.shape) != expected or tuple(c.shape) != expected:
            raise ValueError(
                f"agent state of shape h {tuple(h.shape)}, c {tuple(c.shape)} does not match the probe's "
                f"decoder (layers, batch, hidden) = {expected}"
            )
        inputs = q.unsqueeze(0).expand(self.cfg.decoding_steps, -1, -1)  # [S, N, Q]
        outputs, _ = self.decoder(inputs, (h.contiguous(), c.contiguous()))  # [S, N, hidden]
        return self.answer_mlp(outputs[-1])  # [N, V]


def init_probe_weights(probe: QAProbe, gain: float) -> None:
    """Every linear and LSTM weight truncated-normal (at 2 std) with std ``gain / sqrt(fan_in)``, biases zero.

    An LSTM's fan-in is its input plus hidden size (both feed each gate).  The word embeddings keep
    ``nn.Embedding``'s N(0, 1).
    """
    with torch.no_grad():
        for module in probe.modules():
            if isinstance(module, nn.Linear):
                std = gain / math.sqrt(module.in_features)
                nn.init.trunc_normal_(module.weight, std=std, a=-2 * std, b=2 * std)
                nn.init.zeros_(module.bias)
            elif isinstance(module, nn.LSTM):
                for name, param in module.named_parameters():
                    if name.startswith("weight_"):
                        std = gain / math.sqrt(param.shape[1] + module.hidden_size)
                        nn.init.trunc_normal_(param, std=std, a=-2 * std, b=2 * std)
                    else:
                        nn.init.zeros_(param)


def set_forget_bias(probe: QAProbe, bias: float) -> None:
    """Start every decoder forget gate at ``sigmoid(bias)``: forget rows of ``bias_ih`` get ``bias``, of ``bias_hh`` 0.

    ``torch.nn.LSTM`` orders its gates (input, forget, cell, output).  An initialisation, not an architecture change.
    """
    hidden = probe.cfg.decoder_hidden
    with torch.no_grad():
        for name, param in probe.decoder.named_parameters():
            if name.startswith("bias_"):
                param[hidden : 2 * hidden] = bias if name.startswith("bias_ih") else 0.0


def qa_loss(logits: Tensor, answer_ids: Tensor) -> Tensor:
    """Mean cross-entropy of answer logits ``[..., V]`` against answer ids ``[...]``."""
    return F.cross_entropy(logits.reshape(-1, logits.shape[-1]), answer_ids.reshape(-1))


def qa_accuracy(logits: Tensor, answer_ids: Tensor) -> Tensor:
    """Fraction of top-1 answers that are correct (a 0-d tensor)."""
    return (logits.argmax(-1) == answer_ids).float().mean()


class QABatch(NamedTuple):
    """One update's supervision for :func:`train_qa`."""

    state: LSTMState
    """The probe's input state ``(h, c)``, each ``[layers, N, hidden]`` (with its graph, if it is to be trained)."""
    questions: Tensor
    """Question token ids ``[N, L]``."""
    answers: Tensor
    """Answer ids ``[N]``."""
    extra_loss: Tensor | None = None
    """A term added to the QA loss in the objective (a predictive loss that trains the state), if any."""
    info: dict[str, float] | None = None
    """Figures of this update to hand to ``after_update`` (the extra loss's parts)."""


def _postfix(recent: Sequence[float], evaluation: dict[str, Any] | None) -> dict[str, str]:
    shown = {"loss": f"{sum(recent) / len(recent):.3f}"}
    if evaluation and "mean" in evaluation:
        shown["heldout"] = f"{evaluation['mean']:.3f}"
    return shown


def train_qa(
    probe: QAProbe,
    next_batch: Callable[[], QABatch],
    optimizer: torch.optim.Optimizer,
    updates: int,
    *,
    cosine: bool = False,
    clip_norm: float | None = None,
    clip_apart: Sequence[nn.Parameter] | None = None,
    start: int = 0,
    losses: list[float] | None = None,
    eval_every: int = 0,
    evaluate: Callable[[int], dict[str, Any] | None] | None = None,
    after_update: Callable[[int, QABatch, dict[str, Any] | None], None] | None = None,
    desc: str = "train",
    leave: bool = True,
) -> list[float]:
    """Optimizer steps ``start + 1 .. updates`` on the QA loss of the batches ``next_batch`` draws.

    Each update draws a batch, takes the probe's cross-entropy on it (plus the batch's ``extra_loss``), clips
    the gradient of the optimizer's parameters to ``clip_norm`` and steps; ``cosine`` decays the learning rate
    along a cosine to zero over ``updates``.  Every ``eval_every`` updates and at the last, ``evaluate(update)``
    runs; the progress bar then shows the mean loss since the previous evaluation and the evaluation's
    ``"mean"`` (a held-out accuracy) if it has one.  ``after_update(update, batch, evaluation)`` follows every
    update.  Returns ``losses`` (the QA loss of every update) with this run's appended.  ``clip_apart``: parameters
    whose gradient is clipped to ``clip_norm`` on its own, the rest's without them.
    """
    if cosine and start:
        raise ValueError("a cosine schedule starts at update 0")
    losses = [] if losses is None else losses
    apart = {id(p) for p in clip_apart or ()}
    params = [p for group in optimizer.param_groups for p in group["params"] if id(p) not in apart]
    clip_sets = [params] + ([list(clip_apart)] if clip_apart else [])
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=max(updates, 1)) if cosine else None
    bar = tqdm(
        range(start, updates),
        desc=desc,
        unit="update",
        file=sys.stderr,
        dynamic_ncols=True,
        initial=start,
        total=updates,
        leave=leave,
    )
    for index in bar:
        batch = next_batch()
        loss = qa_loss(probe(batch.state, batch.questions), batch.answers)
        objective = loss if batch.extra_loss is None else batch.extra_loss + loss
        optimizer.zero_grad()
        objective.backward()
        if clip_norm is not None:
            for clipped in clip_sets:
                nn.utils.clip_grad_norm_(clipped, clip_norm)
        optimizer.step()
        if schedule is not None:
            schedule.step()
        losses.append(float(loss.detach()))
        update, evaluation = index + 1, None
        if evaluate is not None and eval_every and (update % eval_every == 0 or update == updates):
            evaluation = evaluate(update)
            bar.set_postfix(_postfix(losses[-eval_every:], evaluation))
        if after_update is not None:
            after_update(update, batch, evaluation)
    return losses


if __name__ == "__main__":
    # `python -m agents.probe` is the post-hoc probe's command; run it by name so that this core module
    # does not import the tool built on it.
    import runpy

    runpy.run_module("agents.probing.posthoc", run_name="__main__", alter_sys=True)

"""The agent a server's sessions run and the QA probe that reads its state (paper, Section 4).

One :class:`InspectedAgent` is built at start-up and shared by every session: the acting
network (from ``--checkpoint``, or untrained from the preset's config), a QA probe on its
LSTM state, the room config and the question vocabulary.  Inference only, under
``torch.inference_mode``; the modules are never changed after loading, so session threads
may call them at once.  Until checkpoints carry probe weights the probe is untrained.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from agents.checkpoint import CheckpointError, load_checkpoint
from agents.config import preset as train_preset
from agents.learner import make_agent
from agents.nets import CoreState, LSTMAgent
from agents.probe import ProbeConfig, QAProbe
from app.settings import ServerSettings
from env.config import EnvConfig
from env.config import preset as env_preset
from env.questions.config import QuestionConfig
from env.questions.vocab import Vocabulary, vocabulary


@dataclass
class InspectedAgent:
    """The shared, read-only models of a server."""

    kind: str
    """Agent kind (``lstm``, ``simcore``, ...)."""
    model: LSTMAgent
    """The acting network."""
    probe: QAProbe
    """The QA decoder reading ``model``'s recurrent state."""
    env_config: EnvConfig
    """The room the agent acts in."""
    qcfg: QuestionConfig
    """Question settings of that room (near/far distances, counts)."""
    vocab: Vocabulary
    """Question words and answers, shared with the probe."""
    trained: bool
    """True when the agent's weights came from a checkpoint."""
    probe_trained: bool
    """True when the probe's weights came from a checkpoint."""
    source: str
    """Where the weights came from, for people ("untrained (cpu preset)" or the checkpoint folder)."""

    def __post_init__(self) -> None:
        answers = [self.vocab.entries.index(a) for a in self.vocab.answers]
        self._answer_ids = torch.tensor(answers, dtype=torch.long)

    @torch.inference_mode()
    def answer(self, state: CoreState, question_ids: np.ndarray, k: int = 5) -> list[tuple[str, float]]:
        """Top-``k`` (answer, probability) for one question on a state ``[layers, 1, hidden]``.

        The probe's softmax is over the whole vocabulary; the probabilities shown are renormalised
        over the answer entries (a trained probe puts almost all its mass there anyway).
        """
        q = torch.as_tensor(question_ids, dtype=torch.long).view(1, -1)
        logits = self.probe((state.h, state.c), q)[0]  # [V]
        probs = torch.softmax(logits[self._answer_ids], dim=0)
        top = torch.topk(probs, min(k, len(probs)))
        return [(self.vocab.answers[int(i)], float(p)) for p, i in zip(top.values, top.indices, strict=True)]

    def describe(self) -> dict[str, object]:
        """A JSON summary for the API and the page."""
        return {
            "kind": self.kind,
            "trained": self.trained,
            "probe_trained": self.probe_trained,
            "untrained": not self.trained,
            "source": self.source,
            "frame": [self.env_config.width, self.env_config.height],
            "episode_steps": self.env_config.episode_steps,
        }


def _probe_for(vocab: Vocabulary, model: LSTMAgent) -> QAProbe:
    cfg = ProbeConfig(
        vocab_size=len(vocab), decoder_layers=model.cfg.lstm_layers, decoder_hidden=model.cfg.lstm_size
    )
    return QAProbe(cfg)


def load_inspected_agent(settings: ServerSettings) -> InspectedAgent:
    """The agent of ``settings``: the checkpoint's, or an untrained one of the preset (seeded by ``settings.seed``)."""
    if settings.checkpoint is not None:
        ckpt = load_checkpoint(settings.checkpoint)
        kind, net, env_cfg = ckpt.config.agent, ckpt.config.net, EnvConfig.from_dict(ckpt.env_config)
        source = str(ckpt.folder)
    else:
        cfg = train_preset(settings.preset)
        kind, net, env_cfg = settings.agent, cfg.net, env_preset(cfg.env_preset)
        source = f"untrained ({settings.preset} preset)"
    if settings.seed is not None:
        torch.manual_seed(settings.seed)
    model = make_agent(kind, net, env_cfg.height, env_cfg.width)  # type: ignore[arg-type]
    if settings.checkpoint is not None:
        try:
            model.load_state_dict(ckpt.model_state, strict=True)
        except RuntimeError as e:
            raise CheckpointError(f"{ckpt.folder}: weights do not fit a {kind} agent ({e})") from e
    qcfg = QuestionConfig.for_env(env_cfg)
    vocab = vocabulary(qcfg.count_values)
    probe = _probe_for(vocab, model)
    model.eval()
    probe.eval()
    return InspectedAgent(
        kind=kind,
        model=model,
        probe=probe,
        env_config=env_cfg,
        qcfg=qcfg,
        vocab=vocab,
        trained=settings.checkpoint is not None,
        probe_trained=False,
        source=source,
    )

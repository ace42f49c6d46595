"""The learner's auxiliary losses (paper, Section 4 "Auxiliary Predictive Losses" and "Training the QA-decoder").

Each is a ``torch.nn.Module`` implementing :class:`agents.training.learner.AuxiliaryLoss` on the learner's
replay of a batch (all T + 1 slots of ``output.states`` and ``output.embeddings``):

* :class:`CpcAuxLoss` (agent kind ``cpca``): the simulation network started from the agent's
  states, CPC|A scoring its simulated states against the frame embeddings z_{t+k};
* :class:`SimCoreAuxLoss` (``simcore``): the same simulation, ConvDRAW + GECO modelling the
  frames x_{t+k};
* :class:`ProbeAuxLoss` (every kind whose run has questions): the QA probe, trained online on
  the episode's question at a few steps of each trajectory, with the paper's top-1 accuracy at
  the last step of each episode logged as ``qa_accuracy``.  Its gradient stops at the agent's
  state (an observer, ``trains_agent = False``) except for ``nosg``, the No-SG oracle.

Time conventions (:mod:`agents.training.actors`): simulations start at slots 0..T-1 and are fed the
actions sampled there (``batch.action``, the policy gradient's, not the core's ``prev_action``);
slot T, repeated as the next unroll's slot 0, is only ever a target here, so every state starts
simulations in exactly one batch.  The QA loss and accuracy read slots 0..T-1 for the same reason;
slot t is the last step of its episode when ``notdone[t + 1]`` is False.

Weighting (:class:`agents.config.AuxiliaryConfig`): each head reports a mean, and the loss added
to the total is ``cost x T x B x mean``, the scale of the IMPALA sums.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any, NamedTuple, Protocol

import torch
from torch import Tensor, nn

from agents.config import TrainConfig
from agents.nets import AgentOutput, CoreState, LSTMAgent, frames_to_float
from agents.predictive.cpca import CpcA, CpcConfig
from agents.predictive.simcore import SimCore, SimCoreConfig, SimCoreLoss
from agents.predictive.simulation import SimulationConfig, SimulationNetwork, SimulationOutput, gather_time
from agents.probe import ProbeConfig, QAProbe, qa_accuracy, qa_loss
from agents.rollout import Batch


class CpcAuxLoss(nn.Module):
    """The CPC|A agent's auxiliary loss: simulation network + CPC|A discriminator."""

    def __init__(self, simulation: SimulationConfig, cpca: CpcConfig, cost: float = 1.0) -> None:
        super().__init__()
        self.simulation = SimulationNetwork(simulation)
        self.cpca = CpcA(cpca)
        self.cost = cost

    def forward(self, batch: Batch, output: AgentOutput) -> AuxiliaryOutput:
        sim = self.simulation(output.states, batch.action, batch.notdone)  # M predictions per trajectory
        bce, accuracy = self.cpca(sim, output.embeddings)
        return AuxiliaryOutput(
            losses={"cpca_loss": self.cost * batch.frames * bce},
            metrics={"cpca_bce": bce.detach(), "cpca_accuracy": accuracy, "cpca_valid": sim.valid.float().mean()},
        )


class SimCoreAuxLoss(nn.Module):
    """The SimCore agent's auxiliary loss: simulation network + ConvDRAW trained with GECO.

    With ``normalise`` the loss is GECO's Lagrangian ``KL + lambda C`` divided by ``1 + lambda``
    (a convex combination of the KL and the constraint): the multiplier still sets their balance,
    but no longer the size of SimCore's gradient on the agent, which would otherwise grow with
    lambda (to ~1e4) until the global gradient-norm clip scaled the RL gradient away.
    """

    group_name = "simcore"
    """The Adam group of the head's parameters when it has its own ``learning_rate``."""

    def __init__(
        self,
        simulation: SimulationConfig,
        simcore: SimCoreConfig,
        cost: float = 1.0,
        normalise: bool = True,
        learning_rate: float | None = None,
    ) -> None:
        super().__init__()
        self.simulation = SimulationNetwork(simulation)
        self.simcore = SimCore(simcore)
        self.cost, self.normalise = cost, normalise
        self.learning_rate = learning_rate
        """Adam's rate for the head in a group of its own (:func:`agents.training.learner.parameter_groups`);
        None: the head learns in the agent's group."""

    def predict(
        self,
        states: CoreState,
        actions: Tensor,
        notdone: Tensor,
        rgb: Tensor,
        object_mask: Tensor | None = None,
        pixel_weight: Callable[[SimulationOutput], Tensor] | None = None,
    ) -> tuple[Tensor, SimCoreLoss]:
        """Simulate from the agent's per-step ``states`` on ``actions`` and model the frames ``rgb`` ``[T, B, H,
        W, 3]`` they reach: the loss this head adds per frame (GECO's Lagrangian, normalised if asked) and
        SimCore's output.  ``object_mask`` ``[T, B, H, W]``: the frames' object pixels, for the oracle diagnostic
        (``SimCoreConfig.oracle_condition``).  ``pixel_weight``: the simulation's output -> per-pixel weights of its
        target frames (``SimCore``'s ``pixel_weight``; the offline tool's privileged diagnostics)."""
        sim = self.simulation(states, actions, notdone)
        targets = frames_to_float(gather_time(rgb, sim.target_time))  # [M * B, 3, H, W] in [0, 1]
        masks = None if object_mask is None else gather_time(object_mask, sim.target_time)
        weights = None if pixel_weight is None else pixel_weight(sim)
        out = self.simcore(sim.states, targets, sim.valid, masks, weights)
        loss = out.loss / (1.0 + out.multiplier) if self.normalise else out.loss
        return loss, out

    def forward(self, batch: Batch, output: AgentOutput) -> AuxiliaryOutput:
        loss, out = self.predict(output.states, batch.action, batch.notdone, batch.rgb)
        return AuxiliaryOutput(
            losses={"simcore_loss": self.cost * batch.frames * loss},
            metrics={
                "simcore_err": out.err,
                "simcore_kl": out.kl,
                "simcore_lambda": out.multiplier,
                "simcore_constraint_ma": out.constraint_ma,
                "simcore_geco_loss": out.loss.detach(),
            },
        )


def sample_steps(
    steps: int, batch: int, count: int, device: torch.device | str = "cpu", prefer: Tensor | None = None
) -> Tensor:
    """``min(count, steps)`` distinct steps per trajectory, uniform over ``0..steps-1``: ``[S, B]`` long.

    With ``prefer`` ``[steps, B]`` bool, each trajectory's preferred steps come first (uniform among them),
    then the others: a trajectory with at least ``count`` preferred steps draws only from those.
    """
    if count >= steps:
        return torch.arange(steps, device=device).unsqueeze(1).expand(steps, batch)
    keys = torch.rand(steps, batch, device=device)
    if prefer is not None:
        keys = keys + (~prefer.to(device)).float()  # preferred keys in [0, 1), the others in [1, 2)
    return keys.argsort(dim=0)[:count]


def gather_states(x: Tensor, time: Tensor) -> Tensor:
    """Per-step agent states ``x`` ``[T, layers, B, hidden]`` at ``time`` ``[S, B]`` -> ``[S, layers, B, hidden]``."""
    columns = torch.arange(x.shape[2], device=x.device)
    return x[time, :, columns].permute(0, 2, 1, 3)  # advanced indices first: [S, B, layers, hidden] before


class ProbeAuxLoss(nn.Module):
    """The QA probe trained online: cross-entropy at sampled steps, top-1 accuracy at the episodes' last steps.

    The loss is the mean cross-entropy over ``steps_per_trajectory`` distinct steps drawn per
    trajectory, an unbiased estimate of the mean over every step (the paper's "loss over the
    episode's steps") at a fraction of the cost; the question and its answer are fixed within an
    episode, so the steps of one trajectory are largely redundant supervision.

    When the batch carries ``question_seen`` (``AuxiliaryConfig.qa_seen_steps``), the probe is asked only
    where there is something to know: steps whose question's objects were seen so far are drawn first, and
    the drawn steps where they were not are not asked (no loss); ``qa_seen_share`` logs the share of drawn
    steps that were asked.  The extra questions are masked the same way by ``extra_question_seen``.

    When the batch carries the many-questions mode's ``extra_question`` / ``extra_answer_id`` (K more
    questions of each episode's room), all K are also asked at ``extra_steps_per_trajectory`` steps of
    each trajectory, and the cross-entropy is the mean over every question asked, the episode's own and
    the extra ones alike.  The reported ``qa_accuracy`` stays the paper's: the episode's own question at
    its last step.
    """

    group_name = "qa"
    """The Adam group of the probe's parameters when it trains the agent and has its own ``learning_rate``."""

    def __init__(
        self,
        cfg: ProbeConfig,
        steps_per_trajectory: int = 4,
        cost: float = 1.0,
        extra_steps_per_trajectory: int = 1,
        learning_rate: float | None = None,
    ) -> None:
        super().__init__()
        self.probe = QAProbe(cfg)
        self.steps_per_trajectory, self.cost = steps_per_trajectory, cost
        self.extra_steps_per_trajectory = extra_steps_per_trajectory
        self.learning_rate = learning_rate
        self.trains_agent = not cfg.stop_gradient

    def forward(self, batch: Batch, output: AgentOutput) -> AuxiliaryOutput:
        h, c = output.states  # [T + 1, layers, B, hidden] each
        steps, width = batch.notdone.shape[0] - 1, batch.notdone.shape[1]
        seen = None if batch.question_seen is None else batch.question_seen[:-1]  # [T, B]
        chosen = sample_steps(steps, width, self.steps_per_trajectory, h.device, prefer=seen)  # [S, B] in 0..T-1
        logits = self.probe((gather_states(h, chosen), gather_states(c, chosen)), gather_time(batch.question, chosen))
        answers = gather_time(batch.answer_id, chosen)  # [S, B], -1 where the run had no question
        metrics: dict[str, Tensor | float] = {}
        if seen is not None:  # ask only where there is something to know: unseen steps are not asked
            chosen_seen = gather_time(seen, chosen)
            metrics["qa_seen_share"] = chosen_seen[answers >= 0].float().mean() if bool((answers >= 0).any()) else 0.0
            answers = torch.where(chosen_seen, answers, torch.full_like(answers, -1))
        logits, answers = logits.flatten(0, 1), answers.flatten()
        if batch.extra_question is not None and batch.extra_answer_id is not None:
            extra_logits, extra_answers = self.extra_logits(batch, output)
            asked_extra = extra_answers >= 0
            if bool(asked_extra.any()):
                hits = extra_logits[asked_extra].argmax(-1) == extra_answers[asked_extra]
                metrics["qa_extra_accuracy"] = hits.float().mean()
            logits, answers = torch.cat([logits, extra_logits]), torch.cat([answers, extra_answers])
        asked = answers >= 0
        cross_entropy = qa_loss(logits[asked], answers[asked]) if bool(asked.any()) else logits.sum() * 0.0
        metrics = {"qa_cross_entropy": cross_entropy.detach(), **metrics, **self.last_step_accuracy(batch, output)}
        return AuxiliaryOutput({"qa_loss": self.cost * batch.frames * cross_entropy}, metrics)

    def extra_logits(self, batch: Batch, output: AgentOutput) -> tuple[Tensor, Tensor]:
        """Logits ``[S * B * K, V]`` and answer ids ``[S * B * K]`` of the K extra questions at S sampled steps."""
        h, c = output.states
        assert batch.extra_question is not None and batch.extra_answer_id is not None
        steps, width = batch.notdone.shape[0] - 1, batch.notdone.shape[1]
        k = batch.extra_question.shape[2]
        chosen = sample_steps(steps, width, self.extra_steps_per_trajectory, h.device)  # [S, B]
        s = chosen.shape[0]
        # Each state answers its K questions: [S, layers, B, hidden] -> [S * K, layers, B, hidden].
        sh, sc = (gather_states(x, chosen).repeat_interleave(k, dim=0) for x in (h, c))
        questions = gather_time(batch.extra_question, chosen)  # [S, B, K, L]
        questions = questions.permute(0, 2, 1, 3).reshape(s * k, width, -1)  # [S * K, B, L]
        answers = gather_time(batch.extra_answer_id, chosen)  # [S, B, K]
        if batch.extra_question_seen is not None:  # unseen questions are not asked
            answers = torch.where(gather_time(batch.extra_question_seen, chosen), answers, torch.full_like(answers, -1))
        answers = answers.permute(0, 2, 1).reshape(s * k, width)
        logits = self.probe((sh, sc), questions)  # [S * K, B, V]
        return logits.flatten(0, 1), answers.flatten()

    @torch.no_grad()
    def last_step_accuracy(self, batch: Batch, output: AgentOutput) -> dict[str, Tensor | float]:
        """``qa_accuracy`` and ``qa_answers`` over the episodes that end in the batch (empty if none does)."""
        last = ~batch.notdone[1:] & (batch.answer_id[:-1] >= 0)  # [T, B]: slot t ends its episode
        t, b = last.nonzero(as_tuple=True)
        if t.numel() == 0:
            return {}
        h, c = output.states
        state = (h[t, :, b].transpose(0, 1), c[t, :, b].transpose(0, 1))  # [layers, n, hidden]
        logits = self.probe(state, batch.question[t, b])  # [n, V]
        return {"qa_accuracy": qa_accuracy(logits, batch.answer_id[t, b]), "qa_answers": float(t.numel())}


class AuxiliaryOutput(NamedTuple):
    """What an auxiliary loss may return instead of its losses alone: the losses and metrics to log."""

    losses: Mapping[str, torch.Tensor]
    """Named scalar losses, weighted and on the scale of the IMPALA sums; added to the total."""
    metrics: Mapping[str, torch.Tensor | float]
    """Named scalars logged under their own names (e.g. ``qa_accuracy``), never differentiated."""


class AuxiliaryLoss(Protocol):
    """A loss the learner adds to the IMPALA loss, with its own parameters and state.

    ``__call__(batch, output)`` receives the batch and the learner's :class:`AgentOutput` of all
    T + 1 steps (``output.states`` follows the agent state protocol of :mod:`agents.nets`; slot T
    is also the next unroll's slot 0) and returns named scalar losses, each already weighted and,
    like the IMPALA terms, summed over T x B -- either as a mapping or as an :class:`AuxiliaryOutput`
    that adds metrics.  The losses' sum is added to the total and each one is logged as
    ``aux/<name>``; metrics are logged under their own names.  ``parameters()`` are optimised with
    the agent's (Adam); ``state_dict()`` / ``load_state_dict()`` (tensors only, e.g. GECO's
    multiplier) go in checkpoints.  An optional attribute ``trains_agent`` (True when absent) set
    to False declares an observer whose gradient never reaches the agent (see the module docstring).
    """

    def __call__(self, batch: Batch, output: AgentOutput) -> Mapping[str, torch.Tensor] | AuxiliaryOutput: ...

    def parameters(self) -> Iterator[nn.Parameter]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> Any: ...


def trains_agent(aux: AuxiliaryLoss) -> bool:
    """Whether ``aux``'s gradient may reach the agent (False only for declared observers)."""
    return bool(getattr(aux, "trains_agent", True))


def make_auxiliary_losses(cfg: TrainConfig, model: LSTMAgent) -> list[AuxiliaryLoss]:
    """The auxiliary losses of ``cfg.agent`` (its predictive head), then the QA probe when the run has questions."""
    if model.cfg != cfg.net:
        raise ValueError(f"the model's NetConfig {model.cfg} is not the run's {cfg.net}")
    weights = cfg.auxiliary
    losses: list[AuxiliaryLoss] = []
    if cfg.agent == "cpca":
        losses.append(CpcAuxLoss(cfg.simulation, cfg.cpca, weights.cpca_cost))
    elif cfg.agent == "simcore":
        losses.append(
            SimCoreAuxLoss(
                cfg.simulation,
                cfg.simcore,
                weights.simcore_cost,
                weights.simcore_normalise,
                learning_rate=weights.simcore_learning_rate,
            )
        )
    if cfg.questions:  # the probe's stop_gradient is off for nosg only (TrainConfig derives it)
        losses.append(
            ProbeAuxLoss(
                cfg.probe,
                weights.qa_steps_per_trajectory,
                weights.qa_cost,
                extra_steps_per_trajectory=weights.qa_extra_steps_per_trajectory,
                learning_rate=weights.qa_learning_rate,
            )
        )
    return losses

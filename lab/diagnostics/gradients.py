"""Which loss shapes the agent's representation?  Per-loss gradient norms on a trained run.

The predictive agents' premise is that their auxiliary loss shapes the encoder and the LSTM core
that the QA probe reads.  In the learner all losses are summed, clipped together and take one Adam
step, so what moves the shared weights is their *sum*'s direction: a loss whose gradient on the
encoder and core is a small fraction of the RL terms' barely moves them, whatever its weight says.

This tool replays real unrolls of a training run's own policy in its own rooms (the actor's loop,
in-process) through the learner's losses (:func:`agents.training.learner.compute_losses`) and, for every
term of the learner's total, weighted as the learner weighs it (``pg_loss``, ``baseline_cost x
baseline_loss``, ``entropy_cost x entropy_loss`` and each ``aux/...``, already weighted), reports the
L2 norm of its gradient on the shared weights (``encoder`` + ``embedding_norm``, and ``core``), its
share of the summed gradient (``share``: the term's projection on the sum over the sum's squared
norm, so the shares add up to 1 and a term that pulls against the others has a negative one) and
its cosine with the three RL terms' sum.  The gradients are summed over the batches before they are
summarised (the gradient of one batch of ``batches x batch_size`` unrolls), and the terms' sum is
checked against the gradient of the learner's ``total_loss``.  The QA probe of a stop-gradient agent
never reaches these weights and reports 0.

    python -m lab.diagnostics.gradients --checkpoint runs/NAME|checkpoints/NAME [--batches 2] [--batch-size 16] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from agents.auxiliary import ProbeAuxLoss
from agents.checkpoint import Checkpoint, CheckpointError, load_checkpoint, restore
from agents.config import ImpalaConfig
from agents.nets import make_agent
from agents.training.actors import ActorLoop, allocate_buffers, gather_batch
from agents.training.learner import compute_losses, make_optimizer
from env.cli import config_arguments, replace_arguments
from env.config import EnvConfig

RL_TERMS = ("pg_loss", "baseline_loss", "entropy_loss")
SHARED = {"encoder": ("encoder.", "embedding_norm."), "core": ("core.",)}


class _Sink:
    """The actor's episode-statistics queue, discarded."""

    def put(self, item: Any) -> None:
        pass


def shared_parameters(model: torch.nn.Module) -> dict[str, list[torch.nn.Parameter]]:
    """The encoder's and the core's parameters (what the probe reads), by part."""
    parts: dict[str, list[torch.nn.Parameter]] = {part: [] for part in SHARED}
    for name, param in model.named_parameters():
        for part, prefixes in SHARED.items():
            if name.startswith(prefixes):
                parts[part].append(param)
    return parts


def weighted_terms(losses: dict[str, torch.Tensor], impala: ImpalaConfig) -> dict[str, torch.Tensor]:
    """The terms of ``losses["total_loss"]`` as the learner adds them (IMPALA's returns them unweighted)."""
    weights = {"pg_loss": 1.0, "baseline_loss": impala.baseline_cost, "entropy_loss": impala.entropy_cost}
    terms = {name: weight * losses[name] for name, weight in weights.items()}
    terms.update({name: value for name, value in losses.items() if name.startswith("aux/")})
    return terms


def flat_gradient(value: torch.Tensor, params: list[torch.nn.Parameter]) -> torch.Tensor:
    """``value``'s gradient on ``params`` as one float64 vector (zeros where it does not reach)."""
    if not value.requires_grad:
        return torch.zeros(sum(p.numel() for p in params), dtype=torch.float64)
    grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
    return torch.cat(
        [(g if g is not None else torch.zeros_like(p)).reshape(-1) for g, p in zip(grads, params, strict=True)]
    ).double()


def term_gradients(terms: dict[str, torch.Tensor], params: list[torch.nn.Parameter]) -> dict[str, torch.Tensor]:
    """Each term's gradient on ``params``, flattened into one vector."""
    return {name: flat_gradient(value, params) for name, value in terms.items()}


def summarise(grads: dict[str, torch.Tensor]) -> dict[str, dict[str, float]]:
    """Norm, share of the summed gradient and cosine with the RL terms' sum, per term."""
    grads = {name: g.double() for name, g in grads.items()}  # shares that add up to 1 to float64's precision
    total = torch.stack(list(grads.values())).sum(0)
    rl = sum((grads[name] for name in RL_TERMS if name in grads), torch.zeros_like(total))
    total_norm, rl_norm = float(total.norm()), float(rl.norm())
    out = {}
    for name, g in grads.items():
        norm = float(g.norm())
        out[name] = {
            "norm": norm,
            "share": float(g @ total) / max(total_norm**2, 1e-30),
            "cos_rl": float(g @ rl) / max(norm * rl_norm, 1e-30),
        }
    out["total"] = {"norm": total_norm, "share": 1.0, "cos_rl": float(total @ rl) / max(total_norm * rl_norm, 1e-30)}
    return out


def collect_batch(model: torch.nn.Module, env_cfg: EnvConfig, cfg: Any, batch_size: int, seed: int, warmup: int):
    """``batch_size`` unrolls of the run's length from ``model``'s policy, after ``warmup`` unrolls."""
    from agents.training.actors import rollout_setup  # train imports the actor pool; keep this module light

    spec, setup = rollout_setup(cfg, env_cfg, batch_size, (seed,))
    buffers = allocate_buffers(spec, batch_size)
    loop = ActorLoop(0, setup, model, _Sink())
    idx, stop = torch.arange(batch_size), threading.Event()
    try:
        for _ in range(warmup + 1):
            loop.unroll(buffers, idx, cfg.impala.unroll_length, stop)
    finally:
        loop.close()
    return gather_batch(buffers, list(range(batch_size)))


def restore_export(ck: Checkpoint, model: torch.nn.Module, aux_losses: Sequence[Any]) -> None:
    """An exported folder's weights into ``model`` and its auxiliary losses: the predictive head
    (``head.safetensors``: the simulation network and ConvDRAW with GECO's statistics, or CPC|A's discriminator)
    into the first, the QA probe (``probe.safetensors``) into the probe's loss.  What an export does not keep (the
    optimizer, the RNG) the gradients do not need.  A predictive export without its head is refused: its
    auxiliary gradient would be that of a fresh head."""
    try:
        model.load_state_dict(ck.model_state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{ck.folder}: the weights do not fit the run's config ({e})") from e
    for aux in aux_losses:
        if isinstance(aux, ProbeAuxLoss):
            if ck.probe_state is None:
                raise CheckpointError(f"{ck.folder}: this export keeps no probe (probe.safetensors)")
            aux.probe.load_state_dict(ck.probe_state, strict=True)
        elif ck.head_state is None:
            raise CheckpointError(
                f"{ck.folder}: this export keeps no {cfg_name(aux)} head (head.safetensors); re-export it from its "
                "training run with python -m agents.export, or pass the run (runs/NAME)"
            )
        else:
            try:
                aux.load_state_dict(ck.head_state, strict=True)
            except RuntimeError as e:
                raise CheckpointError(f"{ck.folder}: the head does not fit the run's config ({e})") from e


def cfg_name(aux: Any) -> str:
    return type(aux).__name__.removesuffix("AuxLoss")


def measure(checkpoint_path: str, batches: int = 2, batch_size: int = 16, seed: int = 7, warmup: int = 1) -> dict:
    """Per-term gradient statistics on the encoder, the core and both (``shared``), the gradients summed over
    ``batches`` batches; ``total_check`` is the largest relative difference, over the batches, between the
    terms' summed gradient and the gradient of the learner's ``total_loss`` on the shared weights."""
    ck = load_checkpoint(checkpoint_path)
    cfg, env_cfg = ck.config, EnvConfig.from_dict(ck.env_config)
    from agents.auxiliary import make_auxiliary_losses  # train imports the actor pool; keep this module light

    model = make_agent(cfg.agent, cfg.net, env_cfg.height, env_cfg.width)
    aux_losses = make_auxiliary_losses(cfg, model)
    if ck.exported:
        restore_export(ck, model, aux_losses)
    else:
        restore(ck, model, make_optimizer(model, aux_losses, cfg.impala), aux_losses)
    for aux in aux_losses:
        aux.eval()  # GECO's statistics stay as the checkpoint left them
    torch.manual_seed(seed)  # the simulation's start steps and the ConvDRAW's latents
    parts = shared_parameters(model)
    params = parts["encoder"] + parts["core"]  # one backward per term on both; the parts are slices of it
    split = sum(p.numel() for p in parts["encoder"])
    sums: dict[str, torch.Tensor] = {}
    mismatch = 0.0
    for b in range(batches):
        batch = collect_batch(model, env_cfg, cfg, batch_size, seed + b, warmup)
        losses = compute_losses(model, aux_losses, batch, cfg.impala)
        grads = term_gradients(weighted_terms(losses, cfg.impala), params)
        whole = flat_gradient(losses["total_loss"], params)  # the terms must be the learner's whole total
        parts_sum = torch.stack(list(grads.values())).sum(0)
        mismatch = max(mismatch, float((parts_sum - whole).norm() / whole.norm().clamp(min=1e-30)))
        sums = {name: sums[name] + g if name in sums else g for name, g in grads.items()}
    report: dict[str, Any] = {
        "checkpoint": str(checkpoint_path),
        "agent": cfg.agent,
        "frames": ck.counters.frames,
        "batches": batches,
        "batch_size": batch_size,
        "unroll_length": cfg.impala.unroll_length,
        "learning_rate": cfg.impala.learning_rate,
        "grad_norm_clip": cfg.impala.grad_norm_clip,
        "total_check": mismatch,
    }
    report["encoder"] = summarise({name: g[:split] for name, g in sums.items()})
    report["core"] = summarise({name: g[split:] for name, g in sums.items()})
    report["shared"] = summarise(sums)
    return report


def format_report(report: dict) -> str:
    lines = [
        f"{report['checkpoint']} ({report['agent']}, {report['frames']:,} frames): gradient of each loss on the "
        f"weights the probe reads, summed over {report['batches']} batches of {report['batch_size']} unrolls "
        f"(terms' sum against the learner's total: relative error {report['total_check']:.1e})"
    ]
    for part in ("encoder", "core", "shared"):
        lines.append(f"\n{part:<8}{'term':<22}{'norm':>12}{'share':>9}{'cos(RL)':>9}")
        for term, s in report[part].items():
            lines.append(f"{'':<8}{term:<22}{s['norm']:>12.4g}{s['share']:>9.3f}{s['cos_rl']:>9.3f}")
    return "\n".join(lines)


@dataclass(frozen=True)
class GradientsConfig:
    """Which unrolls the gradients are measured on."""

    batches: int = 2
    """Batches measured (their gradients summed)."""
    batch_size: int = 16
    """Unrolls per batch."""
    seed: int = 7
    """Room seed of the first batch."""

    def __post_init__(self) -> None:
        if self.batches < 1 or self.batch_size < 1:
            raise ValueError("--batches and --batch-size must be >= 1")


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m lab.diagnostics.gradients --checkpoint RUN [--batches N] [--json]``."""
    p = argparse.ArgumentParser(prog="python -m lab.diagnostics.gradients", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--checkpoint", required=True, help="a training run (runs/NAME), one of its checkpoints, or an export"
    )
    config_arguments(p, GradientsConfig)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    try:
        cfg = replace_arguments(GradientsConfig(), args)
    except ValueError as e:
        p.error(str(e))
    torch.set_num_threads(args.threads)
    try:
        report = measure(args.checkpoint, cfg.batches, cfg.batch_size, cfg.seed)
    except (CheckpointError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from e
    print(json.dumps(report, indent=2) if args.json else format_report(report))


if __name__ == "__main__":
    main()

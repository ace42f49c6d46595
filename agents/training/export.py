"""Export a trained agent as a small serving checkpoint: weights and probe, no optimizer state.

    python -m agents.export RUN_OR_CHECKPOINT --out checkpoints/NAME [--eval eval.json ...] [--probe DIR] [--force]
        [--calibrate EPISODES]

``RUN_OR_CHECKPOINT`` is a run folder (its latest checkpoint), a checkpoint folder or its
``model.safetensors``.  The folder written (atomically: built under a temporary name, then
renamed) holds

* ``model.safetensors``: the agent's weights, its metadata tagged ``"export": "serving"``;
* ``probe.safetensors``: the QA probe trained online beside the agent, as
  :class:`agents.probe.QAProbe`'s ``state_dict`` (absent when the run had no questions);
* ``posthoc/``: with ``--probe DIR``, a probe trained post hoc on the frozen agent (``python -m agents.probe run
  --out DIR``: its weights and its ``config.json`` with its report), copied; the web app offers it beside the
  online probe and ``agents.evaluate --probe posthoc`` scores it;
* ``head.safetensors``: a predictive agent's head (the simulation network with the ConvDRAW or
  the CPC|A discriminator, GECO's statistics included), so that its predictions can be checked
  (:mod:`lab.diagnostics.prediction`) from the served folder;
* ``calibration.json``: the online probe's temperature, fitted on held-out rooms (``python -m agents.probe calibrate``,
  :mod:`agents.probing.temperature`), copied where the checkpoint has one; a post-hoc probe's is in its
  ``config.json``, copied with it.  Absent, a probe answers at T = 1.  ``--calibrate N`` fits both afresh on the
  exported folder (N held-out episodes per level, and N more to check them);
* ``config.json`` and ``trainer.json``: copied from the checkpoint (the run's config, the
  frames/updates/episodes it had reached);
* ``README.md``: the agent kind, the frames it saw, the exact training command and the fields
  that differ from its preset, and the evaluation when given;
* ``eval.json``: ``--eval``'s file (e.g. ``python -m agents.evaluate ... --json > eval.json``), copied; an
  evaluation of the post-hoc probe (one that records ``"probe": "posthoc"``, from ``agents.evaluate --probe
  posthoc``) goes to ``posthoc/eval.json`` instead, so that each probe's figures sit beside its weights and the web
  app never shows one probe's accuracy as the other's.  ``--eval`` may be given once for each.

:func:`agents.checkpoint.load_checkpoint` (so :func:`agents.loading.load_agent`, evaluation and the web app)
reads it like a training checkpoint, without optimizer or auxiliary state; resuming from it is
refused with a :class:`~agents.checkpoint.CheckpointError`.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import safetensors.torch

from agents.checkpoint import (
    CONFIG_FILE,
    EXPORT_TAG,
    FORMAT,
    HEAD_FILE,
    MODEL_FILE,
    PROBE_FILE,
    TRAINER_FILE,
    Checkpoint,
    CheckpointError,
    load_checkpoint,
)
from agents.config import DERIVED_FIELDS, PRESETS, TRAIN_FLAGS, TrainConfig
from agents.probing.evaluate import format_table
from agents.probing.saved_probe import POSTHOC_DIR, PROBE_CONFIG, PROBE_EVAL, PROBE_WEIGHTS, load_probe
from agents.probing.temperature import ONLINE_CALIBRATION, online_calibration, posthoc_temperature
from env.cli import config_arguments, parse_config

README_FILE, EVAL_FILE = "README.md", "eval.json"
COMMAND_FIELDS = ("agent", "seed", "out_dir", "total_frames")  # given by the command's own flags

AGENT_DESCRIPTIONS = {
    "lstm": "the paper's LSTM agent (IMPALA, no auxiliary loss)",
    "cpca": "the LSTM agent with the CPC|A predictive loss",
    "simcore": "the LSTM agent with the SimCore predictive loss",
    "question_only": "the question-only baseline (zeroed frames)",
    "nosg": "the No-SG oracle (the QA loss trains the agent)",
}


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in d.items():
        out.update(_flatten(value, f"{prefix}{key}.") if isinstance(value, dict) else {prefix + key: value})
    return out


def preset_differences(cfg: TrainConfig) -> tuple[str, dict[str, tuple[Any, Any]]]:
    """The training preset closest to ``cfg`` and ``{field: (value, preset's value)}`` where they differ.

    Fields the command line sets itself (agent, seed, out_dir, total_frames) and the derived ones
    (:data:`agents.config.DERIVED_FIELDS`) are not compared.
    """
    given = _flatten(cfg.to_dict())
    best: tuple[str, dict[str, tuple[Any, Any]]] | None = None
    for name, base in PRESETS.items():
        ref = _flatten(base.to_dict())
        diffs = {
            k: (v, ref.get(k))
            for k, v in given.items()
            if k not in COMMAND_FIELDS and k not in DERIVED_FIELDS and v != ref.get(k)
        }
        if best is None or len(diffs) < len(best[1]):
            best = (name, diffs)
    assert best is not None
    return best


def _flag_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return " ".join(str(v) for v in value)
    return str(value)


def training_command(cfg: TrainConfig) -> tuple[str, str, dict[str, tuple[Any, Any]]]:
    """The ``python -m agents.train`` command that reproduces ``cfg``, its preset and the fields it changes."""
    name, diffs = preset_differences(cfg)
    parts = ["python -m agents.train", f"--agent {cfg.agent}", f"--preset {name}", f"--seed {cfg.seed}"]
    parts.append(f"--out {cfg.out_dir}")
    if cfg.total_frames != PRESETS[name].total_frames:
        parts.append(f"--frames {cfg.total_frames}")
    parts += [f"{TRAIN_FLAGS.get(k, '--' + k)} {_flag_value(v)}" for k, (v, _) in sorted(diffs.items())]
    return " ".join(parts), name, diffs


def _eval_section(evaluation: dict[str, Any] | None, file: str = EVAL_FILE) -> list[str]:
    if evaluation is None:
        return ["## Evaluation", "", "None given (`python -m agents.evaluate --checkpoint THIS_FOLDER --json`)."]
    lines = [f"## Evaluation (`{file}`)", ""]
    try:
        lines += ["```", format_table(evaluation), "```"]
        policy, seed, source = (evaluation.get(k) for k in ("policy", "seed", "checkpoint"))
        probe = evaluation.get("probe", "online")
        lines.append(f"Probe: {probe}; policy: {policy}, seed {seed}, checkpoint `{source}`.")
    except (KeyError, TypeError, ValueError, AttributeError):
        lines.append(f"`{file}` is not in `agents.probing.evaluate`'s format; see the file.")
    return lines


def readme(
    ckpt: Checkpoint,
    evaluation: dict[str, Any] | None,
    out: Path,
    posthoc: dict[str, Any] | None = None,
    posthoc_evaluation: dict[str, Any] | None = None,
) -> str:
    """The README of the folder ``out`` exported from ``ckpt`` (``posthoc``: the post-hoc probe's config.json;
    ``posthoc_evaluation``: ``agents.evaluate --probe posthoc``'s JSON)."""
    cfg, counters = ckpt.config, ckpt.counters
    command, preset_name, diffs = training_command(cfg)
    probe = "trained online beside the agent (`probe.safetensors`)" if ckpt.probe_state is not None else "none"
    calibrated = online_calibration(ckpt.folder)
    if calibrated is not None:
        probe += f", answering at temperature T = {calibrated['temperature']:.3g} (`{ONLINE_CALIBRATION}`)"
    if posthoc is not None:
        updates = posthoc.get("result", {}).get("config", {}).get("updates", "?")
        probe += (
            f"; and one trained post hoc on the frozen agent (`{POSTHOC_DIR}/`, {updates} updates, its config and "
            f"report in `{POSTHOC_DIR}/config.json`; `agents.evaluate --probe posthoc` scores it)"
        )
        if "temperature" in posthoc:
            probe += f", at temperature T = {posthoc['temperature']:.3g}"
    lines = [
        f"# Exported checkpoint: `{cfg.agent}` agent",
        "",
        f"- Agent kind: `{cfg.agent}`, {AGENT_DESCRIPTIONS.get(cfg.agent, 'see agents/config.py')}.",
        f"- Frames seen: {counters.frames:,} ({counters.updates:,} learner updates, {counters.episodes:,} episodes, "
        f"{counters.elapsed_seconds / 60:.1f} minutes of training).",
        f"- Room: the `{cfg.env_preset}` preset; network: `{cfg.net.encoder}` encoder, "
        f"{cfg.net.lstm_layers} x {cfg.net.lstm_size} LSTM.",
        f"- QA probe: {probe}.",
        *(
            [
                f"- Predictive head: the simulation network and its model (`{HEAD_FILE}`), "
                "for `lab.diagnostics.prediction`."
            ]
            if ckpt.head_state is not None
            else []
        ),
        f"- Exported from: `{ckpt.folder}`.",
        "",
        "## Training command",
        "",
        "```bash",
        command,
        "```",
        "",
    ]
    if diffs:
        lines += [f"Fields that differ from the `{preset_name}` preset:", ""]
        lines += [f"- `{k}`: {v!r} (preset: {ref!r})" for k, (v, ref) in sorted(diffs.items())]
    else:
        lines.append(f"No field differs from the `{preset_name}` preset (besides agent, seed, output and frames).")
    if evaluation is not None or posthoc_evaluation is None:
        lines += [""] + _eval_section(evaluation)
    if posthoc_evaluation is not None:
        lines += [""] + _eval_section(posthoc_evaluation, f"{POSTHOC_DIR}/{PROBE_EVAL}")
    probe_argument = ', probe="trained"' if ckpt.probe_state is not None else ""
    lines += [
        "",
        "## Files and loading",
        "",
        f"`{MODEL_FILE}` (agent weights), `{PROBE_FILE}` (QA probe, if any), `{HEAD_FILE}` (predictive head, "
        f"if any), `{CONFIG_FILE}`, `{TRAINER_FILE}`; "
        "no optimizer state, so it cannot be resumed.",
        "",
        "```python",
        "from agents.loading import load_agent  # or agents.checkpoint.load_checkpoint",
        "",
        f"agent = load_agent({json.dumps(str(out))}{probe_argument})",
        "```",
        "",
    ]
    return "\n".join(lines)


def _read_eval(path: str | Path) -> tuple[bytes, dict[str, Any]]:
    p = Path(path)
    try:
        raw = p.read_bytes()
        data = json.loads(raw)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{p}: not a readable JSON file ({e})") from e
    if not isinstance(data, dict):
        raise CheckpointError(
            f"{p}: expected one JSON object (agents.probing.evaluate --json), got {type(data).__name__}"
        )
    return raw, data


def _read_posthoc(folder: str | Path, ckpt: Checkpoint) -> dict[str, Any]:
    """A post-hoc probe folder's config.json; CheckpointError unless it loads and fits the run's agent."""
    probe = load_probe(folder)
    posthoc_temperature(folder)  # a damaged temperature is refused here, not by the server that loads the export
    if not ckpt.config.questions:
        raise CheckpointError(f"{ckpt.folder}: the run trained without questions; it cannot serve a QA probe")
    theirs, ours = probe.cfg, ckpt.config.probe
    pairs = [(k, getattr(theirs, k), getattr(ours, k)) for k in ("vocab_size", "decoder_layers", "decoder_hidden")]
    differ = [f"{k}: {a!r} (the run's {b!r})" for k, a, b in pairs if a != b]
    if differ:
        raise CheckpointError(f"{folder}: this probe does not read {ckpt.folder}'s agent ({', '.join(differ)})")
    return json.loads((Path(folder) / PROBE_CONFIG).read_text())


def _sort_evals(
    paths: Sequence[str | Path], has_probe: bool
) -> tuple[tuple[bytes, dict[str, Any]] | None, tuple[bytes, dict[str, Any]] | None]:
    """(online, post-hoc) evaluations from ``paths``, by the ``"probe"`` each records (absent: online)."""
    found: dict[str, tuple[bytes, dict[str, Any]]] = {}
    for path in paths:
        raw, data = _read_eval(path)
        kind = data.get("probe", "online")
        if kind not in ("online", "posthoc"):
            raise CheckpointError(f"{path}: unknown probe {kind!r} (expected 'online' or 'posthoc')")
        if kind in found:
            raise CheckpointError(f"{path}: a second evaluation of the {kind} probe; give --eval once per probe")
        if kind == "posthoc" and not has_probe:
            raise CheckpointError(f"{path}: it scores a post-hoc probe; pass that probe's folder with --probe")
        found[kind] = (raw, data)
    return found.get("online"), found.get("posthoc")


def export(
    source: str | Path,
    out: str | Path,
    eval_json: str | Path | Sequence[str | Path] | None = None,
    force: bool = False,
    probe: str | Path | None = None,
) -> Path:
    """Write the serving folder of ``source`` to ``out`` (see the module docstring); returns ``out``.

    ``eval_json``: one ``agents.evaluate --json`` file or several (one per probe); ``probe``: a post-hoc probe's
    folder (``agents.probe run --out``), copied to ``out/posthoc``."""
    ckpt = load_checkpoint(source)
    out = Path(out)
    if out.exists() and not force:
        raise CheckpointError(f"{out}: already exists; pass --force to replace it, or choose another --out")
    paths = [] if eval_json is None else [eval_json] if isinstance(eval_json, str | Path) else list(eval_json)
    evaluation, posthoc_evaluation = _sort_evals(paths, probe is not None)
    posthoc = _read_posthoc(probe, ckpt) if probe is not None else None
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    try:
        meta = {"format": FORMAT, "export": EXPORT_TAG, "source": str(ckpt.folder)}
        safetensors.torch.save_file(_contiguous(ckpt.model_state), str(tmp / MODEL_FILE), metadata=meta)
        if ckpt.probe_state is not None:
            probe_meta = {"format": FORMAT, "probe_config": json.dumps(asdict(ckpt.config.probe))}
            safetensors.torch.save_file(_contiguous(ckpt.probe_state), str(tmp / PROBE_FILE), metadata=probe_meta)
        if ckpt.head_state is not None:
            head_meta = {"format": FORMAT, "agent": ckpt.config.agent}
            safetensors.torch.save_file(_contiguous(ckpt.head_state), str(tmp / HEAD_FILE), metadata=head_meta)
        for name in (CONFIG_FILE, TRAINER_FILE):
            shutil.copyfile(ckpt.folder / name, tmp / name)
        if online_calibration(ckpt.folder) is not None:  # checked: a damaged one is refused, not shipped
            shutil.copyfile(ckpt.folder / ONLINE_CALIBRATION, tmp / ONLINE_CALIBRATION)
        if evaluation is not None:
            (tmp / EVAL_FILE).write_bytes(evaluation[0])
        if posthoc is not None:
            (tmp / POSTHOC_DIR).mkdir()
            for name in (PROBE_WEIGHTS, PROBE_CONFIG):
                shutil.copyfile(Path(probe) / name, tmp / POSTHOC_DIR / name)  # type: ignore[arg-type]
            if posthoc_evaluation is not None:
                (tmp / POSTHOC_DIR / PROBE_EVAL).write_bytes(posthoc_evaluation[0])
        online_report = evaluation[1] if evaluation else None
        posthoc_report = posthoc_evaluation[1] if posthoc_evaluation else None
        (tmp / README_FILE).write_text(readme(ckpt, online_report, out, posthoc, posthoc_report))
        for path in (tmp, *tmp.rglob("*")):  # mkdtemp and safetensors leave them private; a serving folder is shared
            path.chmod(0o755 if path.is_dir() else 0o644)
        _replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _contiguous(state: dict[str, Any]) -> dict[str, Any]:
    return {k: v.detach().cpu().contiguous() for k, v in state.items()}


def _replace(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` to ``out``, swapping an existing ``out`` away first (``--force``)."""
    if out.exists():
        stale = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
        os.replace(out, stale / out.name)
        os.replace(tmp, out)
        shutil.rmtree(stale)
    else:
        os.replace(tmp, out)


@dataclass(frozen=True)
class ExportConfig:
    """Where an export goes and what it ships beside the model."""

    out: str
    """Folder to write, e.g. checkpoints/lstm_cpu_distinct_s1."""
    eval: tuple[str, ...] = ()
    """agents.probing.evaluate --json output to copy as eval.json (one of the post-hoc probe, agents.evaluate
    --probe posthoc, goes to posthoc/eval.json); once per probe."""
    probe: str | None = None
    """A post-hoc probe's folder (agents.probe run --out) to ship as posthoc/."""
    force: bool = False
    """Replace --out if it exists."""
    calibrate: int = 0
    """Held-out episodes per level to fit the exported probes' temperatures on, and as many to check them on
    (agents.probe calibrate); 0: ship the source's, if any."""

    def __post_init__(self) -> None:
        if self.calibrate < 0:
            raise ValueError(f"ExportConfig.calibrate must be >= 0, got {self.calibrate}")


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line and export; a bad checkpoint or eval file exits with its message."""
    parser = argparse.ArgumentParser(prog="python -m agents.export", description=__doc__.split("\n\n")[0])
    parser.add_argument("source", metavar="RUN_OR_CHECKPOINT", help="run folder, checkpoint folder or its .safetensors")
    repeated = {"action": "append", "nargs": None, "type": str}  # --eval A.json --eval B.json
    config_arguments(parser, ExportConfig, options={"out": {"required": True}, "eval": repeated}, title="the export")
    cfg, args = parse_config(parser, ExportConfig, argv)
    try:
        folder = export(args.source, cfg.out, list(cfg.eval), cfg.force, cfg.probe)
        if cfg.calibrate:
            from agents.probing.calibrate import CalibrateConfig, calibrate, format_report

            report = calibrate(folder, CalibrateConfig(episodes=cfg.calibrate, check_episodes=cfg.calibrate))
            print(format_report(report), file=sys.stderr)
            fitted = ", ".join(f"{name} probe T = {r['temperature']:.3g}" for name, r in report["probes"].items())
            with (folder / README_FILE).open("a") as f:
                f.write(f"\n## Calibration\n\nFitted at export (`agents.probe calibrate`, {cfg.calibrate} held-out "
                        f"episodes per level, as many to check): {fitted}.\n")  # fmt: skip
    except CheckpointError as e:
        sys.exit(f"error: {e}")
    print(f"exported {args.source} to {folder}", file=sys.stderr)


if __name__ == "__main__":
    main()

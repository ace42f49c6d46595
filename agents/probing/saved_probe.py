"""A post-hoc probe on disk: the folder ``agents.probe run --out`` writes and everything else reads.

``probe.safetensors`` (the :class:`agents.probe.QAProbe` state_dict, its config in the metadata) and ``config.json``
(``{"format", "probe": ProbeConfig, "result": the run's report}``).  Saved beside a checkpoint as
``<checkpoint>/posthoc`` (:data:`POSTHOC_DIR`; ``agents.export --probe DIR`` copies one there), it is the web
app's second probe and what ``agents.evaluate --probe posthoc`` scores.  Below both :mod:`agents.probing.posthoc`
(which trains it) and :mod:`agents.probing.evaluate` (which scores it).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import safetensors
import safetensors.torch

from agents.checkpoint import CheckpointError
from agents.probe import ProbeConfig, QAProbe

PROBE_FORMAT = "probing-emergent-semantics/posthoc-probe/1"
PROBE_WEIGHTS, PROBE_CONFIG = "probe.safetensors", "config.json"
POSTHOC_DIR = "posthoc"
"""A post-hoc probe saved beside a checkpoint (``agents.probe run --out <checkpoint>/posthoc``)."""
PROBE_EVAL = "eval.json"
"""``agents.evaluate --probe posthoc``'s JSON on this probe, beside it (``agents.export --eval`` puts it there)."""


def save_probe(folder: str | Path, probe: QAProbe, result: dict[str, Any]) -> Path:
    """Write a trained post-hoc probe: ``probe.safetensors`` (its state_dict) and ``config.json`` (config, report).

    An evaluation left in the folder (:data:`PROBE_EVAL`) scored the probe this one replaces, so it is removed."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / PROBE_EVAL).unlink(missing_ok=True)
    weights = {k: v.detach().cpu().contiguous() for k, v in probe.state_dict().items()}
    probe_cfg = asdict(probe.cfg)
    safetensors.torch.save_file(
        weights, str(folder / PROBE_WEIGHTS), metadata={"format": PROBE_FORMAT, "probe_config": json.dumps(probe_cfg)}
    )
    config = {"format": PROBE_FORMAT, "probe": probe_cfg, "result": result}
    (folder / PROBE_CONFIG).write_text(json.dumps(config, indent=2) + "\n")
    return folder


def load_probe(folder: str | Path) -> QAProbe:
    """A probe saved by :func:`save_probe`; :class:`CheckpointError` if the folder is missing or damaged."""
    folder = Path(folder)
    try:
        config = json.loads((folder / PROBE_CONFIG).read_text())
        probe = QAProbe(ProbeConfig(**config["probe"]))
        probe.load_state_dict(safetensors.torch.load_file(str(folder / PROBE_WEIGHTS)), strict=True)
    except (OSError, KeyError, TypeError, ValueError, RuntimeError, safetensors.SafetensorError) as e:
        raise CheckpointError(f"{folder}: not a saved post-hoc probe ({type(e).__name__}: {e})") from e
    return probe.eval()

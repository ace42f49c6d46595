"""Checkpoints without pickles: safetensors for tensors, JSON for everything else.

A checkpoint is a folder ``<run>/checkpoints/<updates, 8 digits>/`` holding

* ``model.safetensors``: the agent's weights (``state_dict`` names), the file to hand to
  :func:`load_checkpoint` or ``agents.probing.evaluate`` (its folder works too);
* ``state.safetensors``: the optimizer's tensors (``optimizer/<param index>/<name>``), each
  auxiliary loss's state (``aux/<index>/<name>``) and the learner's torch RNG state
  (``rng/torch``); its metadata holds the optimizer's non-tensor state as JSON;
* ``trainer.json``: the counters (frames, updates, episodes, elapsed seconds);
* ``config.json``: ``{"train": TrainConfig.to_dict(), "env": EnvConfig.to_dict()}``.

An *exported* serving folder (:mod:`agents.training.export`) holds ``model.safetensors`` (its metadata tagged
``"export": "serving"``), ``probe.safetensors`` (the online-trained QA probe, when the run had
questions), ``config.json``, ``trainer.json``, ``README.md`` and optionally ``eval.json``, and no
``state.safetensors``: :func:`load_checkpoint` reads it with empty optimizer and auxiliary state
(``exported=True``), and :func:`restore` / :func:`latest_checkpoint` refuse to resume or train into it.

:attr:`Checkpoint.probe_state` is the QA probe's weights in either kind of folder, keyed as
:class:`agents.probe.QAProbe`'s own ``state_dict`` (``question_encoder.*``, ``decoder.*``,
``answer_mlp.*``): in a training checkpoint they are the auxiliary state of the
:class:`agents.auxiliary.ProbeAuxLoss` -- the last auxiliary loss of a run with questions
(:func:`agents.training.train.make_auxiliary_losses`) -- which wraps the probe as ``.probe``, so the
``probe.`` prefix of its keys is stripped.

Loading can therefore never execute code.  Writes are atomic twice over: each file is written
to a temporary name and ``os.replace``-d, inside a temporary folder that is itself renamed into
place once complete, so a run killed mid-save leaves the previous checkpoint intact.  Any
missing, truncated or malformed file raises :class:`CheckpointError` naming the file.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import safetensors
import safetensors.torch
import torch
from torch import nn

from agents.config import TrainConfig

MODEL_FILE, STATE_FILE, TRAINER_FILE, CONFIG_FILE = (
    "model.safetensors",
    "state.safetensors",
    "trainer.json",
    "config.json",
)
PROBE_FILE = "probe.safetensors"  # exported folders only
HEAD_FILE = "head.safetensors"  # exported folders only: a predictive agent's simulation network and its model
PREDICTIVE_AGENTS = ("cpca", "simcore")  # agents whose first auxiliary loss is a predictive head
FORMAT = "probing-emergent-semantics/checkpoint/1"
EXPORT_TAG = "serving"  # model.safetensors metadata "export" of an exported folder
PROBE_PREFIX = "probe."  # ProbeAuxLoss holds its QAProbe as .probe
KEEP = 2  # checkpoints kept per run; older ones are deleted after a successful save


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or does not fit; the message names the file and the problem."""


@dataclass
class TrainingCounters:
    """Progress of a run, restored exactly on ``--resume``."""

    frames: int = 0
    """Frames consumed by the learner (T x B per update)."""
    updates: int = 0
    """Learner updates taken."""
    episodes: int = 0
    """Episodes the actors finished."""
    elapsed_seconds: float = 0.0
    """Wall-clock seconds of training, summed over resumed sessions."""


@dataclass
class Checkpoint:
    """Everything :func:`load_checkpoint` read from one checkpoint folder."""

    folder: Path
    config: TrainConfig
    env_config: dict[str, Any]
    model_state: dict[str, torch.Tensor]
    optimizer_state: dict[str, Any]
    aux_states: list[dict[str, torch.Tensor]]
    rng_state: torch.Tensor | None
    counters: TrainingCounters
    probe_state: dict[str, torch.Tensor] | None = None
    """The QA probe's ``QAProbe.state_dict()`` (see the module docstring), None if the run has no probe."""
    head_state: dict[str, torch.Tensor] | None = None
    """A predictive agent's head (its first auxiliary loss: the simulation network and ConvDRAW or the CPC|A
    discriminator, GECO's statistics included), as that loss's ``state_dict``; None for other agents and for
    exports written before heads were exported."""
    exported: bool = False
    """An exported serving folder: no optimizer, auxiliary or RNG state; it cannot be resumed."""


# ----------------------------------------------------------------------------- writing
def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _json_bytes(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode()


def tensor_dict(state: Mapping[str, Any], prefix: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Split a (nested) state into tensors keyed ``prefix + path`` and a JSON-ready remainder."""
    tensors: dict[str, torch.Tensor] = {}
    rest: dict[str, Any] = {}
    for key, value in state.items():
        if isinstance(value, torch.Tensor):
            tensors[f"{prefix}{key}"] = value.detach().cpu().contiguous()
        elif isinstance(value, Mapping):
            sub_tensors, sub_rest = tensor_dict(value, f"{prefix}{key}/")
            tensors.update(sub_tensors)
            if sub_rest:
                rest[str(key)] = sub_rest
        else:
            rest[str(key)] = value
    return tensors, rest


def _state_file_bytes(optimizer: torch.optim.Optimizer, aux_losses: Sequence[Any]) -> bytes:
    opt_state = optimizer.state_dict()
    tensors, opt_rest = tensor_dict(opt_state["state"], "optimizer/")
    for i, aux in enumerate(aux_losses):
        aux_tensors, aux_rest = tensor_dict(aux.state_dict(), f"aux/{i}/")
        if aux_rest:
            raise TypeError(
                f"auxiliary loss {i} has non-tensor state {sorted(aux_rest)}; checkpoints hold tensors only"
            )
        tensors.update(aux_tensors)
    tensors["rng/torch"] = torch.get_rng_state()
    metadata = {
        "format": FORMAT,
        "optimizer_param_groups": json.dumps(opt_state["param_groups"]),
        "optimizer_other_state": json.dumps(opt_rest),
        "num_aux_losses": str(len(aux_losses)),
    }
    return safetensors.torch.save(tensors, metadata=metadata)


def save_checkpoint(
    run_dir: str | os.PathLike,
    cfg: TrainConfig,
    env_config: Mapping[str, Any],
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    aux_losses: Sequence[Any],
    counters: TrainingCounters,
) -> Path:
    """Write a checkpoint to ``<run_dir>/checkpoints/<updates>/`` atomically; returns its folder."""
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=".tmp-"))
    try:
        weights = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
        atomic_write(tmp / MODEL_FILE, safetensors.torch.save(weights, metadata={"format": FORMAT}))
        atomic_write(tmp / STATE_FILE, _state_file_bytes(optimizer, aux_losses))
        atomic_write(tmp / TRAINER_FILE, _json_bytes({"format": FORMAT, **asdict(counters)}))
        atomic_write(tmp / CONFIG_FILE, _json_bytes({"train": cfg.to_dict(), "env": dict(env_config)}))
        final = root / f"{counters.updates:08d}"
        if final.exists():  # a second save at the same update count: swap the old one out first
            stale = Path(tempfile.mkdtemp(dir=root, prefix=".old-"))
            os.replace(final, stale / final.name)
            shutil.rmtree(stale)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for old in list_checkpoints(run_dir)[:-KEEP]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def list_checkpoints(run_dir: str | os.PathLike) -> list[Path]:
    """The complete checkpoint folders of a run, oldest first (temporary folders are ignored)."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.isdigit())


def is_export(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` is an exported serving folder (its model.safetensors is tagged as an export)."""
    path = Path(folder) / MODEL_FILE
    if not path.is_file():
        return False
    try:
        with safetensors.safe_open(str(path), framework="pt") as f:
            return (f.metadata() or {}).get("export") == EXPORT_TAG
    except (safetensors.SafetensorError, OSError, ValueError):
        return False


def _export_error(folder: Path) -> CheckpointError:
    return CheckpointError(
        f"{folder}: an exported serving checkpoint (agents.export) holds no optimizer or auxiliary state, so it "
        "cannot be resumed or trained into; resume from the training run's folder (runs/NAME) instead, or "
        "train into another --out"
    )


def latest_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The newest checkpoint folder of a run, or None; CheckpointError if ``run_dir`` is an exported folder."""
    if is_export(run_dir):
        raise _export_error(Path(run_dir))
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


# ----------------------------------------------------------------------------- reading
def read_tagged_safetensors(
    path: Path,
    expected_format: str,
    error: type[ValueError] = CheckpointError,
    missing: str = "file is missing",
) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and metadata of a safetensors file whose metadata ``format`` tag must be ``expected_format``.

    Raises ``error`` naming the file if it is missing (with the ``missing`` message), truncated, malformed
    or tagged otherwise.
    """
    if not path.is_file():
        raise error(f"{path}: {missing}")
    try:
        tensors = safetensors.torch.load(path.read_bytes())
        with safetensors.safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
    except (safetensors.SafetensorError, OSError, ValueError) as e:
        raise error(f"{path}: not a readable safetensors file, truncated or corrupted ({e})") from e
    if metadata.get("format") != expected_format:
        raise error(f"{path}: format tag is {metadata.get('format')!r}, expected {expected_format!r}")
    return tensors, metadata


def _read_safetensors(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and metadata of a checkpoint's safetensors file; CheckpointError if missing, truncated or malformed."""
    return read_tagged_safetensors(path, FORMAT)


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError(f"{path}: file is missing")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: not valid JSON, truncated or corrupted ({e})") from e
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _nest(tensors: Mapping[str, torch.Tensor], prefix: str) -> dict[str, Any]:
    """``{prefix + "a/b": t}`` -> ``{"a": {"b": t}}`` for the keys under ``prefix``."""
    out: dict[str, Any] = {}
    for key, value in tensors.items():
        if key.startswith(prefix):
            *path, name = key[len(prefix) :].split("/")
            target = out
            for part in path:
                target = target.setdefault(part, {})
            target[name] = value
    return out


def _merge(into: dict[str, Any], extra: Mapping[str, Any]) -> None:
    for key, value in extra.items():
        if isinstance(value, Mapping):
            _merge(into.setdefault(key, {}), value)
        else:
            into[key] = value


def read_optimizer_state(
    tensors: Mapping[str, torch.Tensor], metadata: Mapping[str, str], path: Path
) -> dict[str, Any]:
    try:
        groups = json.loads(metadata["optimizer_param_groups"])
        state = _nest(tensors, "optimizer/")
        _merge(state, json.loads(metadata["optimizer_other_state"]))
        groups = [{k: tuple(v) if isinstance(v, list) and k != "params" else v for k, v in g.items()} for g in groups]
        return {"state": {int(k): v for k, v in state.items()}, "param_groups": groups}
    except (KeyError, ValueError, TypeError, AttributeError) as e:
        raise CheckpointError(f"{path}: malformed optimizer state ({type(e).__name__}: {e})") from e


def resolve_checkpoint_folder(path: str | os.PathLike) -> Path:
    """A checkpoint folder from its folder, its ``model.safetensors`` or a run folder (its latest checkpoint)."""
    p = Path(path)
    if p.suffix == ".safetensors":
        if not p.is_file():
            raise CheckpointError(f"{p}: file is missing")
        return p.parent
    if not p.is_dir():
        raise CheckpointError(f"{p}: no such checkpoint folder or .safetensors file")
    if not (p / MODEL_FILE).exists() and (p / "checkpoints").is_dir():
        latest = latest_checkpoint(p)
        if latest is None:
            raise CheckpointError(f"{p}: run folder has no complete checkpoint under checkpoints/")
        return latest
    return p


def _probe_from_aux(config: TrainConfig, aux_states: list[dict[str, Any]]) -> dict[str, torch.Tensor] | None:
    """The QAProbe weights inside the ProbeAuxLoss state (the last auxiliary loss), prefix stripped."""
    if not config.questions or not aux_states:
        return None
    state = aux_states[-1]
    if not state or not all(key.startswith(PROBE_PREFIX) for key in state):
        return None
    return {key[len(PROBE_PREFIX) :]: value for key, value in state.items()}


def _read_config(folder: Path) -> tuple[TrainConfig, dict[str, Any], TrainingCounters]:
    trainer = _read_json(folder / TRAINER_FILE)
    config = _read_json(folder / CONFIG_FILE)
    try:
        counters = TrainingCounters(**{k: v for k, v in trainer.items() if k != "format"})
    except TypeError as e:
        raise CheckpointError(f"{folder / TRAINER_FILE}: unexpected counters ({e})") from e
    try:
        train_cfg = TrainConfig.from_dict(config["train"])
        env_cfg = dict(config["env"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{folder / CONFIG_FILE}: not a training config ({type(e).__name__}: {e})") from e
    return train_cfg, env_cfg, counters


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Read a training checkpoint or an exported folder (see :func:`resolve_checkpoint_folder` for ``path``).

    Raises :class:`CheckpointError` naming the file that is missing, truncated or malformed.
    """
    folder = resolve_checkpoint_folder(path)
    model_state, model_metadata = _read_safetensors(folder / MODEL_FILE)
    train_cfg, env_cfg, counters = _read_config(folder)
    if model_metadata.get("export") == EXPORT_TAG:
        probe_state = _read_safetensors(folder / PROBE_FILE)[0] if (folder / PROBE_FILE).exists() else None
        head_state = _read_safetensors(folder / HEAD_FILE)[0] if (folder / HEAD_FILE).exists() else None
        return Checkpoint(
            folder=folder,
            config=train_cfg,
            env_config=env_cfg,
            model_state=model_state,
            optimizer_state={},
            aux_states=[],
            rng_state=None,
            counters=counters,
            probe_state=probe_state,
            head_state=head_state,
            exported=True,
        )
    state_tensors, metadata = _read_safetensors(folder / STATE_FILE)
    aux_states = [_nest(state_tensors, f"aux/{i}/") for i in range(int(metadata.get("num_aux_losses", "0")))]
    return Checkpoint(
        folder=folder,
        config=train_cfg,
        env_config=env_cfg,
        model_state=model_state,
        optimizer_state=read_optimizer_state(state_tensors, metadata, folder / STATE_FILE),
        aux_states=aux_states,
        rng_state=state_tensors.get("rng/torch"),
        counters=counters,
        probe_state=_probe_from_aux(train_cfg, aux_states),
        head_state=aux_states[0] if train_cfg.agent in PREDICTIVE_AGENTS and aux_states else None,
    )


def restore(
    checkpoint: Checkpoint, model: nn.Module, optimizer: torch.optim.Optimizer, aux_losses: Sequence[Any]
) -> None:
    """Load a checkpoint's weights, optimizer, auxiliary states and RNG into live objects, exactly.

    An exported folder raises :class:`CheckpointError`: it has no optimizer or auxiliary state to restore.
    """
    if checkpoint.exported:
        raise _export_error(checkpoint.folder)
    try:
        model.load_state_dict(checkpoint.model_state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{checkpoint.folder / MODEL_FILE}: does not fit the model ({e})") from e
    state_file = checkpoint.folder / STATE_FILE
    if len(checkpoint.aux_states) != len(aux_losses):
        raise CheckpointError(
            f"{state_file}: holds {len(checkpoint.aux_states)} auxiliary losses, the run has {len(aux_losses)}"
        )
    try:
        optimizer.load_state_dict(checkpoint.optimizer_state)
        for aux, state in zip(aux_losses, checkpoint.aux_states, strict=True):
            aux.load_state_dict(state)
        if checkpoint.rng_state is not None:
            torch.set_rng_state(checkpoint.rng_state)
    except (RuntimeError, ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{state_file}: does not fit the run ({type(e).__name__}: {e})") from e

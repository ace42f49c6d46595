"""A copy of the shipped checkpoint (its files linked, not copied) with a small audit of its own (``app.audit``).

The trust views' tests (issue 33) read what an audit wrote; this one is made by the tool itself, on few rooms, so
that the tests check the tool and the routes together and do not depend on the shipped ``audit.json``.
"""

from __future__ import annotations

import os
from pathlib import Path

from app.audit import AuditConfig, audit
from app.settings import default_checkpoint

CHECKPOINT = default_checkpoint()
assert CHECKPOINT is not None, "the shipped checkpoint is committed under checkpoints/"
LEVELS = ("color", "existence_shape")
CONFIG = AuditConfig(episodes=4, levels=LEVELS, batch_size=4, top=5, write_every=3600)


def _link_tree(source: Path, target: Path) -> None:
    target.mkdir(parents=True)
    for entry in source.iterdir():
        if entry.name == "audit.json":
            continue  # the shipped audit is replaced by this copy's own
        if entry.is_dir():
            _link_tree(entry, target / entry.name)
        else:
            os.symlink(entry.resolve(), target / entry.name)


def audited_checkpoint(root: Path) -> tuple[Path, dict]:
    """``root/audited``: the shipped agent's files, and an audit of :data:`CONFIG` written by ``python -m app.audit``'s
    own function (with every logit kept in ``root/logits.npz``); the folder and the report."""
    folder = root / "audited"
    _link_tree(Path(CHECKPOINT), folder)
    report = audit(folder, CONFIG, out=folder / "audit.json", logits_path=root / "logits.npz")
    return folder, report

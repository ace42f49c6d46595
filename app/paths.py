"""Names that arrive over HTTP turned into paths that cannot leave their folder.

:func:`safe_child` is the one check every route uses before it reads or writes a file whose
name a client chose (recordings today, checkpoints if an API ever takes one): the name must
match a strict pattern -- letters, digits, ``_`` and ``-``, no dots, no separators -- and the
resolved path must still lie inside the folder, so ``../x``, ``/etc/passwd``, ``a/b``,
``..`` or a symbolic link pointing out are all refused with a message that says what to send.
"""

from __future__ import annotations

import re
from pathlib import Path

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
"""A file name a client may choose: 1-64 letters, digits, ``_`` or ``-``, starting with a letter or digit."""


class UnsafeNameError(ValueError):
    """A name that is not a plain file name of the folder (the routes answer 422 with this message)."""


def check_name(name: str, what: str = "name") -> str:
    """``name`` if it matches :data:`NAME_PATTERN`, else :class:`UnsafeNameError` saying what is allowed."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise UnsafeNameError(
            f"invalid {what} {name!r}: use 1-64 letters, digits, '_' or '-' (starting with a letter or digit), "
            "without dots, slashes or a file extension"
        )
    return name


def safe_child(root: str | Path, name: str, suffix: str = "", what: str = "name") -> Path:
    """The path ``root / (name + suffix)``, checked to be a plain child of ``root``.

    Raises :class:`UnsafeNameError` when ``name`` does not match :data:`NAME_PATTERN` or when the
    resolved path (symbolic links followed) is not directly inside the resolved ``root``.
    """
    check_name(name, what)
    base = Path(root).resolve()
    path = (base / f"{name}{suffix}").resolve()
    if path.parent != base:
        raise UnsafeNameError(f"invalid {what} {name!r}: it resolves outside its folder")  # no path in replies
    return path

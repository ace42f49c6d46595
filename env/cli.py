"""Command lines generated from config dataclasses: one flag per field, its help the field's docstring.

Every tool of the project (``env``, ``agents``, ``app``, ``lab``) builds its flags here, so that they read alike:
:func:`config_arguments` adds a flag per leaf field of a dataclass (nested sections flattened),
:func:`replace_arguments` puts the given ones into a base config, and :func:`parse_config` does both and turns a
value the config refuses into a one-line usage error.  The module sits in ``env`` because ``env`` is the layer every
other imports (``env`` must not import ``agents``); it imports nothing else of the project.

    @dataclass(frozen=True)
    class DemoConfig:
        seed: int = 0
        \"\"\"Room and policy seed.\"\"\"

    parser = argparse.ArgumentParser()
    config_arguments(parser, DemoConfig)             # --seed SEED  Room and policy seed. (default: 0)
    cfg, args = parse_config(parser, DemoConfig(), argv)
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import re
import textwrap
import types
import typing
from collections.abc import Collection, Mapping, Sequence
from dataclasses import fields, replace
from functools import cache
from typing import Any, Literal, TypeVar

C = TypeVar("C")

_NONE = "none"
"""What an optional field's flag parses ``none`` to (unset flags stay None, so None cannot mark it)."""
_DEST = "cfg."
"""Prefix of the namespace attribute of a config flag (``cfg.net.lstm_size``), apart from a tool's other flags."""


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The one-line docstring under each field of a dataclass, read from its source."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                docs[node.target.id] = str(after.value.value).strip()
    return docs


def _leaf_fields(cls: type, prefix: str = "") -> list[tuple[str, Any, str]]:
    """(dotted name, type hint, docstring) of every non-dataclass field, nested sections flattened."""
    hints, docs, out = typing.get_type_hints(cls), field_docs(cls), []
    for f in fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out += _leaf_fields(hint, f"{prefix}{f.name}.")
        else:
            out.append((prefix + f.name, hint, docs.get(f.name, "")))
    return out


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _items(text: str, inner: type) -> list[Any]:
    """One word of a tuple field's flag: comma-separated items, each parsed by ``inner``."""
    return [inner(item) for item in text.split(",") if item]


def config_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    *,
    skip: Collection[str] = (),
    only: Sequence[str] | None = None,
    flags: Mapping[str, str] | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    dotted: bool = False,
    title: str | None = None,
    base: Any = None,
) -> None:
    """Add a flag per leaf field of the dataclass ``cls`` (nested sections flattened), its help the docstring.

    The flag is ``--field-name`` (``--section.field_name`` with ``dotted``, which also makes booleans take a
    value, ``true`` or ``false``, instead of ``--name`` / ``--no-name``), or ``flags[name]``; ``options[name]``
    adds or replaces :meth:`~argparse.ArgumentParser.add_argument` keywords (``choices``, ``metavar``, ``help``).
    A ``Literal`` field gets its values as choices, a tuple field takes one or more words of comma-separated
    items, an optional field also takes ``none``.  Unset flags stay None, so that :func:`replace_arguments`
    keeps the base config's values; the help gives the defaults of ``base`` (an instance of ``cls``; default: the
    dataclass's own).  Fields named in ``skip`` (dotted names) get no flag; with ``only``, just the fields it
    names do, in its order.  Two dataclasses may share a parser unless they share a field name (a ``ValueError``:
    both flags would land in one place).
    """
    group = parser.add_argument_group(title or f"{cls.__name__} fields")
    leaves = {name: (hint, doc) for name, hint, doc in _leaf_fields(cls)}
    unknown = sorted(set(only or ()) - set(leaves))
    if unknown:
        raise ValueError(f"{cls.__name__} has no fields {unknown}")
    defaults = _leaf_defaults(cls) if base is None else _leaf_values(base)
    taken = {action.dest for action in parser._actions}
    for name in only if only is not None else list(leaves):
        if name in skip:
            continue
        if _DEST + name in taken:
            raise ValueError(f"{cls.__name__}.{name}: another config on this parser has a field of that name")
        hint, doc = leaves[name]
        text = _plain(doc)
        if not dotted and name in defaults:
            text += f" (default: {_show(defaults[name])})"
        kwargs: dict[str, Any] = {"default": None, "help": text.replace("%", "%%")}
        optional = typing.get_origin(hint) in (typing.Union, types.UnionType)
        if optional:
            (hint,) = [t for t in typing.get_args(hint) if t is not type(None)]
        if typing.get_origin(hint) is Literal:
            kwargs["choices"] = typing.get_args(hint)
        elif typing.get_origin(hint) is tuple:
            inner = typing.get_args(hint)[0]
            kwargs.update(nargs="+", type=lambda text, inner=inner: _items(text, inner))
        elif hint is bool and not dotted:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif optional:  # an optional value: "none" unsets it
            kwargs["type"] = lambda text, inner=hint: _NONE if text.lower() == _NONE else inner(text)
        else:
            kwargs["type"] = _parse_bool if hint is bool else hint
        kwargs.update((options or {}).get(name, {}))
        flag = (flags or {}).get(name) or (f"--{name}" if dotted else f"--{name.replace('_', '-')}")
        takes_value = kwargs.get("action", "store") in ("store", "append", "extend")
        if takes_value and "choices" not in kwargs:  # choices show as {a,b,c}
            kwargs.setdefault("metavar", flag.lstrip("-").split(".")[-1].replace("-", "_").upper())
        group.add_argument(flag, dest=_DEST + name, **kwargs)


def _plain(doc: str) -> str:
    """A docstring as help text: Sphinx roles and literal quotes dropped (``:class:`~a.B``` -> ``B``)."""
    doc = re.sub(r":\w+:`~[\w.]*?(\w+)`", r"\1", doc)
    return " ".join(re.sub(r":\w+:`([^`]+)`", r"\1", doc).replace("``", "").split())


def _leaf_defaults(cls: type) -> dict[str, Any]:
    """The default of every top-level field of ``cls`` that has one and is not a section."""
    hints, out = typing.get_type_hints(cls), {}
    for f in fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            continue
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def _leaf_values(cfg: Any) -> dict[str, Any]:
    """The value of every top-level field of the dataclass instance ``cfg`` that is not a section."""
    return {f.name: getattr(cfg, f.name) for f in fields(cfg) if not dataclasses.is_dataclass(getattr(cfg, f.name))}


def _show(value: Any) -> str:
    if value is None:
        return _NONE
    if isinstance(value, tuple):
        return ",".join(map(str, value)) if value else "none"
    return str(value)


def given_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """The config flags of :func:`config_arguments` that were given, by dotted field name, as field values."""
    out = {}
    for key, value in vars(args).items():
        if key.startswith(_DEST) and value is not None:
            if isinstance(value, list):  # a tuple field: words of comma-separated items
                value = tuple(item for word in value for item in (word if isinstance(word, list) else [word]))
            out[key[len(_DEST) :]] = None if value is _NONE else value
    return out


def replace_arguments(cfg: C, args: argparse.Namespace, **values: Any) -> C:
    """``cfg`` (a dataclass, nested sections included) with every flag of :func:`config_arguments` that was given.

    ``values`` (top-level fields) are set too, before the flags: a tool's own defaults, which a flag overrides.
    Flags of another dataclass on the same parser (a tool may have two) are left to that one.
    """
    names = {f.name for f in fields(cfg)}
    given = {k: v for k, v in given_arguments(args).items() if k.split(".", 1)[0] in names}
    return _replace_nested(cfg, {**values, **given})


def _replace_nested(cfg: C, values: Mapping[str, Any]) -> C:
    direct = {k: v for k, v in values.items() if "." not in k}
    for section in {k.split(".", 1)[0] for k in values if "." in k}:
        inner = {k.split(".", 1)[1]: v for k, v in values.items() if k.startswith(section + ".")}
        direct[section] = _replace_nested(getattr(cfg, section), inner)
    return replace(cfg, **direct) if direct else cfg  # type: ignore[type-var]


def parse_config(
    parser: argparse.ArgumentParser, cfg: C | type[C], argv: Sequence[str] | None = None, **values: Any
) -> tuple[C, argparse.Namespace]:
    """Parse ``argv``; ``cfg`` with the given config flags (and ``values``) put in, and the namespace.

    ``cfg`` may be the dataclass itself when it has fields without defaults (flags with ``required`` options):
    it is then built from the given flags alone (no nested sections).  A value the config refuses (its
    ``__post_init__`` raises ``ValueError`` or ``TypeError``) is a usage error: the message on one line after
    the usage, exit status 2, as for a value argparse refuses.
    """
    args = parser.parse_args(argv)
    try:
        if isinstance(cfg, type):
            names = {f.name for f in fields(cfg)}
            given = {k: v for k, v in given_arguments(args).items() if k in names}
            return cfg(**{**values, **given}), args
        return replace_arguments(cfg, args, **values), args
    except (ValueError, TypeError) as e:
        parser.error(str(e))

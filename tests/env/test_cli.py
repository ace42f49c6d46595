"""env/cli.py: the one helper every tool builds its flags with, from a config dataclass."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Literal

import pytest

from env.cli import config_arguments, given_arguments, parse_config, replace_arguments


@dataclass(frozen=True)
class Inner:
    """A nested section."""

    width: int = 4
    """Units per layer."""
    mode: Literal["a", "b"] = "a"
    """Which mode."""


@dataclass(frozen=True)
class Outer:
    """A tool's settings."""

    room: str = "paper"
    """Room preset (100% of it)."""
    seed: int | None = None
    """Seed; none draws one."""
    sizes: tuple[int, ...] = (1, 2)
    """Sizes, comma-separated."""
    fast: bool = False
    """Go fast."""
    inner: Inner = field(default_factory=Inner)
    """The section."""

    def __post_init__(self) -> None:
        if self.room == "bad":
            raise ValueError("room 'bad' is refused")


@dataclass(frozen=True)
class Other:
    """A second config on the same parser."""

    steps: int = 3
    """Steps."""


def _parser(**kwargs) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tool")
    config_arguments(p, Outer, **kwargs)
    return p


def test_a_flag_per_leaf_field_its_help_the_docstring_and_the_default():
    text = _parser().format_help()
    for flag in ("--room ROOM", "--seed SEED", "--sizes SIZES", "--fast, --no-fast", "--inner.width", "--inner.mode"):
        assert flag in text, flag
    assert "Room preset (100% of it). (default: paper)" in text and "(default: 1,2)" in text
    assert "Seed; none draws one. (default: none)" in text


def test_given_flags_replace_the_base_and_unset_ones_keep_it():
    args = _parser().parse_args(["--sizes", "3,4", "5", "--fast", "--inner.width", "8", "--seed", "none"])
    cfg = replace_arguments(Outer(seed=7, room="cpu"), args)
    assert cfg == Outer(room="cpu", seed=None, sizes=(3, 4, 5), fast=True, inner=Inner(width=8))
    assert replace_arguments(Outer(room="cpu"), _parser().parse_args([])) == Outer(room="cpu")
    assert given_arguments(_parser().parse_args(["--room", "x"])) == {"room": "x"}


def test_dotted_flags_take_booleans_as_values():
    p = _parser(dotted=True)
    assert replace_arguments(Outer(), p.parse_args(["--fast", "true", "--inner.mode", "b"])).fast is True
    with pytest.raises(SystemExit):
        p.parse_args(["--inner.mode", "c"])  # a Literal's values are its choices


def test_only_picks_and_orders_the_flags_and_flags_renames_them():
    p = _parser(only=("seed", "room"), flags={"room": "--where"}, options={"room": {"choices": ["paper", "cpu"]}})
    text = p.format_help()
    assert text.index("--seed") < text.index("--where {paper,cpu}") and "--sizes" not in text
    assert replace_arguments(Outer(), p.parse_args(["--where", "cpu"])).room == "cpu"
    with pytest.raises(ValueError, match="no fields"):
        _parser(only=("nope",))


def test_base_gives_the_defaults_the_help_shows():
    assert "Go fast. (default: True)" in _parser(base=Outer(fast=True)).format_help()


def test_a_value_the_config_refuses_is_a_one_line_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        parse_config(_parser(), Outer(), ["--room", "bad"])
    assert e.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == "tool: error: room 'bad' is refused"


def test_two_configs_share_a_parser_each_taking_its_own_flags():
    p = _parser(only=("room",))
    config_arguments(p, Other)
    args = p.parse_args(["--room", "cpu", "--steps", "5"])
    assert replace_arguments(Outer(), args).room == "cpu" and replace_arguments(Other(), args) == Other(steps=5)
    with pytest.raises(ValueError, match="field of that name"):
        config_arguments(p, Outer, only=("room",), flags={"room": "--where"})  # one destination, two flags


def test_a_dataclass_with_required_fields_is_built_from_the_flags():
    @dataclass(frozen=True)
    class Needs:
        out: str
        """Where."""
        n: int = 1
        """How many."""

    p = argparse.ArgumentParser(prog="tool")
    config_arguments(p, Needs, options={"out": {"required": True}})
    assert parse_config(p, Needs, ["--out", "x", "--n", "2"])[0] == Needs("x", 2)
    with pytest.raises(SystemExit):
        parse_config(p, Needs, [])

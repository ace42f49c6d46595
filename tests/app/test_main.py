"""``python -m app``'s command line (app/__main__.py): rooms are ``--room``, training presets ``--preset``.

The two namespaces once shared ``--preset``: the settings checked the name among the rooms and the agent looked it
up among the training presets, so ``--untrained --preset distinct_small`` ended in a traceback and ``--preset
cpu_small`` served another room than it said.  One test starts the real server as a subprocess.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from app.__main__ import parse_args
from app.agent import room_id, untrained_agent
from env.config import preset as env_preset
from tests.app.client import free_port

ROOT = Path(__file__).resolve().parents[2]


def test_room_and_preset_are_two_flags_with_their_own_names():
    s = parse_args(["--untrained", "--room", "distinct_small", "--preset", "cpu_distinct"])
    assert (s.checkpoint, s.room, s.preset) == (None, "distinct_small", "cpu_distinct")
    assert parse_args(["--untrained"]).room is None  # the training preset's room


@pytest.mark.parametrize(
    ("argv", "valid"),
    [
        (["--room", "cpu_distinct"], "distinct_small"),  # a training preset is not a room
        (["--preset", "distinct_small"], "cpu_distinct"),  # a room is not a training preset
    ],
)
def test_an_unknown_name_is_a_one_line_error_listing_the_valid_ones(argv, valid, capsys):
    with pytest.raises(SystemExit) as e:
        parse_args(["--untrained", *argv])
    assert e.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error.startswith("python -m app: error: argument ") and valid in error


def test_an_untrained_agent_acts_in_the_room_it_was_given():
    agent = untrained_agent("lstm", "cpu", seed=0, room="distinct_small")
    assert room_id(agent.env_config) == room_id(env_preset("distinct_small"))
    assert agent.describe()["source"] == "untrained (cpu preset)"
    assert room_id(untrained_agent("lstm", "cpu", seed=0).env_config) == room_id(env_preset("cpu10"))


def _health(port: int) -> dict | None:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=2) as r:
            return json.loads(r.read())
    except OSError:
        return None


def test_the_server_serves_an_untrained_agent_in_a_named_room():
    """``python -m app --untrained --room distinct_small`` starts and serves that room (it used to crash)."""
    port = free_port()
    command = [sys.executable, "-m", "app", "--untrained", "--room", "distinct_small", "--port", str(port)]
    command += ["--no-viser", "--no-rerun-viewer", "--compare", "lstm", "--seed", "0"]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline, health = time.monotonic() + 180, None
        while health is None and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.5)
            health = _health(port)
        assert health is not None, f"the server did not answer /api/health: exit {proc.poll()}"
        agent = health["agent"]
        assert health["status"] == "ok" and agent["untrained"] and agent["source"] == "untrained (cpu preset)"
        assert agent["room"] == room_id(env_preset("distinct_small"))
    finally:
        proc.terminate()
        out = proc.communicate(timeout=60)[0]
    assert "serving the inspector" in out, out[-2000:]

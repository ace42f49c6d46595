"""Every command-line tool answers ``--help``: each module under ``agents/``, ``env/``, ``app/`` and ``lab/`` with an
``if __name__ == "__main__":`` block, found by walking the tree, so a new tool is covered without a line here.

The modules run as ``python -m MODULE --help`` would (``runpy`` with ``alter_sys``) in two worker processes,
one per core, so that torch and MuJoCo are imported twice rather than once per tool.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agents", "env", "app", "lab")
WORKERS = 2

# One worker: run each module named on the command line as __main__ with --help; one JSON line per module.
DRIVER = """
import contextlib, io, json, runpy, sys
for module in sys.argv[1:]:
    out, code, error = io.StringIO(), None, None
    sys.argv = [module, "--help"]
    try:
        with contextlib.redirect_stdout(out):
            runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as e:
        code = e.code
    except BaseException as e:
        error = f"{type(e).__name__}: {e}"
    print(json.dumps({"module": module, "code": code, "error": error, "out": out.getvalue()}), flush=True)
"""


def tool_modules() -> list[str]:
    """Dotted names of the modules with a ``__main__`` block (``pkg/__main__.py`` is ``pkg``)."""
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if 'if __name__ == "__main__":' not in path.read_text():
                continue
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__main__":
                parts.pop()
            found.append(".".join(parts))
    return found


MODULES = tool_modules()


@pytest.fixture(scope="module")
def help_results() -> dict[str, dict]:
    """Each tool's ``--help`` outcome, from :data:`WORKERS` processes run side by side."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    shares = [MODULES[i::WORKERS] for i in range(WORKERS)]
    workers = [
        subprocess.Popen(
            [sys.executable, "-c", DRIVER, *share],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for share in shares
        if share
    ]
    results: dict[str, dict] = {}
    for worker in workers:
        out, err = worker.communicate(timeout=300)
        for line in out.splitlines():
            if line.startswith("{"):
                row = json.loads(line)
                results[row["module"]] = row | {"stderr": err[-2000:]}
    return results


def test_the_walk_finds_the_everyday_commands() -> None:
    expected = {"app", "app.record", "agents.train", "agents.evaluate", "agents.probe", "agents.export"}
    assert expected | {"agents.bench", "env.questions", "env.demo"} <= set(MODULES)


@pytest.mark.parametrize("module", MODULES)
def test_help_exits_zero_and_prints_usage(module: str, help_results: dict[str, dict]) -> None:
    row = help_results.get(module)
    assert row is not None, f"python -m {module} --help: the worker died before it ({help_results})"
    detail = f"python -m {module} --help: {row['error'] or row['code']}\n{row['stderr']}"
    assert row["error"] is None and row["code"] == 0, detail
    assert "usage" in row["out"].lower(), detail

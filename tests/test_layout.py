"""The repository's layout holds: the library (``env``, ``agents``, ``app``) apart from the laboratory (``lab``),
results folders without programs, a README that is a front door, and CI that fails on stale generated docs.

Read from the files themselves (imports by ``ast``), so a move that breaks the layout fails here, not in review.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ("env", "agents", "app")
#: Everyday commands kept under their old names; each runs a lab module by name (``runpy``), imports nothing of it.
SHIMS = {"agents/bench.py": "lab.benchmarks.training", "app/bench.py": "lab.benchmarks.server"}


def library_files() -> list[Path]:
    return sorted(p for package in LIBRARY for p in (ROOT / package).rglob("*.py"))


def imported_modules(path: Path) -> set[str]:
    """Every module an ``import`` or ``from ... import`` statement of ``path`` names (absolute imports)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_the_lab_is_there() -> None:
    for part in ("diagnostics", "benchmarks", "experiments"):
        assert (ROOT / "lab" / part).is_dir(), f"lab/{part}/ is missing"
    assert (ROOT / "lab" / "diagnostics" / "supervised.py").is_file()
    assert not (ROOT / "agents" / "diagnostics").exists() and not (ROOT / "agents" / "benchmarks").exists()


@pytest.mark.parametrize("path", library_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_library_imports_nothing_from_the_lab(path: Path) -> None:
    bad = sorted(m for m in imported_modules(path) if m == "lab" or m.startswith("lab."))
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}: the library must not depend on lab/"


def test_shims_only_run_their_lab_module_by_name() -> None:
    for rel, module in SHIMS.items():
        text = (ROOT / rel).read_text()
        assert f'runpy.run_module("{module}"' in text, f"{rel} should run {module} with runpy"
        assert imported_modules(ROOT / rel) <= {"runpy"}, f"{rel} imports more than runpy"
        assert (ROOT / (module.replace(".", "/") + ".py")).is_file(), f"{rel} names {module}, which does not exist"


def test_the_import_check_sees_a_lab_import(tmp_path: Path) -> None:
    """The check above can fail: a file that imports the lab is caught, in both spellings."""
    f = tmp_path / "m.py"
    f.write_text("import os\nfrom lab.diagnostics import supervised\nimport lab.benchmarks.room as r\n")
    assert {"lab.diagnostics", "lab.benchmarks.room"} <= imported_modules(f)


def test_results_folders_hold_results_not_programs() -> None:
    programs = sorted(
        str(p.relative_to(ROOT)) for p in (ROOT / "docs" / "results").rglob("*") if p.suffix in (".py", ".sh")
    )
    assert not programs, f"move these to lab/experiments/<name>/: {programs}"


def test_the_readme_is_a_front_door() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 150, f"README.md has {len(lines)} lines; tables beyond the headline go to docs/results.md"
    commands = [line for line in lines[:10] if line.startswith("bash scripts/install.sh")]
    assert len(commands) == 2, "the README opens with the two set-up commands (serve, test)"
    text = "\n".join(lines)
    assert "<!-- table:headline -->" in text and "## The data path" in text
    tables = [line for line in lines if line.startswith("| ") and not line.startswith("|---")]
    assert len(tables) <= 9, f"one headline table of <= 8 rows (and its header); found {len(tables)} table lines"


def test_ci_checks_the_generated_docs_and_runs_the_readme_tests() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python scripts/make_docs.py --check" in ci
    assert "python -m pytest" in ci

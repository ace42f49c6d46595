"""scripts/make_docs.py's ordering table (issue 31 step 4): paired differences and their verdicts, and a column read
backwards from another agent's report (that agent's episodes, the ordering agent as one of its readers)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("make_docs", ROOT / "scripts" / "make_docs.py")
make_docs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_docs)


def levels(diff: float, lo: float, hi: float, n: int) -> dict:
    d = {"diff": diff, "ci95": [lo, hi], "n": n, "rooms": n}
    return {lv: {"seen": d, "5+": d} for lv in ("color", "shape", "overall")}


def report(path: Path, paired: dict) -> str:
    seen = {"accuracy": 0.5, "ci95": [0.4, 0.6], "n": 100, "by_recency": {"5+": {"accuracy": 0.4, "n": 50}}}
    agent = {lv: {"seen": seen} for lv in ("color", "shape", "overall")}
    probe = {"train_rooms": 4000, "test_rooms": 500, "passes": 1.5}
    path.write_text(json.dumps({"readers": {"agent": agent}, "paired": paired, "probe_data": probe}))
    return str(path)


def test_mirror_negates_the_difference_and_flips_its_interval() -> None:
    back = make_docs.mirror(levels(0.10, 0.02, 0.20, 100))
    assert back["color"]["seen"]["diff"] == -0.10
    assert back["color"]["seen"]["ci95"] == [-0.20, -0.02]
    assert back["color"]["5+"]["n"] == 100


def test_the_ordering_table_reads_its_own_report_and_a_mirrored_one(tmp_path: Path) -> None:
    own = report(tmp_path / "simcore.json", {"agent-untrained": levels(0.14, 0.11, 0.18, 800)})
    other = report(tmp_path / "lstm.json", {"agent-simcore_x": levels(-0.05, -0.09, -0.01, 700)})
    table = make_docs.ordering(own, mirrors=[(other, "simcore_x", "LSTM here")], more=[])
    head, _, *rows = table.splitlines()
    assert "− untrained network" in head and "− LSTM here" in head
    colour = next(r for r in rows if r.startswith("| `color` |"))
    assert "+14.0 [+11.0, +18.0] **above**" in colour  # the agent's own report
    assert "+5.0 [+1.0, +9.0] **above**" in colour  # the LSTM's report, read backwards
    assert "the other way round" in table


def test_a_mirror_whose_report_is_missing_adds_no_column(tmp_path: Path) -> None:
    own = report(tmp_path / "simcore.json", {"agent-untrained": levels(-0.06, -0.09, -0.03, 800)})
    table = make_docs.ordering(own, mirrors=[(str(tmp_path / "absent.json"), "simcore_x", "LSTM here")], more=[])
    assert "LSTM here" not in table
    assert "-6.0 [-9.0, -3.0] **below**" in table


def test_too_few_questions_on_either_side_are_not_judged(tmp_path: Path) -> None:
    own = report(tmp_path / "simcore.json", {"agent-untrained": levels(0.14, 0.11, 0.18, 800)})
    other = report(tmp_path / "lstm.json", {"agent-simcore_x": levels(-0.05, -0.09, -0.01, 10)})
    table = make_docs.ordering(own, mirrors=[(other, "simcore_x", "LSTM here")], more=[])
    colour = next(r for r in table.splitlines() if r.startswith("| `color` |"))
    assert colour.count("too few") == 1


def test_a_further_report_on_the_agents_episodes_adds_its_reader_as_it_stands(tmp_path: Path) -> None:
    own = report(tmp_path / "simcore.json", {"agent-untrained": levels(0.14, 0.11, 0.18, 800)})
    more = report(tmp_path / "more.json", {"agent-lstm_x": levels(0.20, 0.15, 0.25, 800)})
    table = make_docs.ordering(own, mirrors=[], more=[(more, "lstm_x", "LSTM there")])
    colour = next(r for r in table.splitlines() if r.startswith("| `color` |"))
    assert "− LSTM there" in table.splitlines()[0]
    assert "+20.0 [+15.0, +25.0] **above**" in colour
    assert "a second step-1 run on the same episodes" in table

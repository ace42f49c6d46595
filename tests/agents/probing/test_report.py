"""The results table: our rows from evaluation files, the paper's from the transcribed Table 2."""

from __future__ import annotations

import json

import pytest

from agents.probing.report import (
    COLUMNS,
    PAPER_TABLE2,
    cell,
    combine_seeds,
    curves_figure,
    load_result,
    main,
    markdown_table,
    parse_named,
    seen_table,
)


def _result(acc: float) -> dict:
    entry = {"accuracy": acc, "ci95": [acc - 0.05, acc + 0.05], "n": 100, "ceiling": 0.25}
    return {c: dict(entry) for c in COLUMNS}


def test_paper_table_covers_every_column() -> None:
    for row in PAPER_TABLE2.values():
        assert set(row) == set(COLUMNS)
    # Spot checks against the paper's Table 2.
    assert PAPER_TABLE2["SimCore"]["color"] == (81, 3)
    assert PAPER_TABLE2["Question-only"]["overall"] == (29, 3)


def test_cell_formats_percent_and_half_width() -> None:
    assert cell({"accuracy": 0.5, "ci95": [0.4, 0.6]}) == "50 ± 10"
    assert cell({"accuracy": None, "ci95": [0, 1]}) == "–"
    assert cell(None) == "–"


def test_markdown_table_has_our_rows_below_the_papers() -> None:
    table = markdown_table({"simcore": _result(0.5)})
    lines = table.splitlines()
    assert lines[-2].startswith("| **ours: simcore** |") and "50 ± 5" in lines[-2]
    assert lines[-1].startswith("| ours: question-only ceiling |") and "25" in lines[-1]
    assert sum(line.startswith("| paper:") for line in lines) == len(PAPER_TABLE2)


def test_bad_files_give_clear_errors(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not JSON"):
        load_result(bad)
    with pytest.raises(ValueError, match="no such evaluation file"):
        load_result(tmp_path / "missing.json")
    other = tmp_path / "other.json"
    other.write_text("[1, 2]")
    with pytest.raises(ValueError, match="'overall'"):
        load_result(other)


def test_cli_writes_markdown_and_figure(tmp_path, capsys) -> None:
    path = tmp_path / "lstm.json"
    path.write_text(json.dumps(_result(0.3)))
    md, png = tmp_path / "t.md", tmp_path / "t.png"
    main([f"lstm={path}", "--markdown", str(md), "--figure", str(png)])
    assert "ours: lstm" in capsys.readouterr().out
    assert md.read_text().startswith("| |")
    assert png.stat().st_size > 1000
    assert list(parse_named([str(path)])) == ["lstm"]


def test_a_bar_in_a_row_name_does_not_split_the_markdown_row(tmp_path):
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"overall": {"accuracy": 0.3, "ci95": [0.28, 0.32]}}))
    table = markdown_table({"CPC|A": json.loads(path.read_text())})
    rows = [line for line in table.splitlines() if line.startswith("|") and "CPC" in line]
    assert rows and all("CPC\\|A" in r for r in rows)
    cells = [r.replace("\\|", "").count("|") for r in rows]
    assert len(set(cells)) == 1  # every CPC row has as many cells as the header


def _seen_result(acc: float, seen: float) -> dict:
    out = _result(acc)
    for c in COLUMNS:
        out[c]["seen"] = {"accuracy": seen, "ci95": [seen - 0.1, seen + 0.1], "n": 40}
    return out


def test_seeds_combine_into_one_row_of_mean_and_spread(tmp_path) -> None:
    paths = []
    for i, (acc, seen) in enumerate([(0.2, 0.4), (0.4, 0.6), (0.3, 0.5)]):
        paths.append(tmp_path / f"s{i}.json")
        paths[-1].write_text(json.dumps(_seen_result(acc, seen)))
    results = parse_named([f"lstm={','.join(map(str, paths))}"])
    color = results["lstm"]["color"]
    assert color["accuracy"] == pytest.approx(0.3) and color["seeds"] == pytest.approx([0.2, 0.4, 0.3])
    assert color["std"] == pytest.approx((2 * 0.1**2 / 3) ** 0.5) and color["n"] == 300
    assert color["seen"]["accuracy"] == pytest.approx(0.5) and color["seen"]["n"] == 120
    assert cell(color) == "30 ± 8 (3 seeds)"
    assert combine_seeds([_result(0.3)]) == _result(0.3)  # one seed: the file as it is
    table = seen_table(results)
    assert table is not None and "| **ours: lstm** |" in table and "50 ± 8 (3 seeds) (n=120)" in table
    assert seen_table({"old": _result(0.3)}) is None  # files from before the seen protocol: no second table


def test_curves_draw_each_rows_seeds_and_refuse_runs_without_qa(tmp_path, capsys) -> None:
    runs = []
    for seed in range(2):
        run = tmp_path / f"simcore_s{seed}"
        run.mkdir()
        rows = [{"frames": 1000 * i, "qa_accuracy": 0.1 + 0.01 * i + 0.02 * seed} for i in range(30)]
        (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
        runs.append(run)
    evaluation = tmp_path / "e.json"
    evaluation.write_text(json.dumps(_seen_result(0.3, 0.5)))
    png = tmp_path / "curves.png"
    main([f"simcore={evaluation}", "--curve", f"simcore={runs[0]},{runs[1]}", "--curves", str(png)])
    assert png.stat().st_size > 1000 and "seen objects only" in capsys.readouterr().out
    plain = tmp_path / "no_qa"
    plain.mkdir()
    (plain / "metrics.jsonl").write_text(json.dumps({"frames": 10, "episode_return_mean": 1.0}))
    with pytest.raises(ValueError, match="no 'qa_accuracy' logged"):
        curves_figure([f"lstm={plain}"], tmp_path / "x.png")
    with pytest.raises(SystemExit):
        main([f"simcore={evaluation}", "--curves", str(png)])  # --curves without --curve


def test_figure_draws_only_the_rows_named_and_refuses_a_name_that_is_not_a_row(tmp_path, capsys, monkeypatch) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(_result(0.3)))
    b.write_text(json.dumps(_result(0.6)))
    png = tmp_path / "t.png"
    from matplotlib.figure import Figure

    drawn: list[list[str]] = []
    save = Figure.savefig

    def record(fig, *args, **kwargs):
        drawn.append([t.get_text() for t in fig.axes[0].get_legend().get_texts()])
        return save(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    main([f"a={a}", f"b={b}", "--figure", str(png), "--figure-row", "b"])
    assert png.stat().st_size > 1000
    assert drawn == [["paper: Question-only", "paper: SimCore", "ours: b"]]
    assert "ours: a" in capsys.readouterr().out  # the table keeps every row
    with pytest.raises(SystemExit):
        main([f"a={a}", "--figure", str(tmp_path / "u.png"), "--figure-row", "c"])
    assert "no row named ['c']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([f"a={a}", "--figure-row", "a"])
    assert "give --figure too" in capsys.readouterr().err

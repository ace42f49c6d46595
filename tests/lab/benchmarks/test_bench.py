"""The end-to-end benchmark's bookkeeping: backends alternated over rounds, medians and ratios (runs stubbed)."""

from __future__ import annotations

import pytest

from lab.benchmarks import training as bench


def test_backends_alternate_over_rounds_and_are_compared(monkeypatch) -> None:
    calls: list[tuple[str, str, str]] = []
    rates = {"process": iter([100.0, 300.0, 200.0]), "ray": iter([90.0, 270.0, 180.0])}

    def fake(kind, seconds, train_args=(), preset="cpu", backend="process"):
        calls.append((kind, preset, backend))
        return {"frames_per_second": next(rates[backend]), "seconds": seconds, "updates": 2, "frames": 3200}

    monkeypatch.setattr(bench, "bench_kind", fake)
    result = bench.bench(["lstm"], 1.0, preset="paper", backends=("process", "ray"), rounds=3)
    assert [c[2] for c in calls] == ["process", "ray", "ray", "process", "process", "ray"]
    assert {c[1] for c in calls} == {"paper"}
    assert result["lstm@process"]["frames_per_second"] == 200.0 and result["lstm@ray"]["rounds"] == [90, 270, 180]
    assert result["ratio"]["lstm:ray/process"] == pytest.approx(0.9)
    monkeypatch.setattr(bench, "bench_kind", lambda *a, **k: {"frames_per_second": 1.0, "seconds": 1, "updates": 2})
    assert list(bench.bench(["lstm"], 1.0)) == ["lstm"]  # one process backend: keyed by kind, as before
    with pytest.raises(ValueError, match="backends"):
        bench.bench(["lstm"], 1.0, backends=("threads",))

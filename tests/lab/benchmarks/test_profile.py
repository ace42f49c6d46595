"""The learner/actor profile runs for every predictive kind and reports consistent figures."""

from __future__ import annotations

import pytest

from lab.benchmarks.profile import main, profile


@pytest.mark.parametrize("kind", ["lstm", "simcore", "cpca"])
def test_profile_phases_add_up(kind: str) -> None:
    result = profile([kind], repeats=1, unroll_length=6, batch_size=2, actor_steps=3)[kind]
    phases = [k for k in result if k in ("forward", "impala", "backward", "optimizer") or k.startswith("aux/")]
    assert abs(sum(result[k] for k in phases) - result["total"]) < 1e-9
    assert any(k.startswith("aux/qa") for k in result)
    if kind != "lstm":
        assert len([k for k in result if k.startswith("aux/")]) == 2
    assert result["frames_per_update"] == 6 * 2
    assert result["end_to_end_bound"] == min(result["learner_frames_per_second"], result["actor_frames_per_second"])


def test_cli_rejects_unknown_kind(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["--kinds", "transformer"])
    assert "unknown kinds" in capsys.readouterr().err

"""lab.diagnostics.gradients: which loss moves the weights the probe reads."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from agents.checkpoint import CheckpointError
from agents.config import preset
from agents.training.export import export
from env.config import PRESETS as ENV_PRESETS
from lab.diagnostics import gradients
from tests.helpers import saved_run

pytestmark = pytest.mark.usefixtures("one_thread")

ROOM = replace(ENV_PRESETS["cpu10"], episode_steps=12)


def _saved_run(tmp_path: Path, agent: str = "simcore", simcore_cost: float = 1.0, seen_steps: bool = True) -> Path:
    return saved_run(tmp_path, ROOM, agent, unroll_length=6, simcore_cost=simcore_cost, seen_steps=seen_steps)


def test_summarise_splits_the_summed_gradient_into_shares() -> None:
    grads = {
        "pg_loss": torch.tensor([3.0, 0.0]),
        "baseline_loss": torch.tensor([0.0, 0.0]),
        "aux/simcore_loss": torch.tensor([0.0, 4.0]),
    }
    out = gradients.summarise(grads)
    assert out["total"]["norm"] == pytest.approx(5.0)
    assert out["pg_loss"]["share"] == pytest.approx(9 / 25)
    assert out["aux/simcore_loss"]["share"] == pytest.approx(16 / 25)
    assert out["aux/simcore_loss"]["cos_rl"] == pytest.approx(0.0) and out["pg_loss"]["cos_rl"] == pytest.approx(1.0)
    # A term that pulls against the sum has a negative share: the projection, not the squared norm.
    out = gradients.summarise({"pg_loss": torch.tensor([2.0, 0.0]), "aux/cpca_loss": torch.tensor([-1.0, 1.0])})
    assert out["total"]["norm"] == pytest.approx(2**0.5)
    assert out["aux/cpca_loss"]["share"] == pytest.approx(0.0) and out["pg_loss"]["share"] == pytest.approx(1.0)
    out = gradients.summarise({"pg_loss": torch.tensor([2.0, 0.0]), "aux/cpca_loss": torch.tensor([-1.0, 0.5])})
    assert out["aux/cpca_loss"]["share"] == pytest.approx(-0.75 / 1.25) and out["aux/cpca_loss"]["cos_rl"] < 0


def test_the_terms_are_weighted_as_the_learner_adds_them() -> None:
    impala = preset("cpu").impala
    x = torch.tensor(2.0, requires_grad=True)
    losses = {"total_loss": x, "pg_loss": x, "baseline_loss": x, "entropy_loss": x, "aux/simcore_loss": x, "qa": x}
    terms = gradients.weighted_terms(losses, impala)
    assert set(terms) == {"pg_loss", "baseline_loss", "entropy_loss", "aux/simcore_loss"}
    assert float(terms["baseline_loss"].detach()) == pytest.approx(2 * impala.baseline_cost)
    assert float(terms["entropy_loss"].detach()) == pytest.approx(2 * impala.entropy_cost)


def test_a_run_reports_every_term_and_the_stop_gradient_holds(tmp_path: Path) -> None:
    report = gradients.measure(str(_saved_run(tmp_path / "a")), batches=2, batch_size=2)
    assert report["total_check"] < 1e-4  # the weighted terms add up to the gradient of the learner's total
    for part in ("encoder", "core", "shared"):
        terms = report[part]
        assert set(terms) == {"pg_loss", "baseline_loss", "entropy_loss", "aux/simcore_loss", "aux/qa_loss", "total"}
        assert sum(s["share"] for name, s in terms.items() if name != "total") == pytest.approx(1.0, abs=1e-4)
        assert terms["aux/qa_loss"]["norm"] == 0.0  # the probe reads a detached state
        assert terms["aux/simcore_loss"]["norm"] > 0.0
    assert "aux/simcore_loss" in gradients.format_report(report)
    # The cost is a plain weight: ten times the cost, ten times SimCore's gradient (same rooms, same weights).
    tenfold = gradients.measure(str(_saved_run(tmp_path / "b", simcore_cost=10.0)), batches=2, batch_size=2)
    assert tenfold["shared"]["aux/simcore_loss"]["norm"] == pytest.approx(
        10 * report["shared"]["aux/simcore_loss"]["norm"], rel=1e-3
    )
    assert tenfold["shared"]["baseline_loss"]["norm"] == pytest.approx(report["shared"]["baseline_loss"]["norm"])


def test_the_oracle_probe_reaches_the_agent(tmp_path: Path) -> None:
    # Two 6-step unrolls of fresh rooms may not see the question's objects, and the probe is asked only where they
    # were seen (AuxiliaryConfig.qa_seen_steps): asked at every step here, so that the loss is not zero by chance.
    report = gradients.measure(str(_saved_run(tmp_path, agent="nosg", seen_steps=False)), batches=1, batch_size=2)
    assert report["shared"]["aux/qa_loss"]["norm"] > 0.0


def test_an_export_reports_as_its_run_and_a_missing_folder_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = _saved_run(tmp_path / "run")
    exported = export(run, tmp_path / "export")
    from_run = gradients.measure(str(run), batches=1, batch_size=2)
    from_export = gradients.measure(str(exported), batches=1, batch_size=2)
    for part in ("encoder", "core", "shared"):  # same weights, head, GECO state and rooms: the same gradients
        for term, stats in from_run[part].items():
            assert from_export[part][term]["norm"] == pytest.approx(stats["norm"], rel=1e-4), (part, term)
    (exported / "head.safetensors").unlink()  # an export written before heads were exported
    with pytest.raises(CheckpointError, match="keeps no SimCore head"):
        gradients.measure(str(exported))
    with pytest.raises(SystemExit):
        gradients.main(["--checkpoint", str(tmp_path / "nowhere")])
    assert "error:" in capsys.readouterr().err

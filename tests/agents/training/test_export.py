"""agents.training.export (serving checkpoints without optimizer state) and agents.checkpoint reading them back."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from agents.checkpoint import (
    MODEL_FILE,
    PROBE_FILE,
    STATE_FILE,
    CheckpointError,
    is_export,
    latest_checkpoint,
    load_checkpoint,
    restore,
)
from agents.loading import load_agent
from agents.probe import QAProbe
from agents.probing import evaluate
from agents.training import export
from agents.training.learner import make_optimizer
from agents.training.train import build_run, save
from tests.agents.helpers import small_config

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run folder with one checkpoint of an untrained tiny lstm run with questions (made in-process)."""
    out = tmp_path_factory.mktemp("export-run")
    cfg = replace(small_config("lstm", out), impala=replace(small_config("lstm").impala, learning_rate=3e-4))
    save(build_run(cfg, resume=False))
    return out


@pytest.fixture(scope="module")
def exported(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    eval_file = tmp_path_factory.mktemp("eval") / "eval.json"
    eval_file.write_text(json.dumps(evaluate.evaluate(run_dir, 1, seed=0, levels=("color",))))
    return export.export(run_dir, tmp_path_factory.mktemp("exports") / "tiny", eval_file)


def test_training_checkpoints_expose_the_probe_weights_under_qaprobe_keys(run_dir: Path) -> None:
    ckpt = load_checkpoint(run_dir)
    assert not ckpt.exported and ckpt.probe_state is not None
    probe = QAProbe(ckpt.config.probe)
    assert set(ckpt.probe_state) == set(probe.state_dict())
    probe.load_state_dict(ckpt.probe_state, strict=True)
    aux = ckpt.aux_states[-1]  # the ProbeAuxLoss, which holds the probe as .probe
    assert set(aux) == {f"probe.{k}" for k in ckpt.probe_state}
    assert all(torch.equal(aux[f"probe.{k}"], v) for k, v in ckpt.probe_state.items())


def test_export_round_trip(run_dir: Path, exported: Path) -> None:
    source = load_checkpoint(run_dir)
    files = {p.name for p in exported.iterdir()}
    assert files == {MODEL_FILE, PROBE_FILE, "config.json", "trainer.json", "README.md", "eval.json"}
    assert STATE_FILE not in files and is_export(exported) and not is_export(source.folder)
    ckpt = load_checkpoint(exported)
    assert ckpt.exported and ckpt.optimizer_state == {} and ckpt.aux_states == [] and ckpt.rng_state is None
    assert ckpt.config == source.config and ckpt.counters == source.counters and ckpt.env_config == source.env_config
    assert set(ckpt.model_state) == set(source.model_state)
    assert all(torch.equal(ckpt.model_state[k], v) for k, v in source.model_state.items())
    assert ckpt.probe_state is not None and source.probe_state is not None
    assert all(torch.equal(ckpt.probe_state[k], v) for k, v in source.probe_state.items())
    assert json.loads((exported / "eval.json").read_text())["color"]["n"] == 1


def test_readme_states_kind_frames_command_and_evaluation(exported: Path) -> None:
    text = (exported / "README.md").read_text()
    assert "`lstm` agent" in text and "Frames seen: 0" in text
    cfg = load_checkpoint(exported).config
    assert f"python -m agents.train --agent lstm --preset cpu --seed 0 --out {cfg.out_dir}" in text
    assert f"--frames {cfg.total_frames}" in text
    # small_config changes the preset's network, unrolls, actors and learning rate: each is a flag and a list item.
    assert "--impala.learning_rate 0.0003" in text and "`impala.learning_rate`: 0.0003 (preset: 0.0001)" in text
    assert "--net.lstm_size 8" in text and "--actor.envs_per_actor 2" in text and "--net.conv_channels 4 8 8" in text
    assert "probe.decoder_hidden" not in text  # derived fields follow the network
    assert "compositional/train" in text  # the evaluation table


def test_training_command_reproduces_the_config(run_dir: Path) -> None:
    from agents.training.train import parse_args

    cfg = load_checkpoint(run_dir).config
    command, preset_name, _ = export.training_command(cfg)
    assert preset_name == "cpu"
    parsed, resume = parse_args(command.split()[3:])
    assert parsed == cfg and not resume


def test_training_command_names_the_room_with_room() -> None:
    """A run in another room than its preset's is reproduced with ``--room`` (the flag of ``env_preset``)."""
    from agents.config import preset
    from agents.training.train import parse_args

    cfg = replace(preset("cpu", agent="simcore", out_dir="runs/x"), env_preset="distinct_small", total_frames=123)
    command, preset_name, _ = export.training_command(cfg)
    assert preset_name == "cpu" and command.endswith("--frames 123 --room distinct_small")
    assert parse_args(command.split()[3:]) == (cfg, False)


def test_evaluate_runs_on_an_exported_folder(run_dir: Path, exported: Path) -> None:
    from_export = evaluate.evaluate(exported, 1, seed=0, levels=("color",))
    from_run = json.loads((exported / "eval.json").read_text())
    assert from_export["checkpoint"] == str(exported)
    assert from_export["color"] == from_run["color"]
    assert from_export["compositional"] == from_run["compositional"]


def test_a_truncated_probe_file_is_a_checkpoint_error(exported: Path, tmp_path: Path) -> None:
    copy = export.export(exported, tmp_path / "copy")
    probe = copy / PROBE_FILE
    probe.write_bytes(probe.read_bytes()[:-64])
    with pytest.raises(CheckpointError, match=f"{PROBE_FILE}.*truncated"):
        load_checkpoint(copy)


def test_resuming_from_an_export_is_refused_clearly(run_dir: Path, exported: Path) -> None:
    ckpt = load_checkpoint(exported)
    state = build_run(replace(ckpt.config, out_dir=str(run_dir.parent / "fresh")), resume=False)
    with pytest.raises(CheckpointError, match="exported serving checkpoint.*cannot be resumed"):
        restore(ckpt, state.model, make_optimizer(state.model, state.aux_losses, ckpt.config.impala), state.aux_losses)
    with pytest.raises(CheckpointError, match="exported serving checkpoint"):
        build_run(replace(ckpt.config, out_dir=str(exported)), resume=True)
    with pytest.raises(CheckpointError, match="exported"):
        latest_checkpoint(exported)


def test_export_without_questions_has_no_probe(tmp_path: Path) -> None:
    save(build_run(replace(small_config("lstm", tmp_path / "noq"), questions=False), resume=False))
    out = export.export(tmp_path / "noq", tmp_path / "noq-export")
    assert not (out / PROBE_FILE).exists()
    assert load_checkpoint(out).probe_state is None
    assert "QA probe: none" in (out / "README.md").read_text()
    with pytest.raises(CheckpointError, match="without questions"):
        load_agent(out, probe="trained")


def test_export_cli_refuses_to_overwrite_without_force(exported: Path, tmp_path: Path) -> None:
    target = tmp_path / "again"
    export.main([str(exported), "--out", str(target)])
    assert is_export(target)
    with pytest.raises(SystemExit, match="already exists; pass --force"):
        export.main([str(exported), "--out", str(target)])
    (target / "stale.txt").write_text("left over")
    export.main([str(exported), "--out", str(target), "--force"])
    assert not (target / "stale.txt").exists() and is_export(target)
    with pytest.raises(SystemExit, match="error: .*not a readable JSON"):
        export.main([str(exported), "--out", str(tmp_path / "bad"), "--eval", str(tmp_path / "missing.json")])


def test_export_ships_a_posthoc_probe_that_evaluate_scores(run_dir: Path, tmp_path: Path) -> None:
    from agents.probing.saved_probe import load_probe, save_probe

    source = load_checkpoint(run_dir)
    torch.manual_seed(7)
    posthoc = QAProbe(replace(source.config.probe, init_gain=1.0, decoding_steps=3))  # other weights and depth
    save_probe(tmp_path / "probe", posthoc, {"config": {"updates": 6000}})
    out = export.export(run_dir, tmp_path / "served", probe=tmp_path / "probe")
    assert {p.name for p in (out / "posthoc").iterdir()} == {"probe.safetensors", "config.json"}
    assert "trained post hoc" in (out / "README.md").read_text() and "6000 updates" in (out / "README.md").read_text()
    served = load_agent(out, probe="trained")  # the online probe is still the default
    assert all(torch.equal(served.probe.state_dict()[k], v) for k, v in source.probe_state.items())
    shipped = load_probe(out / "posthoc")
    assert shipped.cfg.decoding_steps == 3
    assert all(torch.equal(shipped.state_dict()[k], v) for k, v in posthoc.state_dict().items())

    online = evaluate.evaluate(out, 2, seed=0, levels=("color",))
    scored = evaluate.evaluate(out, 2, seed=0, levels=("color",), probe="posthoc")
    assert online["probe"] == "online" and scored["probe"] == "posthoc"
    assert scored["color"]["n"] == 2
    with pytest.raises(CheckpointError, match="no post-hoc probe"):
        evaluate.evaluate(run_dir, 1, seed=0, levels=("color",), probe="posthoc")
    with pytest.raises(ValueError, match="probe must be one of"):
        evaluate.evaluate(out, 1, seed=0, probe="best")

    wide = QAProbe(replace(source.config.probe, decoder_hidden=32))
    save_probe(tmp_path / "wide", wide, {})
    with pytest.raises(CheckpointError, match="decoder_hidden"):
        export.export(run_dir, tmp_path / "refused", probe=tmp_path / "wide")
    assert not (tmp_path / "refused").exists()
    with pytest.raises(CheckpointError, match="not a saved post-hoc probe"):
        export.export(run_dir, tmp_path / "refused", probe=tmp_path / "nowhere")


def test_each_probes_evaluation_goes_beside_its_weights(run_dir: Path, tmp_path: Path) -> None:
    """``--eval`` once per probe: the online probe's to ``eval.json``, the post-hoc one's to ``posthoc/eval.json``,
    so that no reader takes one probe's accuracy for the other's."""
    from agents.probing.saved_probe import save_probe

    source = load_checkpoint(run_dir)
    save_probe(tmp_path / "probe", QAProbe(source.config.probe), {"config": {"updates": 10}})
    online, posthoc = tmp_path / "online.json", tmp_path / "posthoc.json"
    online.write_text(json.dumps({"probe": "online", "color": {"accuracy": 0.2, "n": 5}}))
    posthoc.write_text(json.dumps({"probe": "posthoc", "color": {"accuracy": 0.7, "n": 5}}))
    out = export.export(run_dir, tmp_path / "served", [posthoc, online], probe=tmp_path / "probe")
    assert json.loads((out / "eval.json").read_text())["color"]["accuracy"] == 0.2
    assert json.loads((out / "posthoc" / "eval.json").read_text())["color"]["accuracy"] == 0.7
    readme = (out / "README.md").read_text()
    assert "## Evaluation (`eval.json`)" in readme and "## Evaluation (`posthoc/eval.json`)" in readme

    save_probe(out / "posthoc", QAProbe(source.config.probe), {"config": {"updates": 20}})  # a new probe there
    assert not (out / "posthoc" / "eval.json").exists()  # the evaluation scored the one it replaced

    alone = export.export(run_dir, tmp_path / "alone", posthoc, probe=tmp_path / "probe")
    assert not (alone / "eval.json").exists() and (alone / "posthoc" / "eval.json").is_file()
    with pytest.raises(CheckpointError, match="pass that probe's folder with --probe"):
        export.export(run_dir, tmp_path / "refused", posthoc)
    with pytest.raises(CheckpointError, match="a second evaluation of the online probe"):
        export.export(run_dir, tmp_path / "refused", [online, online])
    (tmp_path / "odd.json").write_text(json.dumps({"probe": "best"}))
    with pytest.raises(CheckpointError, match="unknown probe 'best'"):
        export.export(run_dir, tmp_path / "refused", tmp_path / "odd.json")
    assert not (tmp_path / "refused").exists()


def test_export_ships_each_probes_temperature(run_dir: Path, tmp_path: Path) -> None:
    """The online probe's calibration.json is copied beside the weights, a post-hoc probe's temperature travels in
    its config.json; a damaged one is refused at export, not by the server that loads the folder."""
    from agents.probing.saved_probe import save_probe
    from agents.probing.temperature import (
        ONLINE_CALIBRATION,
        online_temperature,
        posthoc_temperature,
        write_online_temperature,
        write_posthoc_temperature,
    )

    source = load_checkpoint(run_dir)
    probe = save_probe(tmp_path / "probe", QAProbe(source.config.probe), {"config": {"updates": 10}})
    write_posthoc_temperature(probe, 2.0, {})
    write_online_temperature(source.folder, 1.5, {"fit": {"n": 9}})
    try:
        out = export.export(run_dir, tmp_path / "served", probe=probe)
        assert online_temperature(out) == 1.5 and posthoc_temperature(out / "posthoc") == 2.0
        readme = (out / "README.md").read_text()
        assert "temperature T = 1.5" in readme and "temperature T = 2" in readme
        (source.folder / ONLINE_CALIBRATION).write_text('{"format": "probing-emergent-semantics/calibration/1"}')
        with pytest.raises(CheckpointError, match="not a probe calibration"):
            export.export(run_dir, tmp_path / "refused", probe=probe)
    finally:
        (source.folder / ONLINE_CALIBRATION).unlink()
    assert online_temperature(export.export(run_dir, tmp_path / "plain")) == 1.0  # none fitted: T = 1


def test_export_can_calibrate_the_probes_it_ships(run_dir: Path, tmp_path: Path) -> None:
    from agents.probing.temperature import online_temperature

    export.main([str(run_dir), "--out", str(tmp_path / "calibrated"), "--calibrate", "1"])
    calibration = json.loads((tmp_path / "calibrated" / "calibration.json").read_text())
    assert calibration["calibration"]["fit"]["episodes_per_level"] == 1
    assert online_temperature(load_checkpoint(run_dir).folder) == 1.0  # the source is left as it was
    assert "## Calibration" in (tmp_path / "calibrated" / "README.md").read_text()
    with pytest.raises(SystemExit):
        export.main([str(run_dir), "--out", str(tmp_path / "bad"), "--calibrate", "-1"])

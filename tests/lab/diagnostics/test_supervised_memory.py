"""Issue 31's additions to the offline tool: recency split, SimCore knobs, object maps, the episode cache."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from env.config import PRESETS as ENV_PRESETS
from lab.diagnostics import episodes as episodes_mod
from lab.diagnostics import supervised

pytestmark = pytest.mark.usefixtures("one_thread")

TINY_ROOM = replace(ENV_PRESETS["distinct_small"], episode_steps=8)


@pytest.fixture()
def tiny_preset(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setitem(supervised.ENV_PRESETS, "tiny", TINY_ROOM)
    return "tiny"


def _tiny_run(preset: str, updates: int, **overrides) -> supervised.SupervisedConfig:
    base = dict(
        env_preset=preset,
        train_episodes=8,
        test_episodes=4,
        updates=updates,
        rooms_per_update=4,
        pairs_per_level=4,
        eval_every=2,
        curve_rooms=4,
    )
    return supervised.SupervisedConfig(**{**base, **overrides})


def test_object_maps_agree_with_the_visible_pixels_and_the_cache_gives_them_back(tmp_path) -> None:
    seeds = [3, 4]
    collected = episodes_mod.collect_episodes(TINY_ROOM, seeds, 0, visibility=True, object_maps=True)
    slots, pixels = collected.object_slots, collected.pixels
    assert slots is not None and slots.shape == (2, 8, TINY_ROOM.height, TINY_ROOM.width) and slots.dtype == np.int8
    for slot in range(TINY_ROOM.max_objects):  # the map's pixels of each object are its visible pixels
        assert np.array_equal((slots == slot).sum((2, 3)), pixels[..., slot])
    mask = collected.object_mask(np.array([1, 0]))
    assert mask.shape == (8, 2, TINY_ROOM.height, TINY_ROOM.width)
    assert torch.equal(mask[:, 0], torch.from_numpy(slots[1] >= 0))
    assert episodes_mod.collect_episodes(TINY_ROOM, seeds[:1], 0).object_slots is None
    first = episodes_mod.cached_episodes(tmp_path, TINY_ROOM, seeds, 0, visibility=True, object_maps=True)
    assert len(list(tmp_path.glob("episodes-*.npz"))) == 1
    again = episodes_mod.cached_episodes(tmp_path, TINY_ROOM, seeds, 0, visibility=True, object_maps=True)
    for name in ("frames", "prev_action", "prev_reward", "returns", "seen_step", "pixels", "object_slots"):
        assert np.array_equal(getattr(again, name), getattr(collected, name)), name
        assert np.array_equal(getattr(first, name), getattr(collected, name)), name
    assert again.objects == collected.objects and again.seeds == collected.seeds
    episodes_mod.cached_episodes(tmp_path, TINY_ROOM, seeds, 0, visibility=True)  # another key: another file
    assert len(list(tmp_path.glob("episodes-*.npz"))) == 2


def test_the_knobs_reach_the_head_and_only_apply_to_simcore(tiny_preset: str) -> None:
    cfg = _tiny_run(
        tiny_preset,
        1,
        objective="simcore",
        target_downsample=1,
        latent_downsample=6,
        spatial_condition=True,
        oracle_condition=True,
        lambda_max=0.5,
        lambda_init=0.5,
    )
    head = supervised.build_head(cfg, TINY_ROOM)
    sc = head.simcore.cfg
    assert (sc.target_height, sc.target_width, sc.latent_height, sc.latent_width) == (36, 48, 6, 8)
    assert sc.spatial_condition and sc.oracle_condition and sc.lambda_max == sc.lambda_init == 0.5
    today = supervised.build_head(_tiny_run(tiny_preset, 1, objective="simcore"), TINY_ROOM).simcore.cfg
    assert (today.target_downsample, today.latent_downsample, today.spatial_condition) == (2, 3, False)
    for field, value in (("spatial_condition", True), ("head_learning_rate", 1e-3), ("target_downsample", 1)):
        with pytest.raises(ValueError, match="only apply to objective simcore"):
            _tiny_run(tiny_preset, 1, **{field: value})


def test_a_simcore_run_with_its_head_apart_reports_recency_and_object_errors(
    tiny_preset: str, tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clipped: list[int] = []
    real_clip = torch.nn.utils.clip_grad_norm_

    def spy(params, norm):
        params = list(params)
        clipped.append(len(params))
        return real_clip(params, norm)

    lrs: list[list[float]] = []
    real_adam = torch.optim.Adam

    def adam(groups, lr):
        opt = real_adam(groups, lr=lr)
        lrs.append([g["lr"] for g in opt.param_groups])
        return opt

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", spy)
    monkeypatch.setattr(supervised.torch.optim, "Adam", adam)
    cfg = _tiny_run(
        tiny_preset,
        2,
        objective="simcore",
        head_learning_rate=5e-3,
        spatial_condition=True,
        oracle_condition=True,
        remembered_weight=5.0,  # object_weight left unset: None
        chroma_weight=2.0,
    )
    result = supervised.run(cfg, tmp_path)
    assert lrs == [[1e-3, 1e-3, 5e-3]]  # network (its rate unset: the probe's), probe, head at its own rate
    head = supervised.build_head(cfg, TINY_ROOM)
    model, _ = supervised.build_model(cfg)
    others = sum(1 for _ in model.parameters()) + sum(
        1 for _ in supervised.build_probe(model, supervised.QuestionConfig.for_env(TINY_ROOM), cfg).parameters()
    )
    assert clipped[:2] == [others, sum(1 for _ in head.parameters())]  # the head's gradient is clipped apart
    seen = result["overall"]["seen"]
    assert set(seen["by_recency"]) == {"0", "1-4", "5-9", "10+", "5+"}
    bins = seen["by_recency"]
    assert bins["5+"]["n"] == bins["5-9"]["n"] + bins["10+"]["n"]
    assert bins["0"]["n"] + bins["1-4"]["n"] + bins["5+"]["n"] <= seen["n"]
    assert "by_recency" in result["color"]["seen"]
    pred = result["prediction"]["overall"]
    assert 0 < pred["object_share"] < 1 and pred["posterior_object"] >= 0 and pred["prior_room"] >= 0
    text = supervised.format_report(result)
    assert "by steps since last in view" in text and "object pixels" in text


def test_probe_after_trains_the_network_first_then_the_probe_on_its_fixed_states(tiny_preset: str, tmp_path) -> None:
    cfg = _tiny_run(tiny_preset, 2, objective="simcore", probe_after=True, simcore_updates=2)
    initial, _ = supervised.build_model(cfg)
    result = supervised.run(cfg, tmp_path)
    import safetensors.torch

    trained = safetensors.torch.load_file(tmp_path / "model.safetensors")
    assert any(not torch.equal(trained[k], v) for k, v in initial.state_dict().items())  # SimCore moved it
    rows = [line for line in (tmp_path / "metrics.jsonl").read_text().splitlines() if '"phase": "simcore"' in line]
    assert len(rows) == 2 and result["simcore_seconds"] > 0 and "by_recency" in result["overall"]["seen"]
    # the frozen control read the same way draws the same probe batches as the in-loop one: the same probe
    frozen = _tiny_run(tiny_preset, 2, objective="frozen")
    a = supervised.run(frozen, tmp_path / "a")
    b = supervised.run(replace(frozen, probe_after=True), tmp_path / "b")
    assert a["overall"]["accuracy"] == pytest.approx(b["overall"]["accuracy"], abs=0.02)
    with pytest.raises(ValueError, match="probe_after"):
        _tiny_run(tiny_preset, 1, probe_after=True)
    with pytest.raises(ValueError, match="simcore_updates"):
        _tiny_run(tiny_preset, 1, objective="simcore", simcore_updates=3)


def test_a_frozen_core_keeps_its_weights_while_simcore_trains_the_encoder(tiny_preset: str, tmp_path) -> None:
    cfg = _tiny_run(tiny_preset, 1, objective="simcore", probe_after=True, simcore_updates=2, freeze_core=True)
    initial, _ = supervised.build_model(cfg)
    supervised.run(cfg, tmp_path)
    import safetensors.torch

    trained = safetensors.torch.load_file(tmp_path / "model.safetensors")
    core = [k for k in trained if k.startswith("agent.core.")]
    encoder = [k for k in trained if k.startswith("agent.encoder.")]
    assert core and all(torch.equal(trained[k], initial.state_dict()[k]) for k in core)
    assert any(not torch.equal(trained[k], initial.state_dict()[k]) for k in encoder)
    with pytest.raises(ValueError, match="freeze_core"):
        _tiny_run(tiny_preset, 1, freeze_core=True)


def test_a_frozen_pretrained_encoder_stays_while_simcore_trains_the_core(tiny_preset: str, tmp_path) -> None:
    """freeze_encoder with a predictive objective: the encoder as pretraining left it, the core moved by SimCore."""
    import safetensors.torch

    cfg = _tiny_run(tiny_preset, 1, objective="simcore", probe_after=True, simcore_updates=2, freeze_encoder=True)
    frozen = replace(cfg, objective="frozen", simcore_updates=None, freeze_encoder=False, encoder_pretrain_updates=2)
    supervised.run(frozen, tmp_path / "frozen")  # the same pretraining (seed), then nothing trains
    supervised.run(replace(cfg, encoder_pretrain_updates=2), tmp_path / "simcore")
    before = safetensors.torch.load_file(tmp_path / "frozen" / "model.safetensors")
    after = safetensors.torch.load_file(tmp_path / "simcore" / "model.safetensors")
    encoder = [k for k in after if k.startswith(("agent.encoder.", "agent.embedding_norm."))]
    core = [k for k in after if k.startswith("agent.core.")]
    assert encoder and all(torch.equal(after[k], before[k]) for k in encoder)
    assert any(not torch.equal(after[k], before[k]) for k in core)


def test_a_cpca_run_trains_the_network_by_cpca_alone_then_the_probe(tiny_preset: str, tmp_path) -> None:
    cfg = _tiny_run(tiny_preset, 2, objective="cpca", probe_after=True, simcore_updates=3, overshoot=2)
    head = supervised.build_head(cfg, TINY_ROOM)
    assert isinstance(head, supervised.CpcAuxLoss) and head.simulation.cfg.overshoot == 2
    initial, _ = supervised.build_model(cfg)
    result = supervised.run(cfg, tmp_path)
    import safetensors.torch

    trained = safetensors.torch.load_file(tmp_path / "model.safetensors")
    assert any(not torch.equal(trained[k], v) for k, v in initial.state_dict().items())  # CPC|A moved it
    rows = [line for line in (tmp_path / "metrics.jsonl").read_text().splitlines() if '"phase": "cpca"' in line]
    assert len(rows) == 3 and all('"cpca_bce"' in r for r in rows)
    assert "by_recency" in result["overall"]["seen"] and "prediction" not in result  # no frames to model
    assert (tmp_path / "head.safetensors").is_file()
    with pytest.raises(ValueError, match="only apply to objective simcore"):
        _tiny_run(tiny_preset, 1, objective="cpca", lambda_max=10.0)
    with pytest.raises(ValueError, match="overshoot"):
        _tiny_run(tiny_preset, 1, objective="frozen", overshoot=4)


def test_memory_weights_mark_the_objects_out_of_view_at_the_start_and_seen_before() -> None:
    # one room, 4 frames of 2x3 pixels, two objects: slot 0 in view in frame 0 only, slot 1 in frames 0-3
    slots = np.full((1, 4, 2, 3), -1, np.int8)
    slots[0, :, 0, 0] = 0  # slot 0's pixel in every frame's map (its visible pixels decide "in view")
    slots[0, :, 1, 2] = 1
    pixels = np.zeros((1, 4, 3), np.int32)
    pixels[0, 0, 0] = supervised.SEEN_PIXELS
    pixels[0, :, 1] = supervised.SEEN_PIXELS
    eps = episodes_mod.Episodes(
        np.zeros((1, 4, 2, 3, 3), np.uint8), np.zeros((1, 4), np.int64), np.zeros((1, 4), np.float32),
        [[]], [0], np.zeros(1), None, pixels, slots,
    )  # fmt: skip
    start = torch.tensor([[0], [2]])  # at t=0 nothing is remembered yet; at t=2 slot 0 is (seen at 0, out at 2)
    target = torch.tensor([[1], [3]])
    w = supervised.memory_weights(eps, np.array([0]), start, target, object_weight=1.0, remembered_weight=10.0)
    assert w.shape == (2, 1, 2, 3)
    assert w[0, 0, 0, 0] == 2.0 and w[0, 0, 1, 2] == 2.0  # objects, none to remember
    assert w[1, 0, 0, 0] == 12.0 and w[1, 0, 1, 2] == 2.0  # slot 0 remembered, slot 1 in view at the start
    assert w[0, 0, 0, 1] == w[1, 0, 1, 1] == 1.0  # room pixels
    with pytest.raises(ValueError, match="object maps"):
        supervised.memory_weights(replace(eps, object_slots=None), np.array([0]), start, target, 1.0, 1.0)


def test_unit_pixel_weights_leave_simcore_unchanged_and_weights_move_its_error() -> None:
    from agents.predictive.simcore import SimCore, SimCoreConfig

    cfg = SimCoreConfig(state_dim=8, frame_height=12, frame_width=12, target_downsample=2, latent_downsample=3)
    torch.manual_seed(0)
    states, frames = torch.randn(5, 8), torch.rand(5, 3, 12, 12)
    valid = torch.tensor([True, True, False, True, True])
    head = SimCore(cfg).eval()
    torch.manual_seed(1)
    plain = head(states, frames, valid)
    torch.manual_seed(1)
    ones = head(states, frames, valid, pixel_weight=torch.ones(5, 12, 12))
    assert torch.allclose(plain.err, ones.err) and torch.allclose(plain.loss, ones.loss)
    weight = torch.ones(5, 12, 12)
    weight[:, :6] = 50.0  # the top half counts 50 times: err is then mostly the top half's
    torch.manual_seed(1)
    out = head(states, frames, valid, pixel_weight=weight)
    torch.manual_seed(1)
    targets = torch.nn.functional.avg_pool2d(frames, 2)  # the modelled 6x6 frames
    with torch.no_grad():
        mean = head.draw(states, targets).mean  # the same latent draws as the weighted pass
    top = (mean - targets).pow(2)[valid][:, :, :3].mean()
    assert out.err == pytest.approx(float(top), rel=0.05)
    with pytest.raises(ValueError, match="remembered_weight"):
        _tiny_run("distinct_small", 1, objective="simcore", remembered_weight=-1.0)
    with pytest.raises(ValueError, match="only apply to objective simcore"):
        _tiny_run("distinct_small", 1, objective="cpca", object_weight=1.0)


def test_chroma_weights_mark_coloured_pixels_from_the_frame_alone() -> None:
    from agents.predictive.simcore import SimCore, SimCoreConfig, chroma_weights

    frames = torch.full((1, 3, 1, 3), 0.4)  # grey
    frames[0, :, 0, 1] = torch.tensor([0.9, 0.1, 0.1])  # red
    frames[0, :, 0, 2] = torch.tensor([0.45, 0.4, 0.42])  # a tinted wall, under the threshold
    assert chroma_weights(frames, 9.0).tolist() == [[[1.0, 10.0, 1.0]]]
    # SimCore's chroma_weight is the same as passing those weights
    cfg = SimCoreConfig(state_dim=8, frame_height=12, frame_width=12, target_downsample=2, latent_downsample=3)
    torch.manual_seed(0)
    states, frames = torch.randn(4, 8), torch.rand(4, 3, 12, 12) * 0.3 + 0.3
    frames[:, 0, :4, :4] = 0.95  # a reddish patch
    plain = SimCore(cfg).eval()
    weighted = SimCore(replace(cfg, chroma_weight=9.0)).eval()
    weighted.load_state_dict(plain.state_dict())
    torch.manual_seed(1)
    by_hand = plain(states, frames, pixel_weight=chroma_weights(frames, 9.0))
    torch.manual_seed(1)
    by_config = weighted(states, frames)
    torch.manual_seed(1)
    unweighted = plain(states, frames)
    assert torch.allclose(by_hand.err, by_config.err) and not torch.allclose(by_config.err, unweighted.err)
    with pytest.raises(ValueError, match="chroma_weight"):
        SimCoreConfig(chroma_weight=-1.0)
    head = supervised.build_head(_tiny_run("distinct_small", 1, objective="simcore", chroma_weight=10.0), TINY_ROOM)
    assert head.simcore.cfg.chroma_weight == 10.0

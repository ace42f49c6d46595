"""The deterministic frame decoder: its weighted error, its gradients, and an offline run trained by it."""

from __future__ import annotations

import pytest
import torch

from agents.predictive.simulation import SimulationConfig
from lab.diagnostics import supervised
from lab.diagnostics.frame_prediction import (
    FrameDecoder,
    FramePredictionConfig,
    FramePredictionLoss,
    silhouette_edges,
    weighted_error,
)

pytestmark = pytest.mark.usefixtures("one_thread")


def test_the_weighted_error_counts_coloured_pixels_more() -> None:
    target = torch.full((1, 3, 2, 2), 0.5)  # grey
    target[0, :, 0, 0] = torch.tensor([1.0, 0.0, 0.0])  # one red pixel
    assert float(weighted_error(target, target, 10.0)) == pytest.approx(0.0)
    off_red, off_grey = target.clone(), target.clone()
    off_red[0, 1, 0, 0] += 0.2  # the same error on the red pixel ...
    off_grey[0, 1, 1, 1] += 0.2  # ... and on a grey one
    red, grey = float(weighted_error(off_red, target, 10.0)), float(weighted_error(off_grey, target, 10.0))
    assert red == pytest.approx(11 * grey) and grey == pytest.approx(0.04 / 14)  # weights 11 + 1 + 1 + 1
    assert float(weighted_error(off_red, target, 0.0)) == pytest.approx(float(weighted_error(off_grey, target, 0.0)))


def test_silhouette_edges_ring_a_coloured_blob_and_weigh_its_error() -> None:
    frames = torch.full((1, 3, 8, 8), 0.5)
    frames[0, :, 2:6, 2:6] = torch.tensor([1.0, 0.0, 0.0]).view(3, 1, 1)  # a red 4x4 square
    edges = silhouette_edges(frames)[0]
    ring = torch.zeros(8, 8, dtype=torch.bool)
    ring[1:7, 1:7] = True
    ring[3:5, 3:5] = False  # the square's 2x2 interior is no edge, nor the grey beyond one pixel of it
    assert torch.equal(edges, ring)
    inside, edge = frames.clone(), frames.clone()
    inside[0, 1, 3, 3] += 0.2
    edge[0, 1, 2, 2] += 0.2  # the same error on one of the square's edge pixels
    assert float(weighted_error(edge, frames, 10.0, 30.0)) == pytest.approx(
        41 / 11 * float(weighted_error(inside, frames, 10.0, 30.0))
    )


def test_the_decoder_draws_frames_and_refuses_sizes_it_cannot() -> None:
    cfg = FramePredictionConfig(channels=8, frame_height=36, frame_width=48)
    out = FrameDecoder(16, cfg)(torch.randn(5, 16))
    assert out.shape == (5, 3, 36, 48) and (out > 0).all() and (out < 1).all()
    with pytest.raises(ValueError, match="divide by 4"):
        FramePredictionConfig(frame_height=18)
    with pytest.raises(ValueError, match="source"):
        FramePredictionConfig(source="posterior")


def _unroll(steps: int = 6, batch: int = 2, hidden: int = 8, embedding: int = 12):
    h = torch.randn(steps, 2, batch, hidden, requires_grad=True)
    states = (h, torch.randn(steps, 2, batch, hidden))
    actions = torch.randint(4, (steps, batch))
    notdone = torch.ones(steps, batch, dtype=torch.bool)
    notdone[0] = False
    rgb = torch.randint(0, 256, (steps, batch, 8, 12, 3), dtype=torch.uint8)
    embeddings = torch.randn(steps, batch, embedding, requires_grad=True)
    return h, states, actions, notdone, rgb, embeddings


@pytest.mark.parametrize("source", ["simulation", "embedding"])
def test_the_error_reaches_what_the_decoder_reads(source: str) -> None:
    torch.manual_seed(0)
    sim = SimulationConfig(num_actions=4, hidden=8, overshoot=2, simulations_per_trajectory=3)
    cfg = FramePredictionConfig(source=source, channels=4, frame_height=8, frame_width=12)
    head = FramePredictionLoss(sim, cfg, embedding_dim=12)
    h, states, actions, notdone, rgb, embeddings = _unroll()
    loss, info = head.predict(states, actions, notdone, rgb, embeddings)
    assert set(info) == {"frame_error", "frame_copy_error"} and loss.requires_grad
    loss.backward()
    read, unread = (h, embeddings) if source == "simulation" else (embeddings, h)
    assert read.grad is not None and read.grad.abs().sum() > 0
    assert unread.grad is None or unread.grad.abs().sum() == 0
    if source == "embedding":  # z_t draws x_t: copying the present is exact
        assert info["frame_copy_error"] == pytest.approx(0.0)


def test_the_decoder_learns_its_frames() -> None:
    torch.manual_seed(0)
    sim = SimulationConfig(num_actions=4, hidden=8, overshoot=2, simulations_per_trajectory=3)
    cfg = FramePredictionConfig(source="embedding", channels=8, frame_height=8, frame_width=12)
    head = FramePredictionLoss(sim, cfg, embedding_dim=12)
    _, states, actions, notdone, _, embeddings = _unroll()
    embeddings = embeddings.detach()
    colours = torch.randint(0, 256, (6, 2, 1, 1, 3), dtype=torch.uint8)
    rgb = colours.expand(6, 2, 8, 12, 3).contiguous()  # each frame one colour, which its embedding must name
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        loss, _ = head.predict(states, actions, notdone, rgb, embeddings)
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    # a decoder that ignored its input could do no better than the colours' variance (~0.25, the start)
    assert float(loss.detach()) < 0.3 * first


def test_an_offline_run_by_the_frame_decoder_moves_the_network(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dataclasses import replace

    import safetensors.torch

    tiny = replace(supervised.ENV_PRESETS["distinct_small"], episode_steps=8)
    monkeypatch.setitem(supervised.ENV_PRESETS, "tiny", tiny)
    cfg = supervised.SupervisedConfig(
        env_preset="tiny", train_episodes=8, test_episodes=4, updates=2, rooms_per_update=4, pairs_per_level=4,
        eval_every=2, curve_rooms=4, objective="frames", frame_source="embedding", chroma_weight=5.0,
        probe_after=True, simcore_updates=2,
    )  # fmt: skip
    head = supervised.build_head(cfg, tiny)
    assert head.cfg.source == "embedding" and head.cfg.chroma_weight == 5.0
    assert (head.cfg.frame_height, head.cfg.frame_width) == (tiny.height, tiny.width)
    initial, _ = supervised.build_model(cfg)
    result = supervised.run(cfg, tmp_path)
    trained = safetensors.torch.load_file(tmp_path / "model.safetensors")
    encoder = [k for k in trained if k.startswith("agent.encoder.")]
    assert encoder and any(not torch.equal(trained[k], initial.state_dict()[k]) for k in encoder)
    rows = [line for line in (tmp_path / "metrics.jsonl").read_text().splitlines() if '"phase": "frames"' in line]
    assert len(rows) == 2 and all('"frame_error"' in r for r in rows)
    assert "by_recency" in result["overall"]["seen"] and "prediction" not in result
    with pytest.raises(ValueError, match="frame_source"):
        supervised.SupervisedConfig(objective="simcore", frame_source="embedding")
    with pytest.raises(ValueError, match="chroma_weight"):
        supervised.SupervisedConfig(objective="cpca", chroma_weight=10.0)

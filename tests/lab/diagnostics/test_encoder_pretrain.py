"""The supervised ceiling's perception stage (lab.diagnostics.encoder_pretrain)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from agents.config import PRESETS as TRAIN_PRESETS
from agents.nets import make_agent
from env.catalog import COLORS
from env.config import PRESETS as ENV_PRESETS
from env.explorer import RandomWalkExplorer
from env.room_env import RoomEnv
from lab.diagnostics import encoder_pretrain
from lab.diagnostics.episodes import Episodes, collect_episodes

pytestmark = pytest.mark.usefixtures("one_thread")

ROOM = replace(ENV_PRESETS["distinct_small"], episode_steps=12)


@pytest.fixture(scope="module")
def episodes() -> Episodes:
    return collect_episodes(ROOM, list(range(6)), explorer_seed=0, visibility=True)


def test_pixels_are_those_of_the_frame_at_the_same_step(episodes: Episodes) -> None:
    """Replaying room 0 step by step: frame t and pixels[t] come from the same render (no off-by-one)."""
    assert episodes.pixels is not None and episodes.pixels.shape == (6, 12, ROOM.max_objects)
    room = RoomEnv(ROOM)
    try:
        walker = RandomWalkExplorer.for_room(np.random.default_rng([0, episodes.seeds[0]]), ROOM)
        obs, _ = room.reset(seed=episodes.seeds[0])
        for t in range(ROOM.episode_steps):
            assert np.array_equal(obs["rgb"], episodes.frames[0, t])
            pixels = room.physics.visible_pixels(room.segmentation())
            assert np.array_equal(pixels, episodes.pixels[0, t, : len(pixels)])
            obs, *_ = room.step(walker.act(room.physics.position))
    finally:
        room.close()
    # seen_step is the first step with SEEN_PIXELS, as the pixels say.
    first = np.where((episodes.pixels >= 50).any(1), (episodes.pixels >= 50).argmax(1), ROOM.episode_steps)
    assert np.array_equal(first, episodes.seen_step)


def test_labels_name_the_most_visible_object(episodes: Episodes) -> None:
    episode, step, colour, shape = encoder_pretrain.largest_object_labels(episodes, ROOM)
    assert len(episode) > 0
    for e, t, c, s in zip(episode, step, colour, shape, strict=True):
        counts = episodes.pixels[e, t, : len(episodes.objects[e])]
        assert counts.max() >= 50
        biggest = episodes.objects[e][int(counts.argmax())]
        assert COLORS[c] == biggest.color and ROOM.shape_kinds[s] == biggest.shape
    with pytest.raises(ValueError, match="visibility"):
        encoder_pretrain.largest_object_labels(Episodes(**{**vars(episodes), "pixels": None}), ROOM)


def test_pretraining_moves_only_the_encoder_and_learns_the_labels(episodes: Episodes) -> None:
    torch.manual_seed(0)
    agent = make_agent("lstm", TRAIN_PRESETS["cpu_distinct"].net, ROOM.height, ROOM.width)
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    result = encoder_pretrain.pretrain_encoder(agent, ROOM, episodes, episodes, 60, batch_size=32)
    after = agent.state_dict()
    encoder = ("encoder.", "embedding_norm.")
    for k, v in after.items():
        assert torch.equal(v, before[k]) != k.startswith(encoder), k  # the encoder moved, nothing else did
    # Scored on its own training frames, 60 updates fit the labels far above chance (1/10).
    assert result["held_out"]["color"] > 0.5 and result["held_out"]["shape"] > 0.3


def test_the_joint_head_trains_the_encoder_on_the_colour_shape_pair_too(episodes: Episodes) -> None:
    """joint=True adds the (colour, shape) pair's loss: from the same seed the encoder ends elsewhere than without."""
    weights = []
    for joint in (False, True):
        torch.manual_seed(0)
        agent = make_agent("lstm", TRAIN_PRESETS["cpu_distinct"].net, ROOM.height, ROOM.width)
        result = encoder_pretrain.pretrain_encoder(agent, ROOM, episodes, episodes, 20, batch_size=32, joint=joint)
        assert 0 <= result["held_out"]["shape"] <= 1
        weights.append(agent.encoder.fc.weight.detach().clone())
    assert not torch.allclose(weights[0], weights[1])

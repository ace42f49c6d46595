"""A network is checked before it is trained: the agent's frame embedding, its memory and its probe at init.

Each figure here was measured with the network as it was before these checks (``LEGACY_NET_FIELDS``, PyTorch's
default initialisation) and fails there: the embedding's spread across frames, the gradient that reaches a frame
20 steps back, the probe's initial loss against ln V.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from agents.config import TrainConfig, preset
from agents.nets import LEGACY_NET_FIELDS, LSTMAgent, make_agent
from agents.probe import QAProbe, qa_loss
from env.config import preset as env_preset
from lab.diagnostics.episodes import collect_episodes

pytestmark = pytest.mark.usefixtures("one_thread")

CFG = preset("cpu_small")
ROOM = env_preset(CFG.env_preset)
LEGACY = replace(CFG.net, **LEGACY_NET_FIELDS)


@pytest.fixture(scope="module")
def frames() -> torch.Tensor:
    """Real explorer frames of the small room, time-major: uint8 [T, N, H, W, 3]."""
    episodes = collect_episodes(ROOM, list(range(6)), explorer_seed=0, desc="frames")
    return torch.from_numpy(np.ascontiguousarray(episodes.frames.swapaxes(0, 1)))


def agent(net) -> LSTMAgent:
    torch.manual_seed(0)
    return make_agent("lstm", net, ROOM.height, ROOM.width)


def embedding_spread(model: LSTMAgent, frames: torch.Tensor) -> tuple[float, float]:
    """Mean over units of the spread across frames: of the encoder's output (before any LayerNorm), and after."""
    with torch.no_grad():
        pre = model.frame_features(frames)
        post = model.encode(frames).flatten(0, 1)
    return pre.std(0).mean().item(), post.std(0).mean().item()


def test_the_embedding_differs_across_frames_at_init(frames) -> None:
    pre, post = embedding_spread(agent(CFG.net), frames)
    assert pre > 0.3 and post > 0.4  # measured 1.10 and 0.66
    legacy_pre, legacy_post = embedding_spread(agent(LEGACY), frames)
    assert legacy_pre < 0.01 and legacy_post < 0.2  # measured 0.0018 and 0.12: the check can fail


def test_no_unit_of_the_embedding_is_dead_before_its_layer_norm(frames) -> None:
    def dead_share(model: LSTMAgent) -> float:
        with torch.no_grad():
            pre = model.frame_features(frames)
        return (pre.std(0) < 1e-6).float().mean().item()  # a unit that is the same for every frame

    assert CFG.net.embedding_norm and not CFG.net.embedding_relu
    assert dead_share(agent(CFG.net)) == 0.0
    assert dead_share(agent(LEGACY)) > 0.1  # measured 0.28: the ReLU before the LayerNorm


@pytest.fixture(scope="module")
def health() -> dict[str, dict]:
    """``lab.diagnostics.health`` on the ``cpu_small`` network, checked and legacy."""
    from lab.diagnostics import health

    return {"checked": health.measure("cpu_small", episodes=6), "legacy": health.measure("cpu_small", True, 6)}


def test_a_frame_20_steps_back_still_reaches_the_final_state(health) -> None:
    assert health["checked"]["final_state_gradient_k_steps_back"]["19"] > 0.05  # measured 0.13 (forget bias 1)
    assert health["legacy"]["final_state_gradient_k_steps_back"]["19"] < 0.03  # 0.012: forget gate 0.5 a step


def test_the_health_tool_reports_the_checked_figures(health) -> None:
    checked, legacy = health["checked"], health["legacy"]
    assert checked["embedding_spread_across_frames"] > 0.3 > 0.01 > legacy["embedding_spread_across_frames"]
    assert checked["embedding_dead_units"] == 0.0 < 0.1 < legacy["embedding_dead_units"]
    assert abs(checked["probe_initial_loss"] - checked["ln_V"]) < 0.05 * checked["ln_V"]
    assert legacy["probe_initial_loss"] > 1.5 * legacy["ln_V"]


def test_the_core_forget_gates_start_at_the_configured_bias() -> None:
    lstm = agent(CFG.net).core.lstm
    hidden = lstm.hidden_size
    for layer in range(lstm.num_layers):
        forget = (
            getattr(lstm, f"bias_ih_l{layer}")[hidden : 2 * hidden]
            + getattr(lstm, f"bias_hh_l{layer}")[hidden : 2 * hidden]
        )
        assert torch.allclose(forget, torch.full_like(forget, CFG.net.core_forget_bias))


def test_the_probes_initial_loss_is_near_ln_v() -> None:
    torch.manual_seed(0)
    probe = QAProbe(CFG.probe)
    layers, hidden, vocab = CFG.probe.decoder_layers, CFG.probe.decoder_hidden, CFG.probe.vocab_size
    h, c = torch.randn(layers, 256, hidden).tanh(), torch.randn(layers, 256, hidden)
    questions = torch.randint(1, vocab, (256, 8))
    answers = torch.randint(0, vocab, (256,))
    with torch.no_grad():
        loss = qa_loss(probe((h, c), questions), answers).item()
        legacy = qa_loss(QAProbe(replace(CFG.probe, answer_gain=0.0))((h, c), questions), answers).item()
    assert abs(loss - math.log(vocab)) < 0.05 * math.log(vocab)  # measured 5.03 against 5.01
    assert legacy > 1.5 * math.log(vocab)  # measured 12: the gain-3 answer layer alone


def test_the_policy_starts_near_uniform(frames) -> None:
    model = agent(CFG.net)
    steps, batch = frames.shape[:2]
    zeros = torch.zeros(steps, batch)
    with torch.no_grad():
        out = model(frames, zeros.long(), zeros, torch.ones(steps, batch, dtype=torch.bool))
    entropy = torch.distributions.Categorical(logits=out.logits).entropy().mean().item()
    assert entropy > 0.99 * math.log(model.num_actions)


def test_a_config_saved_before_the_health_fields_loads_the_network_it_trained() -> None:
    saved = CFG.to_dict()
    for name in LEGACY_NET_FIELDS:
        del saved["net"][name]
    loaded = TrainConfig.from_dict(saved)
    assert loaded.net == LEGACY
    assert TrainConfig.from_dict(CFG.to_dict()).net == CFG.net  # a new save keeps its own values

"""The agent networks: encoder shapes, the notdone reset of the LSTM core, the state protocol, unroll splits."""

from __future__ import annotations

import pytest
import torch

from agents import losses
from agents.nets import (
    ActionSampler,
    AgentCore,
    ConvEncoder,
    CoreState,
    LSTMAgent,
    NetConfig,
    PaperResNet,
    frames_to_float,
    make_encoder,
)
from env.actions import NUM_ACTIONS

FRAME_SIZES = [(36, 48), (72, 96)]  # (height, width): the cpu and paper presets
TINY = NetConfig(encoder="conv", embedding_size=16, lstm_size=8, lstm_layers=2, head_size=8, conv_channels=(4, 8, 8))


def random_inputs(T: int, B: int, height: int = 36, width: int = 48, seed: int = 0) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return {
        "obs_rgb": torch.randint(0, 256, (T, B, height, width, 3), generator=gen, dtype=torch.uint8),
        "prev_action": torch.randint(0, NUM_ACTIONS, (T, B), generator=gen),
        "prev_reward": torch.rand(T, B, generator=gen),
        "notdone": torch.ones(T, B, dtype=torch.bool),
    }


@pytest.mark.parametrize(("height", "width"), FRAME_SIZES)
def test_paper_resnet_output_shape(height: int, width: int) -> None:
    torch.manual_seed(0)
    encoder = PaperResNet(height, width)
    assert len(encoder.blocks) == 6
    out = encoder(torch.rand(2, 3, height, width))
    assert out.shape == (2, 500)


@pytest.mark.parametrize(("height", "width"), FRAME_SIZES)
@pytest.mark.parametrize("kind", ["resnet", "conv"])
def test_encoder_output_shape(kind: str, height: int, width: int) -> None:
    torch.manual_seed(0)
    encoder = make_encoder(NetConfig(encoder=kind, embedding_size=32), height, width)
    assert isinstance(encoder, PaperResNet if kind == "resnet" else ConvEncoder)
    assert encoder(torch.rand(3, 3, height, width)).shape == (3, 32)


def test_resnet_has_no_batch_norm() -> None:
    encoder = PaperResNet(36, 48)
    assert not any(isinstance(m, torch.nn.modules.batchnorm._BatchNorm) for m in encoder.modules())


def test_frames_are_scaled_to_unit_interval() -> None:
    frames = torch.tensor([[[[0, 128, 255]]]], dtype=torch.uint8)  # [1, 1, 1, 3]
    out = frames_to_float(frames)
    assert out.shape == (1, 3, 1, 1)
    torch.testing.assert_close(out.flatten(), torch.tensor([0.0, 128 / 255, 1.0]))
    with pytest.raises(TypeError):
        frames_to_float(frames.float())


def test_net_config_rejects_unknown_encoder() -> None:
    with pytest.raises(ValueError, match="encoder"):
        NetConfig(encoder="mlp")  # type: ignore[arg-type]


def test_core_reset_at_episode_start() -> None:
    """A notdone=0 step gives the state a fresh core gives; a notdone=1 step does not."""
    torch.manual_seed(0)
    core = AgentCore(input_size=4, hidden_size=3, num_layers=2)
    T, B = 4, 2
    inputs = torch.randn(T, B, 4)
    start = CoreState(torch.randn(2, B, 3), torch.randn(2, B, 3))  # a non-trivial carried-over state
    notdone = torch.ones(T, B, dtype=torch.bool)
    notdone[2, 0] = False  # sequence 0: frame 2 starts a new episode
    out = core(inputs, notdone, start)
    fresh = core(inputs[2:], torch.ones(2, B, dtype=torch.bool), core.initial_state(B))
    for t in (2, 3):
        torch.testing.assert_close(out.states.h[t, :, 0], fresh.states.h[t - 2, :, 0])
        torch.testing.assert_close(out.states.c[t, :, 0], fresh.states.c[t - 2, :, 0])
    no_reset = core(inputs, torch.ones(T, B, dtype=torch.bool), start)
    assert not torch.allclose(no_reset.states.h[2, :, 0], fresh.states.h[0, :, 0], atol=1e-3)
    assert not torch.allclose(out.states.h[2, :, 1], fresh.states.h[0, :, 1], atol=1e-3)  # sequence 1 carried on
    torch.testing.assert_close(out.states.h[:, :, 1], no_reset.states.h[:, :, 1])


@pytest.mark.parametrize("pattern", ["none", "aligned", "random", "every_step"])
def test_layerwise_unroll_equals_the_stepwise_reference(pattern: str) -> None:
    """AgentCore.forward (input projections batched over time) is nn.LSTM stepped one call at a time:
    outputs, every step's h and c, the final state, and the gradients of all of them."""
    torch.manual_seed(0)
    core = AgentCore(input_size=6, hidden_size=5, num_layers=2)
    T, B = 9, 4
    notdone = torch.ones(T, B, dtype=torch.bool)
    if pattern == "aligned":
        notdone[0] = notdone[5] = False
    elif pattern == "random":
        notdone = torch.rand(T, B, generator=torch.Generator().manual_seed(1)) > 0.3
    elif pattern == "every_step":
        notdone[:] = False
    inputs = torch.randn(T, B, 6, requires_grad=True)
    start = CoreState(torch.randn(2, B, 5, requires_grad=True), torch.randn(2, B, 5, requires_grad=True))
    results = []
    for unroll in (core.forward, core.forward_stepwise):
        out = unroll(inputs, notdone, start)
        loss = (out.outputs**2).sum() + (out.states.h * 0.5).sum() + out.states.c.sum() + out.final_state.c.sum()
        grads = torch.autograd.grad(loss, [inputs, start.h, start.c, *core.parameters()])
        results.append((out, grads))
    (fast, fast_grads), (ref, ref_grads) = results
    torch.testing.assert_close(fast.outputs, ref.outputs)
    torch.testing.assert_close(fast.states.h, ref.states.h)
    torch.testing.assert_close(fast.states.c, ref.states.c)
    torch.testing.assert_close(fast.final_state.h, ref.final_state.h)
    torch.testing.assert_close(fast.final_state.c, ref.final_state.c)
    for got, want in zip(fast_grads, ref_grads, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)


def test_core_state_protocol_shapes() -> None:
    torch.manual_seed(0)
    core = AgentCore(input_size=5, hidden_size=6, num_layers=2)
    T, B = 3, 2
    out = core(torch.randn(T, B, 5), torch.ones(T, B, dtype=torch.bool), core.initial_state(B))
    assert out.outputs.shape == (T, B, 6)
    assert out.states.h.shape == out.states.c.shape == (T, 2, B, 6)
    assert out.final_state.h.shape == (2, B, 6)
    torch.testing.assert_close(out.states.h[:, -1], out.outputs)  # top layer's h is the output
    torch.testing.assert_close(out.final_state.h, out.states.h[-1])
    torch.testing.assert_close(out.final_state.c, out.states.c[-1])


def test_agent_output_shapes_with_paper_sizes() -> None:
    torch.manual_seed(0)
    T, B = 2, 1
    agent = LSTMAgent(NetConfig(), frame_height=36, frame_width=48)
    out = agent(**random_inputs(T, B), state=agent.initial_state(B))
    assert out.logits.shape == (T, B, NUM_ACTIONS)
    assert out.values.shape == (T, B)
    assert out.core_outputs.shape == (T, B, 256)
    assert out.states.h.shape == out.states.c.shape == (T, 2, B, 256)
    assert out.final_state.h.shape == (2, B, 256)
    assert out.embeddings.shape == (T, B, 500)


def test_agent_reset_ignores_previous_action_and_reward() -> None:
    """At an episode start the agent acts as a fresh one, whatever state, action and reward preceded it."""
    torch.manual_seed(0)
    agent = LSTMAgent(TINY, 36, 48)
    inputs = random_inputs(3, 2, seed=1)
    inputs["notdone"][1] = False  # frame 1 starts a new episode in both sequences
    carried = CoreState(torch.randn(2, 2, 8), torch.randn(2, 2, 8))
    out = agent(**inputs, state=carried)
    fresh_inputs = {k: v[1:].clone() for k, v in inputs.items()}
    fresh_inputs["prev_action"][0] = (fresh_inputs["prev_action"][0] + 1) % NUM_ACTIONS  # ignored at a reset
    fresh_inputs["prev_reward"][0] += 1.0  # ignored at a reset
    fresh = agent(**fresh_inputs, state=agent.initial_state(2))
    torch.testing.assert_close(out.logits[1:], fresh.logits)
    torch.testing.assert_close(out.states.h[1:], fresh.states.h)
    torch.testing.assert_close(out.states.c[1:], fresh.states.c)


@pytest.mark.parametrize("B", [1, 3])
def test_split_unroll_equals_full_unroll(B: int) -> None:
    torch.manual_seed(0)
    agent = LSTMAgent(TINY, 36, 48)
    T = 6
    inputs = random_inputs(T, B, seed=2)
    inputs["notdone"][4, 0] = False  # one episode boundary inside the second half
    full = agent(**inputs, state=agent.initial_state(B))
    first = agent(**{k: v[:3] for k, v in inputs.items()}, state=agent.initial_state(B))
    second = agent(**{k: v[3:] for k, v in inputs.items()}, state=first.final_state)
    torch.testing.assert_close(torch.cat([first.logits, second.logits]), full.logits)
    torch.testing.assert_close(torch.cat([first.values, second.values]), full.values)
    torch.testing.assert_close(torch.cat([first.states.h, second.states.h]), full.states.h)
    torch.testing.assert_close(torch.cat([first.states.c, second.states.c]), full.states.c)
    torch.testing.assert_close(second.final_state.h, full.final_state.h)


def test_impala_loss_reaches_every_agent_parameter() -> None:
    torch.manual_seed(0)
    agent = LSTMAgent(TINY, 36, 48)
    T, B = 4, 2
    inputs = random_inputs(T + 1, B, seed=3)  # T + 1 steps: the last one only bootstraps
    out = agent(**inputs)
    loss = losses.impala_loss(
        learner_logits=out.logits[:-1],
        learner_values=out.values[:-1],
        bootstrap_value=out.values[-1],
        behaviour_logits=torch.randn(T, B, NUM_ACTIONS),
        actions=inputs["prev_action"][1:],
        rewards=inputs["prev_reward"][1:],
        discounts=torch.full((T, B), 0.99),
    )
    loss["total_loss"].backward()
    for name, param in agent.named_parameters():
        assert param.grad is not None and param.grad.abs().sum() > 0, name


def test_embedding_norm_is_optional_and_gives_unit_scale() -> None:
    from dataclasses import replace

    cfg = NetConfig(encoder="conv", embedding_size=32, lstm_size=16, head_size=8, conv_channels=(4, 4, 4))
    plain = LSTMAgent(cfg, 36, 48)
    normed = LSTMAgent(replace(cfg, embedding_norm=True), 36, 48)
    assert not any(k.startswith("embedding_norm") for k in plain.state_dict())
    assert {"embedding_norm.weight", "embedding_norm.bias"} <= set(normed.state_dict())
    frames = torch.randint(0, 256, (2, 3, 36, 48, 3), dtype=torch.uint8)
    z = normed.encode(frames)
    assert z.shape == (2, 3, 32)
    assert torch.allclose(z.mean(-1), torch.zeros(2, 3), atol=1e-5)
    assert torch.allclose(z.std(-1, unbiased=False), torch.ones(2, 3), atol=1e-2)


# ----------------------------------------------------------------------------- acting
def one_step(B: int, seed: int = 0) -> tuple[LSTMAgent, dict[str, torch.Tensor], CoreState]:
    """A tiny agent, one step of B rooms' inputs (frames [B, H, W, 3]) and a random, non-zero state."""
    torch.manual_seed(seed)
    agent = LSTMAgent(TINY, 36, 48).eval()
    step = {k: v[0] for k, v in random_inputs(1, B, seed=seed).items()}
    gen = torch.Generator().manual_seed(seed + 1)
    shape = (TINY.lstm_layers, B, TINY.lstm_size)
    return agent, step, CoreState(torch.randn(shape, generator=gen), torch.randn(shape, generator=gen))


def test_greedy_sampler_takes_the_arg_max() -> None:
    logits = torch.randn(5, NUM_ACTIONS, generator=torch.Generator().manual_seed(0))
    assert torch.equal(ActionSampler(greedy=True)(logits), logits.argmax(-1))
    agent, step, state = one_step(3)
    acted = agent.act(
        step["obs_rgb"], step["prev_action"], step["prev_reward"], ~step["notdone"], state, ActionSampler(True)
    )
    assert torch.equal(acted.action, acted.logits.argmax(-1))


def test_act_is_one_step_of_the_unroll() -> None:
    agent, step, state = one_step(3)
    acted = agent.act(
        step["obs_rgb"], step["prev_action"], step["prev_reward"], ~step["notdone"], state, ActionSampler(True)
    )
    with torch.no_grad():
        out = agent(*(step[k][None] for k in ("obs_rgb", "prev_action", "prev_reward", "notdone")), state)
    assert acted.action.shape == (3,) and acted.action.dtype == torch.long
    torch.testing.assert_close(acted.logits, out.logits[0], atol=0, rtol=0)
    torch.testing.assert_close(acted.values, out.values[0], atol=0, rtol=0)
    torch.testing.assert_close(acted.embeddings, out.embeddings[0], atol=0, rtol=0)
    for got, want in zip(acted.state, out.final_state, strict=True):
        torch.testing.assert_close(got, want, atol=0, rtol=0)
    with pytest.raises(ValueError, match="obs_rgb must be"):
        agent.act(
            step["obs_rgb"][None], step["prev_action"], step["prev_reward"], step["notdone"], state, ActionSampler()
        )


def test_sampling_with_a_seeded_generator_reproduces() -> None:
    agent, step, state = one_step(4)
    inputs = (step["obs_rgb"], step["prev_action"], step["prev_reward"], ~step["notdone"], state)

    def draws(seed: int) -> torch.Tensor:
        sampler = ActionSampler(generator=torch.Generator().manual_seed(seed))
        return torch.stack([agent.act(*inputs, sampler).action for _ in range(20)])  # [20, 4]

    first = draws(7)
    assert torch.equal(first, draws(7))
    assert not torch.equal(first, draws(8))
    logits = agent.act(*inputs, ActionSampler(True)).logits
    gen = torch.Generator().manual_seed(7)  # the draws are torch.multinomial's on the softmax, in order
    expected = [torch.multinomial(torch.softmax(logits, -1), 1, generator=gen).squeeze(-1) for _ in range(20)]
    assert torch.equal(first, torch.stack(expected))


def test_first_flag_resets_the_state_as_the_notdone_mask_does() -> None:
    agent, step, state = one_step(3)
    first = torch.tensor([True, False, True])
    acted = agent.act(step["obs_rgb"], step["prev_action"], step["prev_reward"], first, state, ActionSampler(True))
    with torch.no_grad():  # the unroll with notdone False at those rows
        out = agent(step["obs_rgb"][None], step["prev_action"][None], step["prev_reward"][None], ~first[None], state)
    torch.testing.assert_close(acted.logits, out.logits[0], atol=0, rtol=0)
    fresh = agent.act(  # a new episode: zero state, zero previous action and reward
        step["obs_rgb"],
        torch.zeros(3, dtype=torch.long),
        torch.zeros(3),
        torch.ones(3, dtype=torch.bool),
        agent.initial_state(3),
        ActionSampler(True),
    )
    torch.testing.assert_close(acted.logits[first], fresh.logits[first], atol=0, rtol=0)
    for got, want in zip(acted.state, fresh.state, strict=True):
        torch.testing.assert_close(got[:, first], want[:, first], atol=0, rtol=0)
        assert not torch.allclose(got[:, 1], want[:, 1])  # the continuing room kept its memory

"""The agents' networks (paper Appendix A, "Agents"): frame encoder, LSTM core, policy and value heads.

* :class:`PaperResNet`, the paper's input encoder: 6 bottleneck residual blocks of 64 channels
  (bottleneck 32), strides (2, 1, 2, 1, 2, 1), ReLU, no batch-norm, then flatten and a linear
  layer to a 500-d frame embedding.  :class:`ConvEncoder` is a cheaper 3-layer conv net for the
  ``cpu`` preset (the ResNet trains at about 30 frames/s on 2 cores).
* :class:`AgentCore`, a 2-layer LSTM of 256 units fed [frame embedding, one-hot previous action,
  previous reward], whose state is reset at episode starts.  It is unrolled layer by layer with each
  layer's input projection batched over time (:meth:`AgentCore.forward`);
  :meth:`AgentCore.forward_stepwise`, one ``nn.LSTM`` call per step, is the reference it is tested against.
* :class:`PolicyValueHeads`, single-hidden-layer MLPs of 200 units for the 26 action logits and
  the value baseline.
* :class:`LSTMAgent` composes them: the paper's "LSTM" agent and the body of the predictive ones.

All sequences are time-major ``[T, B, ...]``.

Agent state protocol
--------------------
This is what the QA probe (and the simulation network of the predictive agents) reads, and what
any user's agent has to provide to be probed post-hoc:

* A recurrent state is a :class:`CoreState` ``(h, c)``, each ``[num_layers, B, hidden]`` (the
  layout of ``torch.nn.LSTM``; layer 0 is the bottom layer).  The initial state is all zeros.
* An unroll of T steps returns ``states``: a :class:`CoreState` whose ``h`` and ``c`` are
  ``[T, num_layers, B, hidden]``; ``states.h[t]`` / ``states.c[t]`` is the state *after* the core
  consumed step t (so ``states.h[t, -1]`` equals ``core_outputs[t]``), i.e. the agent's memory
  once it has seen frame t.  ``final_state`` is the state after the last step (``states[:, -1]``
  without the time axis); feed it as ``state`` of the next unroll to continue.
* ``notdone[t]`` is False where frame t is the first of a new episode.  Before step t the state
  is multiplied by ``notdone[t]`` (torchbeast ``AtariNet``, cleanrl ``ppo_atari_lstm``), and the
  previous action and reward inputs are zeroed there too, so the first step of an episode sees
  exactly what it would see from a fresh initial state, whatever the actor wrote in those slots.
  The first frame after ``env.reset()`` (an actor's very first frame included) has notdone False.

Acting
------
Everything that runs the agent in a room (the training actors, :func:`agents.rollout.rollout`, evaluation,
the diagnostics, the web app's sessions) takes one step for a batch of rooms with :meth:`LSTMAgent.act`,
and picks the actions with one :class:`ActionSampler`: the arg-max, or a draw from the softmax.  The loop
around it (frames in, actions out, the rooms stepped, episodes' ends) is :class:`agents.act.AgentStepper`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from env.actions import NUM_ACTIONS

EncoderKind = Literal["resnet", "conv"]


@dataclass(frozen=True)
class NetConfig:
    """Sizes of the agent's networks; the defaults are the paper's (Appendix A, hyper-parameter table)."""

    encoder: EncoderKind = "resnet"
    """Frame encoder: the paper's ``"resnet"`` or the cheaper 3-layer ``"conv"``."""
    embedding_size: int = 500
    """Size of the frame embedding z_t (the encoder's final linear layer)."""
    lstm_size: int = 256
    """Hidden units per layer of the LSTM core."""
    lstm_layers: int = 2
    """Number of stacked LSTM layers in the core."""
    head_size: int = 200
    """Hidden units of the policy MLP and, separately, of the value MLP."""
    resnet_channels: int = 64
    """Channels of each residual block's output (``"resnet"`` only)."""
    resnet_bottleneck: int = 32
    """Channels inside each residual block's bottleneck (``"resnet"`` only)."""
    resnet_strides: tuple[int, ...] = (2, 1, 2, 1, 2, 1)
    """Stride of each residual block, one entry per block (``"resnet"`` only)."""
    conv_channels: tuple[int, ...] = (32, 64, 64)
    """Output channels of each 3x3, stride-2 conv layer (``"conv"`` only)."""
    embedding_norm: bool = False
    """LayerNorm on the frame embedding (not in the paper).  At PyTorch's default initialisation the
    embedding of a [0, 1] frame is ~0.01 per unit, beside the core's one-hot action input of 1, so the
    frame barely reaches the LSTM; normalising gives it unit scale from the first update."""
    embedding_relu: bool = True
    """ReLU on the encoder's final linear layer (the paper's "linear layer ... ReLU").  Off, a LayerNorm on the
    embedding sees the linear layer's output itself: a ReLU straight before it leaves 22-30% of units dead."""
    pixel_mean: float = 0.38
    """Subtracted from the [0, 1] pixels before the encoder (the mean pixel of explorer frames in the cpu rooms)."""
    pixel_std: float = 0.11
    """The centred pixels are divided by this (their spread in the same frames), so the encoder sees unit scale."""
    init: Literal["kaiming", "torch"] = "kaiming"
    """Initialisation of the encoder and heads: ``"kaiming"`` (normal, for ReLU, biases zero; the LSTM's recurrent
    weights orthogonal) or PyTorch's defaults.  At PyTorch's default the embedding barely changes across frames
    (its spread 0.0024 against 0.064), so after the LayerNorm the core sees nearly the same vector for every frame."""
    conv_head: Literal["flatten", "pool"] = "flatten"
    """How the conv encoder's last feature map becomes the embedding (``"conv"`` only): ``"flatten"`` (a linear layer
    on every grid cell, learning each position on its own) or ``"pool"`` (global average and max pooling, then the
    linear layer: the same object reads the same wherever it is in view)."""
    core_forget_bias: float = 1.0
    """Start value of the core LSTM's forget-gate biases (IMPALA's and R2D2's LSTMs use 1; PyTorch's is 0, which
    halves the memory every step at initialisation)."""

    def __post_init__(self) -> None:
        if self.encoder not in ("resnet", "conv"):
            raise ValueError(f"NetConfig.encoder must be 'resnet' or 'conv', got {self.encoder!r}")
        for name in ("embedding_size", "lstm_size", "lstm_layers", "head_size", "resnet_channels", "resnet_bottleneck"):
            if getattr(self, name) < 1:
                raise ValueError(f"NetConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.init not in ("kaiming", "torch"):
            raise ValueError(f"NetConfig.init must be 'kaiming' or 'torch', got {self.init!r}")
        if self.conv_head not in ("flatten", "pool"):
            raise ValueError(f"NetConfig.conv_head must be 'flatten' or 'pool', got {self.conv_head!r}")
        if not self.pixel_std > 0:
            raise ValueError(f"NetConfig.pixel_std must be > 0, got {self.pixel_std}")
        for name in ("resnet_strides", "conv_channels"):
            values = getattr(self, name)
            if not values or min(values) < 1:
                raise ValueError(f"NetConfig.{name} must be a non-empty tuple of positive ints, got {values}")


def standardise_frames(obs_rgb: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """uint8 frames ``[..., H, W, 3]`` -> float ``[N, 3, H, W]``, centred by ``mean`` and scaled by ``std``."""
    return frames_to_float(obs_rgb).sub_(mean).div_(std)  # in place: two frame-sized tensors fewer per batch


#: What a saved NetConfig that predates a field meant by it: the network as it was trained then.
LEGACY_NET_FIELDS: dict[str, object] = {
    "embedding_relu": True,
    "pixel_mean": 0.0,
    "pixel_std": 1.0,
    "init": "torch",
    "core_forget_bias": 0.0,
    "conv_head": "flatten",
}


def frames_to_float(obs_rgb: torch.Tensor) -> torch.Tensor:
    """uint8 frames ``[..., H, W, 3]`` -> float ``[N, 3, H, W]`` in [0, 1], leading dims flattened."""
    if obs_rgb.dtype != torch.uint8:
        raise TypeError(f"frames must be uint8 RGB, got {obs_rgb.dtype}")
    frames = obs_rgb.reshape(-1, *obs_rgb.shape[-3:])  # [N, H, W, 3]
    return frames.permute(0, 3, 1, 2).float().div_(255.0)  # [N, 3, H, W]


def _conv_out(size: int, stride: int) -> int:
    """Output length of a 3x3 conv with padding 1 (or a 1x1 conv, padding 0) at this stride."""
    return (size - 1) // stride + 1


class BottleneckBlock(nn.Module):
    """Pre-activation bottleneck residual block (He et al. 2016) without batch-norm.

    ``y = shortcut(x) + W_expand relu(W_3x3,stride relu(W_reduce relu(x)))``, where the shortcut is
    the identity, or a strided 1x1 projection when the stride or the channel count changes.
    """

    def __init__(self, in_channels: int, out_channels: int, bottleneck: int, stride: int) -> None:
        super().__init__()
        self.reduce = nn.Conv2d(in_channels, bottleneck, kernel_size=1)
        self.conv = nn.Conv2d(bottleneck, bottleneck, kernel_size=3, stride=stride, padding=1)
        self.expand = nn.Conv2d(bottleneck, out_channels, kernel_size=1)
        self.shortcut: nn.Module = (
            nn.Identity()
            if stride == 1 and in_channels == out_channels
            else nn.Conv2d(in_channels, out_channels, kernel_size=1, stride=stride)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.reduce(F.relu(x))
        y = self.conv(F.relu(y))
        y = self.expand(F.relu(y))
        return self.shortcut(x) + y


class PaperResNet(nn.Module):
    """The paper's frame encoder: bottleneck residual blocks, flatten, linear + ReLU to the embedding."""

    def __init__(
        self,
        height: int,
        width: int,
        embedding_size: int = 500,
        channels: int = 64,
        bottleneck: int = 32,
        strides: tuple[int, ...] = (2, 1, 2, 1, 2, 1),
        embedding_relu: bool = True,
    ) -> None:
        super().__init__()
        self.embedding_relu = embedding_relu
        blocks = []
        in_channels = 3
        for stride in strides:
            blocks.append(BottleneckBlock(in_channels, channels, bottleneck, stride))
            in_channels = channels
            height, width = _conv_out(height, stride), _conv_out(width, stride)
        self.blocks = nn.Sequential(*blocks)
        self.fc = nn.Linear(channels * height * width, embedding_size)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """frames [N, 3, H, W] float in [0, 1] -> embeddings [N, embedding_size]."""
        # NCHW: on channels-last frames (as they arrive) oneDNN's backward here corrupted the C heap now and then
        # (torch 2.13 on CPU, a learner batch of 96x72 frames; docs/notes/2026-12-16-faster-learner.md).
        x = F.relu(self.blocks(frames.contiguous()))  # final activation of the pre-activation stack
        z = self.fc(torch.flatten(x, 1))
        return F.relu(z) if self.embedding_relu else z


class ConvEncoder(nn.Module):
    """A cheaper frame encoder: 3x3 stride-2 conv layers with ReLU, flatten, linear + ReLU."""

    def __init__(
        self,
        height: int,
        width: int,
        embedding_size: int,
        channels: tuple[int, ...] = (32, 64, 64),
        embedding_relu: bool = True,
        head: str = "flatten",
    ) -> None:
        super().__init__()
        self.embedding_relu = embedding_relu
        self.head = head
        layers: list[nn.Module] = []
        in_channels = 3
        for out_channels in channels:
            # In place: a conv's backward needs its input, not its output (one feature map fewer per layer).
            layers += [nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=2, padding=1), nn.ReLU(inplace=True)]
            in_channels = out_channels
            height, width = _conv_out(height, 2), _conv_out(width, 2)
        self.convs = nn.Sequential(*layers)
        features = 2 * in_channels if head == "pool" else in_channels * height * width
        self.fc = nn.Linear(features, embedding_size)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """frames [N, 3, H, W] float in [0, 1] -> embeddings [N, embedding_size]."""
        x = self.convs(frames)  # [N, C, h, w]
        if self.head == "pool":
            x = torch.cat([x.mean((2, 3)), x.amax((2, 3))], dim=1)  # [N, 2C]
        z = self.fc(torch.flatten(x, 1))
        return F.relu(z) if self.embedding_relu else z


def make_encoder(cfg: NetConfig, height: int, width: int) -> nn.Module:
    """The frame encoder ``cfg.encoder`` names, for frames of ``height`` x ``width`` pixels."""
    if cfg.encoder == "resnet":
        return PaperResNet(
            height,
            width,
            cfg.embedding_size,
            cfg.resnet_channels,
            cfg.resnet_bottleneck,
            cfg.resnet_strides,
            cfg.embedding_relu,
        )
    return ConvEncoder(height, width, cfg.embedding_size, cfg.conv_channels, cfg.embedding_relu, cfg.conv_head)


def kaiming_init(module: nn.Module) -> None:
    """Every conv and linear layer of ``module`` Kaiming-normal for a ReLU (fan-in), its bias zero."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Linear)):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def init_lstm(lstm: nn.LSTM, forget_bias: float, orthogonal: bool) -> None:
    """Forget-gate biases at ``forget_bias`` (on ``bias_ih``; ``bias_hh``'s at 0), optionally orthogonal recurrent
    weights and zero biases elsewhere.  ``torch.nn.LSTM`` orders its gates (input, forget, cell, output)."""
    hidden = lstm.hidden_size
    for name, param in lstm.named_parameters():
        with torch.no_grad():
            if orthogonal and name.startswith("weight_hh"):
                for gate in range(4):
                    nn.init.orthogonal_(param[gate * hidden : (gate + 1) * hidden])
            elif name.startswith("bias"):
                if orthogonal:
                    param.zero_()
                if name.startswith("bias_ih"):
                    param[hidden : 2 * hidden] = forget_bias
                else:
                    param[hidden : 2 * hidden] = 0.0


class CoreState(NamedTuple):
    """LSTM state: ``h`` and ``c`` each [num_layers, B, hidden] (or [T, num_layers, B, hidden] per step)."""

    h: torch.Tensor
    c: torch.Tensor


class CoreOutput(NamedTuple):
    """An unroll of :class:`AgentCore`."""

    outputs: torch.Tensor  # [T, B, hidden], top-layer h of each step
    states: CoreState  # h, c each [T, num_layers, B, hidden], the state after each step
    final_state: CoreState  # h, c each [num_layers, B, hidden], the state after the last step


class AgentCore(nn.Module):
    """Stacked LSTM unrolled step by step, its state multiplied by ``notdone`` before every step."""

    def __init__(self, input_size: int, hidden_size: int = 256, num_layers: int = 2) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.num_layers = num_layers
        self.lstm = nn.LSTM(input_size, hidden_size, num_layers)

    def initial_state(self, batch_size: int, device: torch.device | None = None) -> CoreState:
        """All-zero state for ``batch_size`` sequences."""
        shape = (self.num_layers, batch_size, self.hidden_size)
        return CoreState(torch.zeros(shape, device=device), torch.zeros(shape, device=device))

    def forward(self, inputs: torch.Tensor, notdone: torch.Tensor, state: CoreState) -> CoreOutput:
        """Unroll over inputs [T, B, input_size] with notdone [T, B] from ``state`` ([num_layers, B, hidden]).

        The same function as :meth:`forward_stepwise` (the ``nn.LSTM``'s own weights and gate order), computed
        layer by layer: each layer's input projection for all T steps is one matmul, and only the recurrent
        ``h @ W_hh`` and the gates run per step, with the layer's state masked by ``notdone[t]`` before step t.
        Measured on the learner's update (docs/benchmarks.md): SimCore's 17% shorter than with one ``nn.LSTM``
        call per step, the LSTM agent's within the noise (a fused ``nn.LSTM`` call over the whole sequence
        cannot reset the state mid-unroll nor return each step's c).
        A single step (the actors' case) takes the plain call.
        """
        self._check(inputs, notdone)
        if inputs.shape[0] == 1:
            return self.forward_stepwise(inputs, notdone, state)
        step_masks = notdone.to(inputs.dtype).unsqueeze(-1).unbind(0)  # T x [B, 1]
        layer_in, hs, cs = inputs, [], []
        for layer in range(self.num_layers):
            w_ih, w_hh, b_ih, b_hh = self.lstm._flat_weights[4 * layer : 4 * layer + 4]
            # unbind, not projected[t]: indexing's backward would add a zero-filled [T, B, 4 hidden] per step.
            projected = F.linear(layer_in, w_ih, b_ih + b_hh).unbind(0)  # T x [B, 4 hidden]: gates i, f, g, o
            w_hh_t = w_hh.t()
            h, c = state.h[layer], state.c[layer]
            seq_h, seq_c = [], []
            for t, mask in enumerate(step_masks):
                h, c = h * mask, c * mask
                i, f, g, o = torch.addmm(projected[t], h, w_hh_t).chunk(4, dim=-1)
                c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
                h = torch.sigmoid(o) * torch.tanh(c)
                seq_h.append(h)
                seq_c.append(c)
            layer_in = torch.stack(seq_h)  # [T, B, hidden]: the next layer's input
            hs.append(layer_in)
            cs.append(torch.stack(seq_c))
        h_all, c_all = torch.stack(hs, 1), torch.stack(cs, 1)  # [T, num_layers, B, hidden]
        return CoreOutput(
            outputs=layer_in,
            states=CoreState(h_all, c_all),
            final_state=CoreState(h_all[-1], c_all[-1]),
        )

    def forward_stepwise(self, inputs: torch.Tensor, notdone: torch.Tensor, state: CoreState) -> CoreOutput:
        """The reference unroll: one LSTM call per step, the state masked by ``notdone`` before each."""
        self._check(inputs, notdone)
        h, c = state
        hs, cs, outputs = [], [], []
        for t in range(inputs.shape[0]):
            mask = notdone[t].to(h.dtype).view(1, -1, 1)  # [1, B, 1]
            output, (h, c) = self.lstm(inputs[t : t + 1], (h * mask, c * mask))
            outputs.append(output[0])
            hs.append(h)
            cs.append(c)
        return CoreOutput(
            outputs=torch.stack(outputs),  # [T, B, hidden]
            states=CoreState(torch.stack(hs), torch.stack(cs)),  # [T, num_layers, B, hidden]
            final_state=CoreState(h, c),
        )

    @staticmethod
    def _check(inputs: torch.Tensor, notdone: torch.Tensor) -> None:
        if inputs.dim() != 3 or notdone.shape != inputs.shape[:2]:
            raise ValueError(
                f"inputs must be [T, B, I] and notdone [T, B], got {tuple(inputs.shape)}, {tuple(notdone.shape)}"
            )


class PolicyValueHeads(nn.Module):
    """Policy logits and value baseline, each from its own single-hidden-layer ReLU MLP."""

    def __init__(self, input_size: int, hidden_size: int = 200, num_actions: int = NUM_ACTIONS) -> None:
        super().__init__()
        self.policy = nn.Sequential(nn.Linear(input_size, hidden_size), nn.ReLU(), nn.Linear(hidden_size, num_actions))
        self.value = nn.Sequential(nn.Linear(input_size, hidden_size), nn.ReLU(), nn.Linear(hidden_size, 1))

    def forward(self, core_outputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """core_outputs [T, B, input_size] -> (logits [T, B, num_actions], values [T, B])."""
        return self.policy(core_outputs), self.value(core_outputs).squeeze(-1)


class AgentOutput(NamedTuple):
    """One unroll of :class:`LSTMAgent` (see the module docstring for the state protocol)."""

    logits: torch.Tensor  # [T, B, num_actions]
    values: torch.Tensor  # [T, B]
    core_outputs: torch.Tensor  # [T, B, lstm_size]
    states: CoreState  # h, c each [T, lstm_layers, B, lstm_size]
    final_state: CoreState  # h, c each [lstm_layers, B, lstm_size]
    embeddings: torch.Tensor  # [T, B, embedding_size], frame embeddings z_t


@dataclass(frozen=True)
class ActionSampler:
    """How an acting agent picks its actions from its logits: the arg-max, or a draw from the softmax."""

    greedy: bool = False
    """Take the arg-max action instead of sampling."""
    generator: torch.Generator | None = None
    """The random stream of the draws (torch's global one when None); unused when ``greedy``."""

    def __call__(self, logits: torch.Tensor) -> torch.Tensor:
        """Actions ``[B]`` (long) from logits ``[B, A]``."""
        if self.greedy:
            return logits.argmax(-1)
        return torch.multinomial(torch.softmax(logits, -1), 1, generator=self.generator).squeeze(-1)


class AgentStep(NamedTuple):
    """One step of :meth:`LSTMAgent.act` for B rooms."""

    action: torch.Tensor  # [B] long, chosen by the sampler from logits
    logits: torch.Tensor  # [B, num_actions]
    values: torch.Tensor  # [B], the value baseline
    state: CoreState  # h, c each [lstm_layers, B, lstm_size]: the state after consuming this frame
    embeddings: torch.Tensor  # [B, embedding_size], frame embeddings z_t


class LSTMAgent(nn.Module):
    """Encoder + LSTM core + policy/value heads: the paper's LSTM agent."""

    def __init__(self, cfg: NetConfig, frame_height: int, frame_width: int, num_actions: int = NUM_ACTIONS) -> None:
        super().__init__()
        self.cfg = cfg
        self.num_actions = num_actions
        self.encoder = make_encoder(cfg, frame_height, frame_width)
        # Created only when asked for, so checkpoints of agents without it keep their state_dict keys.
        self.embedding_norm = nn.LayerNorm(cfg.embedding_size) if cfg.embedding_norm else None
        self.core = AgentCore(cfg.embedding_size + num_actions + 1, cfg.lstm_size, cfg.lstm_layers)
        self.heads = PolicyValueHeads(cfg.lstm_size, cfg.head_size, num_actions)
        self.register_buffer("pixel_mean", torch.tensor(cfg.pixel_mean), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(cfg.pixel_std), persistent=False)
        if cfg.init == "kaiming":
            kaiming_init(self.encoder)
            kaiming_init(self.heads)
            # Near-uniform policy and a value near zero at the start (cleanrl's std 0.01 and 1 output layers).
            for layer, std in ((self.heads.policy[-1], 0.01), (self.heads.value[-1], 1.0)):
                nn.init.normal_(layer.weight, std=std / layer.in_features**0.5)
        if cfg.init == "kaiming" or cfg.core_forget_bias != 0.0:
            init_lstm(self.core.lstm, cfg.core_forget_bias, orthogonal=cfg.init == "kaiming")
        if isinstance(self.encoder, ConvEncoder):
            # Channels-last conv weights, as the frames arrive (H, W, 3): oneDNN's convolutions then skip the layout
            # reorders (~20% of the encoder's forward and backward on CPU).  After the initialisation: same values.
            self.encoder.to(memory_format=torch.channels_last)

    def initial_state(self, batch_size: int) -> CoreState:
        """All-zero core state for ``batch_size`` sequences, on the agent's device."""
        return self.core.initial_state(batch_size, device=next(self.parameters()).device)

    def frame_features(self, obs_rgb: torch.Tensor) -> torch.Tensor:
        """uint8 frames [..., H, W, 3] -> the encoder's output [N, embedding_size] (before any LayerNorm), on the
        standardised pixels."""
        return self.encoder(standardise_frames(obs_rgb, self.pixel_mean, self.pixel_std))

    def encode(self, obs_rgb: torch.Tensor) -> torch.Tensor:
        """uint8 frames [T, B, H, W, 3] -> frame embeddings [T, B, embedding_size]."""
        z = self.frame_features(obs_rgb)
        if self.embedding_norm is not None:
            z = self.embedding_norm(z)
        return z.view(*obs_rgb.shape[:2], -1)

    def forward(
        self,
        obs_rgb: torch.Tensor,
        prev_action: torch.Tensor,
        prev_reward: torch.Tensor,
        notdone: torch.Tensor,
        state: CoreState | None = None,
    ) -> AgentOutput:
        """Unroll the agent over T steps of B sequences.

        Args:
            obs_rgb: [T, B, H, W, 3] uint8 frames.
            prev_action: [T, B] long, the action taken before frame t (ignored where ``notdone`` is False).
            prev_reward: [T, B] the reward received before frame t (ignored where ``notdone`` is False).
            notdone: [T, B] bool, False where frame t starts a new episode.
            state: core state at the start of the unroll; all zeros when None.
        """
        if obs_rgb.dim() != 5:
            raise ValueError(f"obs_rgb must be [T, B, H, W, 3], got {tuple(obs_rgb.shape)}")
        if state is None:
            state = self.initial_state(obs_rgb.shape[1])
        embeddings = self.encode(obs_rgb)  # [T, B, E]
        core = self.core(self.core_inputs(embeddings, prev_action, prev_reward, notdone), notdone, state)
        logits, values = self.heads(core.outputs)
        return AgentOutput(logits, values, core.outputs, core.states, core.final_state, embeddings)

    @torch.no_grad()
    def act(
        self,
        obs_rgb: torch.Tensor,
        prev_action: torch.Tensor,
        prev_reward: torch.Tensor,
        first: torch.Tensor,
        state: CoreState,
        sampler: ActionSampler,
    ) -> AgentStep:
        """One step of B rooms: consume their frames and pick the next actions with ``sampler``.

        Args:
            obs_rgb: [B, H, W, 3] uint8 frames.
            prev_action: [B] long, the action that led to the frame (ignored where ``first``).
            prev_reward: [B] the reward it earned (ignored where ``first``).
            first: [B] bool, True where the frame starts an episode (``notdone`` False: the state is reset).
            state: the core state before these frames, [lstm_layers, B, lstm_size] each.
            sampler: how the actions are picked from the logits.
        """
        if obs_rgb.dim() != 4:
            raise ValueError(f"obs_rgb must be [B, H, W, 3], got {tuple(obs_rgb.shape)}")
        notdone = torch.logical_not(first)
        out = self(obs_rgb[None], prev_action[None], prev_reward[None], notdone[None], state)
        logits = out.logits[0]  # [B, A]
        return AgentStep(sampler(logits), logits, out.values[0], out.final_state, out.embeddings[0])

    def core_inputs(
        self, embeddings: torch.Tensor, prev_action: torch.Tensor, prev_reward: torch.Tensor, notdone: torch.Tensor
    ) -> torch.Tensor:
        """The core's input [T, B, E + A + 1]: frame embedding, one-hot previous action, previous reward (the
        last two zeroed where ``notdone`` is False)."""
        mask = notdone.to(embeddings.dtype).unsqueeze(-1)  # [T, B, 1]
        one_hot_action = F.one_hot(prev_action, self.num_actions).to(embeddings.dtype)  # [T, B, A]
        return torch.cat(
            [embeddings, one_hot_action * mask, prev_reward.unsqueeze(-1).to(embeddings.dtype) * mask], dim=-1
        )


class ZeroFramesAgent(LSTMAgent):
    """The paper's question-only baseline: "a question-only agent that receives zero-masked observations".

    The mask sits in the model's input path (:meth:`encode`), so actors and learner agree and a
    probe reading its state learns nothing from the frames.  The previous action and reward
    are still fed to the core: they are the agent's own history, not observations of the room.
    """

    def frame_features(self, obs_rgb: torch.Tensor) -> torch.Tensor:
        """uint8 frames [..., H, W, 3] -> the encoder's output [N, embedding_size] (before any LayerNorm), on the
        standardised pixels."""
        return self.encoder(standardise_frames(obs_rgb, self.pixel_mean, self.pixel_std))

    def encode(self, obs_rgb: torch.Tensor) -> torch.Tensor:
        """Embeddings of all-black frames: uint8 [T, B, H, W, 3] -> [T, B, embedding_size]."""
        return super().encode(torch.zeros_like(obs_rgb))


AGENT_CLASSES: dict[str, type[LSTMAgent]] = {
    "lstm": LSTMAgent,
    "question_only": ZeroFramesAgent,
    # The predictive agents and the No-SG oracle share the LSTM agent's body; their extra
    # parts are auxiliary losses (agents.training.train.make_auxiliary_losses).
    "cpca": LSTMAgent,
    "simcore": LSTMAgent,
    "nosg": LSTMAgent,
}


def make_agent(kind: str, net: NetConfig, frame_height: int, frame_width: int) -> LSTMAgent:
    """The acting network of agent ``kind`` for frames of ``frame_height`` x ``frame_width``."""
    if kind not in AGENT_CLASSES:
        raise ValueError(f"unknown agent kind {kind!r}; choose one of {sorted(AGENT_CLASSES)}")
    return AGENT_CLASSES[kind](net, frame_height, frame_width)


ENCODER_KEYS = ("encoder.", "embedding_norm.")
"""The prefixes of what turns a frame into the core's input in an agent's ``state_dict``: the encoder and the
embedding's LayerNorm (if it has one)."""


def encoder_state(agent: LSTMAgent) -> dict[str, torch.Tensor]:
    """The agent's encoder weights (keys of :data:`ENCODER_KEYS`), as :func:`load_encoder` reads them back."""
    return {k: v.detach().clone().contiguous() for k, v in agent.state_dict().items() if k.startswith(ENCODER_KEYS)}


def load_encoder(agent: LSTMAgent, path: str | Path) -> dict[str, str]:
    """Load a perceiving encoder's weights from the safetensors file ``path`` into ``agent`` (every key of
    :data:`ENCODER_KEYS` the agent has, no other, each of the same shape), and return the file's metadata (what
    taught it).  Raises ``FileNotFoundError`` or ``ValueError`` naming what does not match."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"encoder_init {path}: no such file (a safetensors file of encoder.* and embedding_norm.* weights, e.g. "
            "from lab/experiments/perception_first/export_encoder.py)"
        )
    try:
        with safe_open(path, "pt") as f:
            weights = {k: f.get_tensor(k) for k in f.keys()}
            metadata = dict(f.metadata() or {})
    except Exception as e:  # a truncated or foreign file: safetensors' own error says which
        raise ValueError(f"encoder_init {path} is not a readable safetensors file: {e}") from e
    own = encoder_state(agent)
    missing, extra = sorted(set(own) - set(weights)), sorted(set(weights) - set(own))
    if missing or extra:
        raise ValueError(
            f"encoder_init {path} does not fit this agent's encoder: missing {missing}, unexpected {extra} "
            "(was it exported from a network of another preset?)"
        )
    wrong = [
        f"{k} {tuple(weights[k].shape)} (agent {tuple(v.shape)})" for k, v in own.items() if weights[k].shape != v.shape
    ]
    if wrong:
        raise ValueError(f"encoder_init {path}: shapes differ from this agent's: {', '.join(wrong)}")
    agent.load_state_dict(weights, strict=False)
    return metadata


def encoder_parameters(agent: LSTMAgent) -> list[nn.Parameter]:
    """What turns a frame into the core's input: the encoder and the embedding's LayerNorm (if it has one)."""
    norm = [] if agent.embedding_norm is None else list(agent.embedding_norm.parameters())
    return list(agent.encoder.parameters()) + norm


def freeze_encoder(agent: LSTMAgent) -> None:
    """Keep the agent's encoder and embedding LayerNorm out of training (``requires_grad`` off)."""
    for p in encoder_parameters(agent):
        p.requires_grad_(False)

"""SimCore's generative model (Gregor et al. 2019; paper, Section 4 and Appendix "Agents"): conditional ConvDRAW + GECO.

A conditional Convolutional DRAW (Gregor et al. 2016) models the frame ``x_{t+k}`` given the
simulated state ``s_t^k``.  Over a few DRAW steps a recurrent conv-LSTM encoder (the posterior)
reads the target and the decoder's state, a learned recurrent prior reads the decoder's state,
the latent is sampled from the posterior and fed to a recurrent conv-LSTM decoder (the
generator), which adds its write to a canvas; ``s_t^k`` conditions the prior, the encoder and
the decoder at every step, broadcast over space (as in ``gqn/generator.py`` of
wohlert/generative-query-network-pytorch).

Cost on CPUs: the frame is average-pooled to a lower modelled resolution, and everything
recurrent lives on a coarse latent grid that is ``latent_downsample`` times coarser still; the
target enters the encoder and the canvas leaves the decoder by space-to-depth (pixel-unshuffle)
and depth-to-space (pixel-shuffle), so there is no transposed convolution.  Broadcast
conditioning is a 1x1 convolution, computed as a linear map added to every grid position.

Likelihood: a Gaussian with fixed scale on [0, 1] pixels around ``sigmoid(canvas)``.  Its
negative log-likelihood is affine in the squared error, so the reconstruction error is the
mean squared error per pixel and colour value (``err``), which GECO constrains to ``kappa``;
the scale itself never appears, GECO's multiplier plays its role (``lambda = 1 / (2 sigma^2)``).

GECO (Rezende & Viola 2018, Algorithm 1, the multiplicative form): ``C = err - kappa``; a moving
average ``C_ma`` of it; the loss ``KL + lambda * C_hat`` with ``C_hat`` valued ``C_ma`` but carrying
the current batch's gradient; then ``lambda <- lambda * exp(step_size * C_ma)``, kept in log space
and clipped.  KL and ``C`` are both per pixel and colour value here (the KL summed over DRAW
steps and latents, divided by the number of modelled values), so ``kappa`` is the paper's
per-pixel 0.0015; the loss starts near one and grows with lambda (to about 100 in a pilot
on rendered frames, where lambda rose to ~1e4 while ``err`` fell to ``kappa``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn


@dataclass(frozen=True)
class SimCoreConfig:
    """ConvDRAW and GECO; defaults are the paper's settings (96x72 frames, 8 DRAW steps, kappa 0.0015)."""

    state_dim: int = 256
    """Size of the conditioning vector ``s_t^k`` (the simulation LSTM's units)."""
    frame_height: int = 72
    """Height of the agent's frames, pixels."""
    frame_width: int = 96
    """Width of the agent's frames, pixels."""
    target_downsample: int = 1
    """Average-pooling factor from frames to the modelled resolution."""
    latent_downsample: int = 4
    """Factor from the modelled resolution to the latent grid (space-to-depth in, depth-to-space out)."""
    draw_steps: int = 8
    """ConvDRAW steps (paper's table: 8)."""
    hidden_channels: int = 64
    """Channels of the encoder's and decoder's conv-LSTM states."""
    latent_channels: int = 4
    """Latent channels per grid position and DRAW step."""
    kernel_size: int = 3
    """Kernel of every convolution on the latent grid (odd)."""
    kappa: float = 0.0015
    """GECO's reconstruction target: mean squared error per pixel and colour value (paper's table)."""
    geco_decay: float = 0.99
    """Decay of GECO's moving average of the constraint."""
    geco_step_size: float = 1.0
    """Change of log(lambda) per update per unit of ``C_ma``.  From an initial ``err`` near 0.08 lambda grows
    about 8% per update; since ``C >= -kappa`` it falls by at most 0.15% per update once the constraint
    holds.  A pilot with 5.0 hit ``lambda_max`` in 40 updates: the moving average lags a falling error."""
    lambda_init: float = 1.0
    """GECO's initial multiplier."""
    lambda_min: float = 1e-3
    """Smallest multiplier."""
    lambda_max: float = 1e6
    """Largest multiplier."""
    spatial_condition: bool = False
    """Not in the paper: also condition every latent-grid cell on the state through a map of its own (one linear
    map from ``s_t^k`` to ``(8C + 2Z) x h x w``, added to the broadcast conditioning), so that the prior's first
    DRAW step can say *where* something is; the broadcast map alone gives every interior cell the same
    conditioning (issue 31, point 4).  False: the paper's broadcast conditioning alone."""
    chroma_weight: float = 0.0
    """Not in the paper: the squared error on target pixels whose chroma ``max(r, g, b) - min(r, g, b)`` is at least
    :data:`CHROMA_THRESHOLD` counts ``1 + chroma_weight`` times a grey pixel's (:func:`chroma_weights`, from the
    frame's pixels alone).  In the grey rooms objects are ~4% of the modelled values and the unweighted error
    ignores them (issue 31, point 3); the threshold finds 71% of their pixels with no false positive on 200
    held-out rooms (white objects and shaded faces are missed).  0: the paper's likelihood."""
    oracle_condition: bool = False
    """A diagnostic, privileged, never for an agent: also condition the ConvDRAW (prior, posterior, decoder) on the
    *target* frame's object map (its pixels where they show an object and the object mask, from the segmentation
    render; :func:`object_map`) through a convolution added to the conditioning.  What a perfect memory of the
    objects could give the prior: the KL and object error it saves bound what the state can gain."""

    def __post_init__(self) -> None:
        for name in (
            "state_dim",
            "target_downsample",
            "latent_downsample",
            "draw_steps",
            "hidden_channels",
            "latent_channels",
            "kernel_size",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"SimCoreConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd, got {self.kernel_size}")
        factor = self.target_downsample * self.latent_downsample
        if self.frame_height % factor or self.frame_width % factor:
            raise ValueError(
                f"frames of {self.frame_width}x{self.frame_height} are not divisible by target_downsample x "
                f"latent_downsample = {factor}"
            )
        if not (self.chroma_weight >= 0 and math.isfinite(self.chroma_weight)):
            raise ValueError(f"chroma_weight must be a finite number >= 0, got {self.chroma_weight}")
        if not 0 < self.lambda_min <= self.lambda_init <= self.lambda_max:
            raise ValueError("need 0 < lambda_min <= lambda_init <= lambda_max")

    # Derived sizes are properties, not fields, so that ``SimCoreConfig(**asdict(cfg))`` round-trips.
    @property
    def target_height(self) -> int:
        """Modelled height, pixels."""
        return self.frame_height // self.target_downsample

    @property
    def target_width(self) -> int:
        """Modelled width, pixels."""
        return self.frame_width // self.target_downsample

    @property
    def latent_height(self) -> int:
        """Latent grid height."""
        return self.target_height // self.latent_downsample

    @property
    def latent_width(self) -> int:
        """Latent grid width."""
        return self.target_width // self.latent_downsample

    @property
    def target_values(self) -> int:
        """Modelled values per frame: colour channels times modelled pixels."""
        return 3 * self.target_height * self.target_width


class DrawOutput(NamedTuple):
    """One ConvDRAW pass over N predictions."""

    mean: Tensor
    """Predicted frame (the likelihood's mean), ``[N, 3, target_height, target_width]`` in [0, 1]."""
    kl: Tensor
    """KL(posterior || prior) summed over DRAW steps and latents, nats, ``[N]``."""
    err: Tensor
    """Squared error per pixel and colour value, ``[N]``."""


def gaussian_kl(mu_q: Tensor, std_q: Tensor, mu_p: Tensor, std_p: Tensor) -> Tensor:
    """Elementwise KL(N(mu_q, std_q^2) || N(mu_p, std_p^2))."""
    return torch.log(std_p / std_q) + (std_q**2 + (mu_q - mu_p) ** 2) / (2 * std_p**2) - 0.5


def _lstm_update(gates: Tensor, cell: Tensor) -> tuple[Tensor, Tensor]:
    """Conv-LSTM step from pre-activations ``[N, 4C, h, w]``: returns ``(hidden, cell)``."""
    i, f, o, g = gates.chunk(4, dim=1)
    cell = torch.sigmoid(f) * cell + torch.sigmoid(i) * torch.tanh(g)
    return torch.sigmoid(o) * torch.tanh(cell), cell


def _gaussian(params: Tensor) -> tuple[Tensor, Tensor]:
    """Mean and a positive scale from ``[N, 2Z, h, w]``."""
    mu, raw = params.chunk(2, dim=1)
    return mu, F.softplus(raw) + 1e-4


class ConvDraw(nn.Module):
    """Conditional ConvDRAW on a coarse latent grid."""

    def __init__(self, cfg: SimCoreConfig) -> None:
        super().__init__()
        self.cfg = cfg
        ch, z, k, s = cfg.hidden_channels, cfg.latent_channels, cfg.kernel_size, cfg.latent_downsample
        pixels = 3 * s * s  # colour values per grid position after space-to-depth
        self.target_in = nn.Conv2d(pixels, 4 * ch, k, padding=k // 2)
        self.encoder = nn.Conv2d(2 * ch, 4 * ch, k, padding=k // 2, bias=False)
        self.decoder = nn.Conv2d(ch + z, 4 * ch, k, padding=k // 2)
        self.posterior = nn.Conv2d(ch, 2 * z, k, padding=k // 2)
        self.prior = nn.Conv2d(ch, 2 * z, k, padding=k // 2)
        self.write = nn.Conv2d(ch, pixels, k, padding=k // 2)
        # Conditioning of the encoder, decoder and prior at every position (a 1x1 conv of broadcast s).
        self.condition = nn.Linear(cfg.state_dim, 8 * ch + 2 * z)
        # Created after the others, so that without it the initial weights are those of the broadcast-only model.
        cells = cfg.latent_height * cfg.latent_width
        self.spatial = nn.Linear(cfg.state_dim, (8 * ch + 2 * z) * cells) if cfg.spatial_condition else None
        self.oracle = nn.Conv2d(4 * s * s, 8 * ch + 2 * z, k, padding=k // 2) if cfg.oracle_condition else None

    def _split_condition(self, states: Tensor, oracle: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
        c = self.cfg
        ch = c.hidden_channels
        cond = self.condition(states)[:, :, None, None]  # [N, 8C + 2Z, 1, 1]
        if self.spatial is not None:  # [N, 8C + 2Z, h, w]: a conditioning per grid cell
            cond = cond + self.spatial(states).view(len(states), -1, c.latent_height, c.latent_width)
        if self.oracle is not None:
            if oracle is None:
                raise ValueError("oracle_condition needs the target frames' object maps")
            cond = cond + self.oracle(F.pixel_unshuffle(oracle, c.latent_downsample))
        return cond[:, : 4 * ch], cond[:, 4 * ch : 8 * ch], cond[:, 8 * ch :]

    def _zeros(self, states: Tensor) -> Tensor:
        c = self.cfg
        return states.new_zeros(states.shape[0], c.hidden_channels, c.latent_height, c.latent_width)

    def forward(self, states: Tensor, targets: Tensor, oracle: Tensor | None = None) -> DrawOutput:
        """Posterior pass: conditions ``[N, state_dim]``, targets ``[N, 3, target_height, target_width]`` (and with
        ``oracle_condition`` their :func:`object_map` ``[N, 4, target_height, target_width]``)."""
        s = self.cfg.latent_downsample
        enc_cond, dec_cond, prior_cond = self._split_condition(states, oracle)
        target_gates = self.target_in(F.pixel_unshuffle(targets, s)) + enc_cond  # [N, 4C, h, w], fixed over steps
        h_enc, c_enc, h_dec, c_dec = (self._zeros(states) for _ in range(4))
        canvas = 0.0
        kl = states.new_zeros(states.shape[0])
        for _ in range(self.cfg.draw_steps):
            mu_p, std_p = _gaussian(self.prior(h_dec) + prior_cond)  # [N, Z, h, w] each
            h_enc, c_enc = _lstm_update(self.encoder(torch.cat([h_enc, h_dec], 1)) + target_gates, c_enc)
            mu_q, std_q = _gaussian(self.posterior(h_enc))
            latent = mu_q + std_q * torch.randn_like(mu_q)
            kl = kl + gaussian_kl(mu_q, std_q, mu_p, std_p).sum((1, 2, 3))
            h_dec, c_dec = _lstm_update(self.decoder(torch.cat([h_dec, latent], 1)) + dec_cond, c_dec)
            canvas = canvas + self.write(h_dec)  # [N, 3 s^2, h, w]
        mean = torch.sigmoid(F.pixel_shuffle(canvas, s))  # [N, 3, H', W']
        err = (mean - targets).pow(2).mean((1, 2, 3))
        return DrawOutput(mean=mean, kl=kl, err=err)

    @torch.no_grad()
    def sample(self, states: Tensor, oracle: Tensor | None = None) -> Tensor:
        """Frames ``[N, 3, target_height, target_width]`` (likelihood means) drawn from the prior given ``states``
        (and with ``oracle_condition`` the targets' :func:`object_map`)."""
        _, dec_cond, prior_cond = self._split_condition(states, oracle)
        h_dec, c_dec = self._zeros(states), self._zeros(states)
        canvas = 0.0
        for _ in range(self.cfg.draw_steps):
            mu_p, std_p = _gaussian(self.prior(h_dec) + prior_cond)
            latent = mu_p + std_p * torch.randn_like(mu_p)
            h_dec, c_dec = _lstm_update(self.decoder(torch.cat([h_dec, latent], 1)) + dec_cond, c_dec)
            canvas = canvas + self.write(h_dec)
        return torch.sigmoid(F.pixel_shuffle(canvas, self.cfg.latent_downsample))


CHROMA_THRESHOLD = 0.15
"""Chroma from which :func:`chroma_weights` counts a pixel as coloured (the grey room's median is 0.035, 98% of
its pixels lie under 0.06; a coloured object's ~0.4)."""


def chroma_weights(frames: Tensor, chroma_weight: float) -> Tensor:
    """``1 + chroma_weight`` on the pixels of ``frames`` ``[N, 3, H, W]`` (in [0, 1]) whose chroma is at least
    :data:`CHROMA_THRESHOLD`, 1 elsewhere: ``[N, H, W]``.  From the pixels alone: no privileged input."""
    chroma = frames.max(1).values - frames.min(1).values
    return 1.0 + chroma_weight * (chroma >= CHROMA_THRESHOLD).to(frames.dtype)


def downsample_frames(frames: Tensor, factor: int) -> Tensor:
    """Average-pool frames ``[..., 3, H, W]`` (floats in [0, 1]) by ``factor`` -> ``[..., 3, H / f, W / f]``."""
    if factor == 1:
        return frames
    lead = frames.shape[:-3]
    pooled = F.avg_pool2d(frames.reshape(-1, *frames.shape[-3:]), factor)
    return pooled.view(*lead, *pooled.shape[-3:])


def object_map(targets: Tensor, mask: Tensor) -> Tensor:
    """The oracle's conditioning: ``targets`` ``[N, 3, h, w]`` where they show an object, and the object share of
    each modelled pixel ``mask`` ``[N, 1, h, w]`` in [0, 1] -> ``[N, 4, h, w]``."""
    return torch.cat([targets * mask, mask], 1)


class GecoState(NamedTuple):
    """GECO's running statistics (0-d tensors, no gradient)."""

    constraint_ma: Tensor
    """Moving average of ``C = err - kappa``."""
    log_multiplier: Tensor
    """log(lambda)."""
    updates: Tensor
    """Updates so far (the moving average starts at the first constraint)."""


def initial_geco_state(lambda_init: float = 1.0) -> GecoState:
    """GECO before its first update."""
    return GecoState(torch.tensor(0.0), torch.tensor(math.log(lambda_init)), torch.tensor(0))


def geco_loss(
    kl: Tensor,
    err: Tensor,
    state: GecoState,
    kappa: float = 0.0015,
    decay: float = 0.99,
    step_size: float = 1.0,
    lambda_min: float = 1e-3,
    lambda_max: float = 1e6,
) -> tuple[Tensor, Tensor, GecoState]:
    """GECO's Lagrangian ``KL + lambda * C_hat`` for a batch's mean ``kl`` and ``err`` (0-d, same units).

    Returns ``(loss, lambda, new_state)``: ``lambda`` is the multiplier the loss used (then updated
    from the new moving average), ``C_hat`` has the moving average's value and the current batch's
    gradient.
    """
    constraint = err - kappa
    current = constraint.detach()
    moving = torch.where(state.updates > 0, decay * state.constraint_ma + (1 - decay) * current, current)
    constraint_hat = constraint + (moving - current)
    multiplier = state.log_multiplier.exp()
    loss = kl + multiplier * constraint_hat
    log_multiplier = (state.log_multiplier + step_size * moving).clamp(math.log(lambda_min), math.log(lambda_max))
    return loss, multiplier, GecoState(moving, log_multiplier, state.updates + 1)


class SimCoreLoss(NamedTuple):
    """SimCore's loss and what to log, over the valid predictions of a batch."""

    loss: Tensor
    """GECO's Lagrangian, per modelled value (0-d)."""
    kl: Tensor
    """Mean KL per prediction, nats (0-d)."""
    err: Tensor
    """Mean squared error per pixel and colour value (0-d)."""
    multiplier: Tensor
    """GECO's lambda used in the loss (0-d)."""
    constraint_ma: Tensor
    """GECO's moving average of ``err - kappa`` after this batch (0-d)."""


class SimCore(nn.Module):
    """The SimCore head: ConvDRAW on the simulated states' target frames, trained with GECO.

    GECO's statistics are buffers, so they are saved and restored with the weights; they
    change only in training mode.
    """

    def __init__(self, cfg: SimCoreConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or SimCoreConfig()
        self.draw = ConvDraw(self.cfg)
        init = initial_geco_state(self.cfg.lambda_init)
        self.register_buffer("geco_constraint_ma", init.constraint_ma)
        self.register_buffer("geco_log_multiplier", init.log_multiplier)
        self.register_buffer("geco_updates", init.updates)

    def forward(
        self,
        states: Tensor,
        frames: Tensor,
        valid: Tensor | None = None,
        object_mask: Tensor | None = None,
        pixel_weight: Tensor | None = None,
    ) -> SimCoreLoss:
        """States ``[..., state_dim]`` (e.g. ``[M, B, H]``), their target frames ``[..., 3, frame_height,
        frame_width]`` in [0, 1], an optional validity mask ``[...]``, and with ``oracle_condition`` the targets'
        object masks ``[..., frame_height, frame_width]`` (bool).

        ``pixel_weight`` ``[..., frame_height, frame_width]`` (>= 0, not in the paper; an offline diagnostic): the
        squared error is weighted per pixel (average-pooled to the modelled resolution) and divided by the batch's
        mean weight over valid predictions, so that ``err`` keeps the scale GECO's ``kappa`` is set in while the
        weighted pixels count for more of it.  All ones: the paper's unweighted error.  With ``chroma_weight`` the
        frames' :func:`chroma_weights` (at full resolution) are added to it (or are it, when none is given)."""
        c = self.cfg
        full = frames.reshape(-1, 3, c.frame_height, c.frame_width)
        if c.chroma_weight:
            coloured = chroma_weights(full, c.chroma_weight) - 1.0
            pixel_weight = coloured + (1.0 if pixel_weight is None else pixel_weight.reshape(coloured.shape))
        targets = downsample_frames(full, c.target_downsample)
        oracle = None
        if c.oracle_condition:
            if object_mask is None:
                raise ValueError("oracle_condition needs the target frames' object masks")
            mask = object_mask.reshape(-1, 1, c.frame_height, c.frame_width).to(targets.dtype)
            oracle = object_map(targets, downsample_frames(mask, c.target_downsample))
        out = self.draw(states.reshape(-1, c.state_dim), targets, oracle)
        weight = torch.ones_like(out.kl) if valid is None else valid.reshape(-1).to(out.kl.dtype)
        count = weight.sum().clamp(min=1.0)
        kl = (out.kl * weight).sum() / count
        if pixel_weight is None:
            err = (out.err * weight).sum() / count
        else:
            w = pixel_weight.reshape(-1, 1, c.frame_height, c.frame_width).to(targets.dtype)
            w = downsample_frames(w, c.target_downsample)  # [N, 1, h, w]
            weighted = ((out.mean - targets).pow(2) * w).mean((1, 2, 3))
            mean_weight = ((w.mean((1, 2, 3)) * weight).sum() / count).detach().clamp(min=1e-8)
            err = (weighted * weight).sum() / count / mean_weight
        state = GecoState(self.geco_constraint_ma, self.geco_log_multiplier, self.geco_updates)
        loss, multiplier, new = geco_loss(
            kl / c.target_values, err, state, c.kappa, c.geco_decay, c.geco_step_size, c.lambda_min, c.lambda_max
        )
        if self.training:
            # A batch without a valid prediction leaves GECO's statistics as they were.
            any_valid = weight.sum() > 0
            self.geco_constraint_ma.copy_(torch.where(any_valid, new.constraint_ma, state.constraint_ma))
            self.geco_log_multiplier.copy_(torch.where(any_valid, new.log_multiplier, state.log_multiplier))
            self.geco_updates.copy_(torch.where(any_valid, new.updates, state.updates))
        return SimCoreLoss(loss, kl.detach(), err.detach(), multiplier, new.constraint_ma)

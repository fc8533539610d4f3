"""The VAE over voxel label grids (the reference architecture, parameterised by grid and width).

Encoder: one-hot labels (B, K+2, G, G, G) -> stem conv -> ``levels`` x [residual blocks, stride-2
conv to the next level's channels (``VAEConfig.widths``: width doubling per level, or the
explicit ``channels``; ``top_blocks`` residual blocks at full resolution, 0 for a strided early
layer)] -> 1x1 conv to ``pool_channels`` -> global max-pool -> MLP -> mean
and log-variance (B, d).
Decoder: z (B, d) -> linear to (B, C, b, b, b), b = G / 2**levels -> ``levels`` x [residual
blocks, stride-2 transposed conv halving the channels] -> residual block -> 1x1 conv to K+2
logits (B, K+2, G, G, G), plus a per-class ``logit_bias`` (K+2,) (zero unless calibrated:
``eco.genome.calibrate``). A design is the per-voxel argmax.
A coarse model (``VAEConfig.resample`` r > 1) runs the same network on G / r voxels a side: the
encoder reads the design mode-pooled over r³ blocks, the decoder's logits are trilinearly
upsampled by r before the bias.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from eco.genome.config import VAEConfig


def _norm(channels: int, groups: int) -> nn.GroupNorm:
    g = min(groups, channels)
    while channels % g:
        g -= 1
    return nn.GroupNorm(g, channels)


def mode_pool(labels: torch.Tensor, factor: int, label_count: int) -> torch.Tensor:
    """(B, G, G, G) labels -> (B, G/f, G/f, G/f): each f³ block's most frequent label, a tie going
    to the lower label (f = ``factor``; the labels themselves when f is 1)."""
    if factor == 1:
        return labels
    one_hot = F.one_hot(labels.long(), label_count).permute(0, 4, 1, 2, 3).float()
    counts = F.avg_pool3d(one_hot, factor)  # (B, K+2, G/f, G/f, G/f), fractions of f³
    return counts.argmax(dim=1)  # argmax returns the first maximum: the lower label wins a tie


class ResBlock3d(nn.Module):
    """x + conv(act(norm(conv(act(norm(x)))))), 3x3x3 convolutions, channels kept."""

    def __init__(self, channels: int, groups: int):
        super().__init__()
        self.norm1 = _norm(channels, groups)
        self.conv1 = nn.Conv3d(channels, channels, 3, padding=1)
        self.norm2 = _norm(channels, groups)
        self.conv2 = nn.Conv3d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv1(F.silu(self.norm1(x)))
        return x + self.conv2(F.silu(self.norm2(h)))


class VAE(nn.Module):
    """Variational autoencoder between latent genotypes z (d,) and label grids (G, G, G).

    ``encode`` / ``decode`` take and return numpy or torch; ``forward`` is the training path on
    one-hot tensors.
    """

    def __init__(self, config: VAEConfig):
        super().__init__()
        self.config = config
        k, g = config.label_count, config.groups
        widths = config.widths
        c = widths[0]
        per_level = [config.full_res_blocks] + [config.blocks] * config.levels  # residual blocks at each level
        self.stem = nn.Conv3d(k + (3 if config.coordinates else 0), c, 3, padding=1)
        axis = torch.linspace(-1.0, 1.0, config.network_grid)
        coords = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"))[None]  # (1, 3, G, G, G)
        self.register_buffer("coords", coords, persistent=False)
        down = []
        for level in range(config.levels):
            down += [ResBlock3d(widths[level], g) for _ in range(per_level[level])]
            down += [_norm(widths[level], g), nn.SiLU(), nn.Conv3d(widths[level], widths[level + 1], 4, stride=2, padding=1)]
        down += [ResBlock3d(widths[-1], g) for _ in range(config.blocks)]
        down += [_norm(widths[-1], g), nn.SiLU()]
        self.down = nn.Sequential(*down)
        top = widths[-1]
        pooled = config.pool_channels or top
        self.pool_proj = nn.Conv3d(top, pooled, 1) if config.pool_channels else nn.Identity()
        self.head = nn.Sequential(nn.Linear(pooled, 2 * pooled), nn.SiLU(), nn.Linear(2 * pooled, 2 * config.latent_size))
        b = config.bottleneck
        self.expand = nn.Linear(config.latent_size, top * b**3)
        up = []
        for level in reversed(range(config.levels)):
            up += [ResBlock3d(widths[level + 1], g) for _ in range(config.blocks)]
            up += [
                _norm(widths[level + 1], g),
                nn.SiLU(),
                nn.ConvTranspose3d(widths[level + 1], widths[level], 4, stride=2, padding=1),
            ]
        up += [ResBlock3d(widths[0], g) for _ in range(per_level[0])]
        up += [_norm(widths[0], g), nn.SiLU(), nn.Conv3d(widths[0], k, 1)]
        self.up = nn.Sequential(*up)
        # per-dimension mean and std of encoded synthetic designs (posterior means), measured after
        # training and saved with the weights: CMA-ES samples z = latent_mean + latent_std * x
        self.register_buffer("latent_mean", torch.zeros(config.latent_size))
        self.register_buffer("latent_std", torch.ones(config.latent_size))
        # orthonormal (d, d) change of basis between the network's own latent coordinates u (what
        # its heads produce and its decoder reads) and the genome coordinates z of encode/decode:
        # z = u @ latent_basis. The prior N(0, I) is rotation invariant, so this changes no
        # likelihood; measured as the principal axes of the encoded designs it makes their
        # per-dimension (diagonal) Gaussian, which CMA-ES starts from, their full-covariance one.
        self.register_buffer("latent_basis", torch.eye(config.latent_size))
        # added to every voxel's logits (K+2,): a calibrated decision threshold between the
        # classes (``eco.genome.calibrate``), zero as trained
        self.register_buffer("logit_bias", torch.zeros(k))

    # ------------------------------------------------------------------ training path (torch)
    def one_hot(self, labels: torch.Tensor) -> torch.Tensor:
        """(B, G, G, G) integer labels -> (B, K+2, G, G, G) float one-hot."""
        return F.one_hot(labels.long(), self.config.label_count).permute(0, 4, 1, 2, 3).float()

    def pooled(self, labels: torch.Tensor) -> torch.Tensor:
        """(B, G, G, G) labels -> the network's grid (B, G/r, G/r, G/r) (``mode_pool``, r = ``resample``)."""
        return mode_pool(labels, self.config.resample, self.config.label_count)

    def encode_tensor(self, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, G, G, G) labels on the model's device -> mean, log-variance, each (B, d)."""
        x = self.one_hot(self.pooled(labels))
        if self.config.coordinates:
            x = torch.cat([x, self.coords.expand(x.shape[0], -1, -1, -1, -1)], dim=1)
        h = self.pool_proj(self.down(self.stem(x)))
        h = torch.amax(h, dim=(2, 3, 4))  # global max-pool, as in the reference
        mean, logvar = self.head(h).chunk(2, dim=1)
        return mean, logvar.clamp(-30.0, 20.0)

    def decode_logits(self, z: torch.Tensor) -> torch.Tensor:
        """(B, d) latents -> (B, K+2, G, G, G) logits."""
        b = self.config.bottleneck
        top = self.expand.out_features // b**3
        logits = self.up(self.expand(z).view(z.shape[0], top, b, b, b))
        if self.config.resample > 1:
            # trilinear rather than nearest: a class boundary between two network voxels lands
            # between their design voxels where the logits cross (docs/benchmarks.md: +0.011
            # occupied IoU at 64^3 over nearest)
            logits = F.interpolate(logits, scale_factor=self.config.resample, mode="trilinear", align_corners=False)
        return logits + self.logit_bias.to(logits.dtype).view(1, -1, 1, 1, 1)

    def forward(
        self, labels: torch.Tensor, sample: bool = True, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Logits (B, K+2, G, G, G), mean and log-variance (B, d); z = mean + exp(logvar/2)·eps when sampling.

        ``generator`` draws eps (the trainer reseeds it every step so that a resumed run is identical).
        """
        mean, logvar = self.encode_tensor(labels)
        z = self.sample_latent(mean, logvar, generator) if sample else mean
        return self.decode_logits(z), mean, logvar

    @staticmethod
    def sample_latent(mean: torch.Tensor, logvar: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """z = mean + exp(logvar / 2) * eps (B, d), eps ~ N(0, I) drawn from ``generator``."""
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return mean + torch.exp(0.5 * logvar) * eps

    # ------------------------------------------------------------------ genome API (numpy in/out)
    @property
    def device(self) -> torch.device:
        return self.stem.weight.device

    @torch.no_grad()
    def set_latent_stats(self, mean: np.ndarray, std: np.ndarray, basis: np.ndarray) -> None:
        """Store genome coordinates: per-dimension ``mean``, ``std`` (d,) and the orthonormal
        ``basis`` (d, d) they were measured in (``eco.genome.metrics.latent_stats``)."""
        d = self.config.latent_size
        mean, std, basis = (np.asarray(a, np.float32) for a in (mean, std, basis))
        if mean.shape != (d,) or std.shape != (d,) or basis.shape != (d, d):
            raise ValueError(f"latent stats must be mean ({d},), std ({d},), basis ({d}, {d}); got {mean.shape}, {std.shape}, {basis.shape}")
        if not np.allclose(basis.T.astype(np.float64) @ basis, np.eye(d), atol=1e-4):
            raise ValueError("the latent basis must be orthonormal (basis.T @ basis = I)")
        for buffer, value in ((self.latent_mean, mean), (self.latent_std, std), (self.latent_basis, basis)):
            buffer.copy_(torch.from_numpy(value))

    def latent_prior(self) -> tuple[np.ndarray, np.ndarray]:
        """The genome prior CMA-ES starts from: per-dimension ``latent_mean`` and ``latent_std``
        (d,) each, float64 host arrays (copied from the buffers on whatever device the model is)."""
        return (self.latent_mean.detach().cpu().numpy().astype(np.float64),
                self.latent_std.detach().cpu().numpy().astype(np.float64))

    @property
    def identity_basis(self) -> bool:
        """True when genome and network latent coordinates coincide (``latent_basis`` is I)."""
        return bool(torch.equal(self.latent_basis, torch.eye(self.config.latent_size, device=self.latent_basis.device)))

    def _check_labels(self, labels) -> torch.Tensor:
        t = torch.as_tensor(np.asarray(labels) if not isinstance(labels, torch.Tensor) else labels)
        g = self.config.grid
        if t.ndim == 3:
            t = t[None]
        if t.ndim != 4 or tuple(t.shape[1:]) != (g, g, g):
            raise ValueError(f"labels must have shape (B, {g}, {g}, {g}) or ({g}, {g}, {g}) for this VAE (grid {g}), got {tuple(t.shape)}")
        if t.dtype.is_floating_point or t.dtype == torch.bool:
            raise ValueError(f"labels must be integers 0..{self.config.label_count - 1}, got dtype {t.dtype}")
        if t.numel() and (int(t.min()) < 0 or int(t.max()) >= self.config.label_count):
            raise ValueError(f"labels must lie in 0..{self.config.label_count - 1}, found {int(t.min())}..{int(t.max())}")
        return t

    @torch.no_grad()
    def encode(self, labels, batch_size: int = 64, raw: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Label grids (B, G, G, G) or (G, G, G) -> (mean, logvar), float32 numpy, shape (B, d).

        Genome coordinates: mean @ latent_basis, and the log of the exact per-dimension posterior
        variances in that basis, exp(logvar) @ latent_basis**2 (the posterior is diagonal in the
        network's coordinates). ``raw``: the network's own coordinates instead.
        """
        mean, logvar = self._encode_raw(labels, batch_size)
        if raw or not len(mean) or self.identity_basis:
            return mean, logvar
        basis = self.latent_basis.double().cpu().numpy()
        var = np.exp(logvar.astype(np.float64)) @ basis**2
        return (mean.astype(np.float64) @ basis).astype(np.float32), np.log(var).astype(np.float32)

    def _encode_raw(self, labels, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        t = self._check_labels(labels)
        was_training = self.training
        self.eval()
        means, logvars = [], []
        for start in range(0, t.shape[0], batch_size):
            m, lv = self.encode_tensor(t[start : start + batch_size].to(self.device))
            means.append(m.float().cpu())
            logvars.append(lv.float().cpu())
        self.train(was_training)
        d = self.config.latent_size
        if not means:
            return np.zeros((0, d), np.float32), np.zeros((0, d), np.float32)
        return torch.cat(means).numpy(), torch.cat(logvars).numpy()

    @torch.no_grad()
    def network_latents(self, z) -> torch.Tensor:
        """Latents (B, d) or (d,) in genome coordinates -> the network's (B, d) float32 on the model's
        device, what ``decode_logits`` takes."""
        t = torch.as_tensor(np.asarray(z, dtype=np.float32) if not isinstance(z, torch.Tensor) else z).float()
        if t.ndim == 1:
            t = t[None]
        if t.ndim != 2 or t.shape[1] != self.config.latent_size:
            raise ValueError(f"z must have shape (B, {self.config.latent_size}) or ({self.config.latent_size},), got {tuple(t.shape)}")
        t = t.to(self.device)
        if not self.identity_basis:  # genome coordinates -> the network's (the basis is orthonormal)
            t = t @ self.latent_basis.T
        return t

    @torch.no_grad()
    def decode(self, z, batch_size: int = 64) -> np.ndarray:
        """Latents (B, d) or (d,) in genome coordinates -> label grids (B, G, G, G), uint8 (argmax of
        the logits)."""
        t = self.network_latents(z)
        was_training = self.training
        self.eval()
        out = []
        for start in range(0, t.shape[0], batch_size):
            logits = self.decode_logits(t[start : start + batch_size])
            out.append(logits.argmax(dim=1).to(torch.uint8).cpu())
        self.train(was_training)
        g = self.config.grid
        return torch.cat(out).numpy() if out else np.zeros((0, g, g, g), np.uint8)


def training_forward(vae: VAE, compile: bool = False):
    """The sampling training path of ``vae``, ``forward(labels, generator) -> (logits, mean, logvar)``.

    With ``compile`` the encoder and the decoder each run ``torch.compile``d (compiled on the first
    call, again for a new batch shape) and the eps draw between them stays eager: it takes the
    trainer's seeded ``torch.Generator``, which a compiled graph would break at. The weights stay
    ``vae``'s own, so checkpoints and exports are unchanged. Measured on an H100 (docs/benchmarks.md,
    "Training throughput"): 1.28x the eager model step at 32^3 and 64^3.
    """
    if not compile:
        return vae
    encode, decode = torch.compile(vae.encode_tensor), torch.compile(vae.decode_logits)

    def forward(labels: torch.Tensor, generator: torch.Generator | None = None):
        mean, logvar = encode(labels)
        return decode(vae.sample_latent(mean, logvar, generator)), mean, logvar

    return forward

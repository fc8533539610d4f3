"""The reference VAE loss: CE + inverse-class-frequency weighted CE + beta * KL (mean over dims)."""

from __future__ import annotations

import torch
from torch.nn import functional as F


def class_weights(labels: torch.Tensor, label_count: int, floor: float = 1e-4) -> torch.Tensor:
    """Inverse class frequencies of a batch (K+2,), normalised so that sum(freq * w) = 1.

    Frequencies are clamped below at ``floor`` so that a class absent from the batch gets a finite
    weight (it has no target voxel, so the weight only matters through the normalisation).
    """
    freq = torch.bincount(labels.reshape(-1).long(), minlength=label_count).float() / labels.numel()
    w = 1.0 / freq.clamp_min(floor)
    return w / (freq * w).sum()


def kl_per_dim(mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, exp(logvar)) || N(0, 1)) averaged over latent dims and the batch [nats per dim]."""
    return 0.5 * (mean.pow(2) + logvar.exp() - 1.0 - logvar).mean()


def vae_loss(
    logits: torch.Tensor,
    labels: torch.Tensor,
    mean: torch.Tensor,
    logvar: torch.Tensor,
    beta: float,
    floor: float = 1e-4,
    weighted: float = 1.0,
) -> dict[str, torch.Tensor]:
    """Loss terms of one batch: ``loss`` = ce + weighted * wce + beta * kl (reference: weighted = 1).

    ``logits`` (B, K+2, G, G, G), ``labels`` (B, G, G, G) integer, ``mean``/``logvar`` (B, d).
    ``ce`` is the plain per-voxel cross-entropy [nats/voxel]; ``wce`` the same weighted by the
    batch's inverse class frequencies (normalised by the target weights, torch's convention).
    """
    target = labels.long()
    ce = F.cross_entropy(logits, target)
    wce = F.cross_entropy(logits, target, weight=class_weights(target, logits.shape[1], floor))
    kl = kl_per_dim(mean, logvar)
    return {"loss": ce + weighted * wce + beta * kl, "ce": ce, "wce": wce, "kl": kl}

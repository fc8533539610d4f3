"""PPO loss terms and diagnostics as plain functions of tensors (so they can be checked by hand)."""

from __future__ import annotations

import torch


def clipped_surrogate_loss(log_prob: torch.Tensor, old_log_prob: torch.Tensor, advantages: torch.Tensor, clip_ratio: float) -> torch.Tensor:
    """-mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A)), rho = exp(log_prob - old_log_prob); inputs (N,)."""
    ratio = torch.exp(log_prob - old_log_prob)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip_ratio, 1.0 + clip_ratio) * advantages
    return -torch.minimum(unclipped, clipped).mean()


def approx_kl(log_prob: torch.Tensor, old_log_prob: torch.Tensor) -> torch.Tensor:
    """KL(pi_old || pi) estimate mean((rho - 1) - log rho) (Schulman's k3; >= 0, unbiased)."""
    log_ratio = log_prob - old_log_prob
    return (torch.exp(log_ratio) - 1.0 - log_ratio).mean()


def clip_fraction(log_prob: torch.Tensor, old_log_prob: torch.Tensor, clip_ratio: float) -> torch.Tensor:
    """Fraction of samples whose ratio lies outside [1 - eps, 1 + eps]."""
    return ((torch.exp(log_prob - old_log_prob) - 1.0).abs() > clip_ratio).float().mean()


def explained_variance(predicted: torch.Tensor, target: torch.Tensor) -> float:
    """1 - Var(target - predicted) / Var(target); nan when the target is constant."""
    variance = target.var(unbiased=False)
    if variance == 0:
        return float("nan")
    return float(1.0 - (target - predicted).var(unbiased=False) / variance)


def normalize(values: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """(x - mean) / (std + eps); a single value is returned centred (0)."""
    if values.numel() < 2:
        return values - values.mean()
    return (values - values.mean()) / (values.std(unbiased=False) + eps)

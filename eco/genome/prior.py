"""The predesigned latent prior (paper Eq. 8): a demo encoded as the mean and std of its revoxelisations."""

from __future__ import annotations

import numpy as np

from eco.genome.model import VAE
from eco.morph import revoxelize


def demo_prior(vae: VAE, labels: np.ndarray, count: int = 128, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Encode ``count`` revoxelisations of the demo ``labels`` (G, G, G) and return (mu^P, sigma^P).

    Revoxelisation ``i`` re-indexes the demo's bone ids with a random permutation (seed (seed, i)),
    as in the paper's figure "Converting a predefined design into a latent prior"; every copy is
    permuted, so the prior does not favour the demo's own numbering.
    Returns the per-dimension mean and std (d,) of the posterior means, float32; CMA-ES starts
    from N(mu^P, diag(sigma^P)^2) instead of N(0, Sigma).
    """
    labels = np.asarray(labels)
    g = vae.config.grid
    if labels.shape != (g, g, g):
        raise ValueError(f"the demo must be a ({g}, {g}, {g}) label grid for this VAE, got shape {labels.shape}; use demo_design(name, {g})")
    if count < 2:
        raise ValueError(f"count must be >= 2 to measure a std, got {count}")
    batch = np.stack([revoxelize(labels, seed=int(np.random.SeedSequence([seed, i]).generate_state(1)[0])) for i in range(count)])
    mean, _ = vae.encode(batch)
    return mean.mean(0).astype(np.float32), mean.std(0).astype(np.float32)

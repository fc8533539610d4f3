"""The decision threshold between empty and occupied voxels, calibrated on designs no evaluation sees.

A decoded design is the per-voxel argmax of the logits, so a body's surface lies where the empty
class's logit crosses the largest other one. One offset c added to the empty logit
(``VAE.logit_bias[0]``) moves every surface at once: a voxel is occupied when
max(other logits) - empty logit > c, so c < 0 grows bodies and c > 0 shrinks them; which class an
occupied voxel gets is unchanged. A coarse model (``VAEConfig.resample`` > 1) interpolates logits
it learned at half the resolution, and their crossing need not sit where the finer design's
surface does: there the offset is worth calibrating (docs/benchmarks.md, issue 19).

``calibrate_empty_offset`` picks, from a grid of offsets, the one of the highest pooled occupied
IoU over the reconstructions (posterior means) of ``count`` synthetic designs of seed
``train.heldout_seed + 2``: not the held-out designs the quality bar is measured on (seed
``heldout_seed``), nor the latent-stats designs (``heldout_seed + 1``).
"""

from __future__ import annotations

import numpy as np
import torch

from eco.genome.model import VAE

#: The offsets tried [logit units], a 0.1 grid; 0 (no calibration) is among them.
OFFSETS = tuple(round(x, 1) for x in np.arange(-2.0, 2.0001, 0.1))
#: Calibration designs are of seed ``train.heldout_seed + CALIBRATION_SEED_OFFSET``.
CALIBRATION_SEED_OFFSET = 2


def calibration_designs(vae: VAE, count: int) -> np.ndarray:
    """The ``count`` calibration designs (count, G, G, G) of ``vae``'s grid and held-out seed + 2."""
    from eco.genome.data import heldout_designs

    seed = vae.genome_config.train.heldout_seed + CALIBRATION_SEED_OFFSET
    return heldout_designs(vae.config.grid, count, seed)


@torch.no_grad()
def occupied_iou_by_offset(vae: VAE, designs: np.ndarray, offsets=OFFSETS, batch_size: int = 8) -> dict[float, float]:
    """Pooled occupied IoU of the reconstructions of ``designs`` (N, G, G, G) with each empty-logit
    offset (the model's own ``logit_bias`` left out)."""
    offsets = np.asarray(offsets, dtype=np.float64)
    inter = np.zeros(len(offsets))
    union = np.zeros(len(offsets))
    mean, _ = vae.encode(designs, raw=True)
    z = torch.as_tensor(mean)
    bias = vae.logit_bias.detach().clone()
    for start in range(0, len(designs), batch_size):
        logits = vae.decode_logits(z[start : start + batch_size].to(vae.device)).float()
        logits = logits - bias.to(logits.device).view(1, -1, 1, 1, 1)
        margin = (logits[:, 1:].amax(dim=1) - logits[:, 0]).cpu().numpy().ravel()  # occupied iff margin > c
        truth = (designs[start : start + batch_size] > 0).ravel()
        # counts of voxels whose margin exceeds each offset, among the occupied and the empty ones
        occupied_above = (margin[truth][None, :] > offsets[:, None]).sum(axis=1)
        empty_above = (margin[~truth][None, :] > offsets[:, None]).sum(axis=1)
        inter += occupied_above
        union += truth.sum() + empty_above
    iou = inter / np.maximum(union, 1.0)
    return {float(c): float(v) for c, v in zip(offsets, iou)}


def calibrate_empty_offset(vae: VAE, count: int, offsets=OFFSETS) -> dict:
    """Set ``vae.logit_bias`` to zero but for the empty class, there the offset of the highest occupied
    IoU on ``count`` calibration designs (a tie: the offset nearest 0); returns what was measured."""
    if count < 1:
        raise ValueError(f"calibration needs at least 1 design, got {count}")
    designs = calibration_designs(vae, count)
    by_offset = occupied_iou_by_offset(vae, designs, offsets)
    best = max(by_offset, key=lambda c: (round(by_offset[c], 12), -abs(c)))
    with torch.no_grad():
        vae.logit_bias.zero_()
        vae.logit_bias[0] = best
    return {"count": int(count), "seed": vae.genome_config.train.heldout_seed + CALIBRATION_SEED_OFFSET,
            "empty_offset": best, "occupied_iou_uncalibrated": by_offset.get(0.0),
            "occupied_iou_calibrated": by_offset[best], "occupied_iou_by_offset": by_offset}

"""The decision threshold between empty and occupied voxels, calibrated on designs no evaluation sees.

A decoded design is the per-voxel argmax of the logits, so a body's surface lies where the empty
class's logit crosses the largest other one. One offset c added to the empty logit
(``VAE.logit_bias[0]``) moves every surface at once: a voxel is occupied when
max(other logits) - empty logit > c, so c < 0 grows bodies and c > 0 shrinks them; which class an
occupied voxel gets is unchanged. A coarse model (``VAEConfig.resample`` > 1) interpolates logits
it learned at half the resolution, and their crossing need not sit where the finer design's
surface does: there the offset is worth calibrating (docs/benchmarks.md).

``calibrate_empty_offset`` picks, from a grid of offsets, the one of the highest pooled occupied
IoU over the reconstructions (posterior means) of ``count`` synthetic designs of seed
``train.heldout_seed + 2``: not the held-out designs the quality bar is measured on (seed
``heldout_seed``), nor the latent-stats designs (``heldout_seed + 1``).

The bone/tissue boundary has the same kind of threshold: one offset b added to every bone class's
logit (``VAE.logit_bias[FIRST_BONE:]``) makes an occupied voxel bone when its best bone logit
exceeds the tissue logit by -b; which bone id it gets is unchanged. Training with the class-weighted
CE tilts the logits toward bone (ce + λ·wce is minimised by probabilities proportional to
p_k (1 + λ w_k), the class weight w_k large for the rare bone ids), so reconstructions draw false bone and b < 0 raises
bone IoU. But less bone also fails the compiler's rigid ratio more often, so the valid fraction of
random latents falls with b: the two quality bars pull the threshold apart (docs/benchmarks.md,
"A bone threshold"). ``calibrate_bone_offset`` takes, among the offsets whose random designs still
compile at a given rate, the one of the highest bone IoU, both measured on data the evaluation
never sees: the calibration designs above, and random latents drawn with seed
``heldout_seed + 2`` (the quality bar draws with seed 0).

It can search the empty offset jointly (``empty_offsets``), under a floor on occupied IoU: e > 0
strips the bodies' outer tissue, which raises their bone fraction and so passes the compiler's
rigid ratio more often. That buys back part of the validity a bone offset costs, paid in occupied
IoU, the bar with the most room at 32³ (docs/benchmarks.md, "Stage g32s9").
"""

from __future__ import annotations

import numpy as np
import torch

from eco.genome.model import VAE

#: The offsets tried [logit units], a 0.1 grid; 0 (no calibration) is among them.
OFFSETS = tuple(round(x, 1) for x in np.arange(-2.0, 2.0001, 0.1))
#: Calibration designs are of seed ``train.heldout_seed + CALIBRATION_SEED_OFFSET``.
CALIBRATION_SEED_OFFSET = 2
#: The bone-logit offsets tried [logit units]: 0 down to -0.5 on a 0.05 grid. b > 0 only adds false
#: bone; below -0.5 every 32³ stage probed kept well under half its random designs valid (g32s7:
#: 0.460 at -0.5, 0.344 at -1), and each offset costs a compile of every random latent's decode.
BONE_OFFSETS = tuple(round(-0.05 * i, 2) + 0.0 for i in range(11))  # + 0.0: no -0.0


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


def calibration_random_latents(vae: VAE, count: int) -> np.ndarray:
    """``count`` random genomes (count, d) of the calibration seed (``heldout_seed + 2``), drawn as
    the quality bar's are (``eco.genome.metrics.random_latents``), which uses seed 0."""
    from eco.genome.metrics import random_latents

    return random_latents(vae, count, vae.genome_config.train.heldout_seed + CALIBRATION_SEED_OFFSET)


def shifted_argmax(logits: torch.Tensor, pairs) -> list[np.ndarray]:
    """For each pair (e, b) of ``pairs``, the argmax over classes of ``logits`` (B, C, G, G, G) with
    e added to the empty logit (class 0) and b to every bone logit (classes FIRST_BONE..C-1):
    (B, G, G, G) uint8 each, in ``pairs`` order.

    Exactly that argmax, the first class of the largest logit winning a tie, but the classes are
    reduced once per b to three candidates: empty, the best tissue class and the best shifted bone
    class. Copying and reducing all C logits per pair took 96% of a 32³ calibration's 20 minutes."""
    from eco.morph.spec import FIRST_BONE

    tissue_logit, tissue_class = logits[:, 1:FIRST_BONE].max(1)
    by_pair = {}
    for b in dict.fromkeys(b for _, b in pairs):
        bone_logit, bone_class = (logits[:, FIRST_BONE:] + b).max(1)
        tissue_wins = tissue_logit >= bone_logit  # the tissue classes come before the bones
        best = torch.where(tissue_wins, tissue_logit, bone_logit)
        occupied = torch.where(tissue_wins, tissue_class + 1, bone_class + FIRST_BONE).to(torch.uint8)
        for e in dict.fromkeys(e for e, b2 in pairs if b2 == b):
            empty_wins = logits[:, 0] + e >= best  # the empty class is the first
            by_pair[e, b] = torch.where(empty_wins, 0, occupied).cpu().numpy()
    return [by_pair[pair] for pair in pairs]


@torch.no_grad()
def threshold_metrics(vae: VAE, designs: np.ndarray, random_z: np.ndarray, bone_offsets=BONE_OFFSETS,
                      empty_offsets=(0.0,), batch_size: int = 8) -> dict[tuple[float, float], dict[str, float]]:
    """For each pair (e, b) of ``empty_offsets`` x ``bone_offsets``, e added to the empty logit and b
    to every bone logit (on top of the model's own ``logit_bias``): the pooled occupied IoU and bone
    IoU of the reconstructions of ``designs`` (N, G, G, G), and the fraction of the decodes of
    ``random_z`` (M, d, genome coordinates) that compile. Each batch is decoded once; the offsets
    only change its argmax. Keys are (e, b)."""
    from eco.genome.metrics import compile_outcomes
    from eco.morph.spec import FIRST_BONE

    was_training = vae.training
    vae.eval()
    pairs = [(float(e) + 0.0, float(b) + 0.0) for e in empty_offsets for b in bone_offsets]  # + 0.0: no -0.0
    counts = np.zeros((len(pairs), 5))  # occupied inter, union; bone inter, union; valid decodes

    levels = ((0, 1), (2, FIRST_BONE))  # (counts column, label level): occupied label >= 1, bone >= FIRST_BONE
    mean, _ = vae.encode(designs, raw=True)
    for start in range(0, len(designs), batch_size):
        logits = vae.decode_logits(torch.as_tensor(mean[start : start + batch_size]).to(vae.device)).float()
        truth = designs[start : start + batch_size]
        true_masks = [truth >= level for _, level in levels]  # the same for every pair
        for i, decoded in enumerate(shifted_argmax(logits, pairs)):
            for (j, level), t in zip(levels, true_masks):
                d = decoded >= level
                counts[i, j] += np.logical_and(t, d).sum()
                counts[i, j + 1] += np.logical_or(t, d).sum()
    z = vae.network_latents(random_z)
    for start in range(0, len(z), batch_size):
        logits = vae.decode_logits(z[start : start + batch_size]).float()
        for i, decoded in enumerate(shifted_argmax(logits, pairs)):
            counts[i, 4] += sum(o is None for o in compile_outcomes(decoded))
    vae.train(was_training)
    return {pair: {"occupied_iou": float(c[0] / max(c[1], 1.0)), "bone_iou": float(c[2] / max(c[3], 1.0)),
                   "random_valid": float(c[4] / len(random_z)) if len(random_z) else float("nan")}
            for pair, c in zip(pairs, counts)}


def choose_thresholds(by_pair: dict[tuple[float, float], dict[str, float]], min_random_valid: float,
                      min_occupied_iou: float = 0.0) -> tuple[float, float] | None:
    """The pair (e, b) of the highest bone IoU among those of ``by_pair`` (``threshold_metrics``)
    whose random-latent valid fraction is at least ``min_random_valid`` and whose occupied IoU is at
    least ``min_occupied_iou`` (a tie: the pair nearest (0, 0), then the smaller |e|); None when no
    pair keeps both."""
    allowed = [p for p, m in by_pair.items()
               if m["random_valid"] >= min_random_valid and m["occupied_iou"] >= min_occupied_iou]
    if not allowed:
        return None
    return max(allowed, key=lambda p: (round(by_pair[p]["bone_iou"], 12), -(abs(p[0]) + abs(p[1])), -abs(p[0])))


def calibrate_bone_offset(vae: VAE, count: int, random_count: int, min_random_valid: float,
                          offsets=BONE_OFFSETS, empty_offsets=(0.0,), min_occupied_iou: float = 0.0) -> dict:
    """Add the pair ``choose_thresholds`` takes, measured on ``count`` calibration designs and
    ``random_count`` calibration latents, to ``vae.logit_bias``: e to the empty class's entry, b to
    every bone class's (the bias it has, an empty offset fitted before included, stays under them).
    With the default ``empty_offsets`` (0 only) that is the bone offset alone. When no pair keeps
    ``min_random_valid`` and ``min_occupied_iou``, add none and say so (``bone_offset`` and
    ``empty_offset`` None). Returns what was measured: every pair's figures under ``grid``."""
    if count < 1 or random_count < 1:
        raise ValueError(f"bone calibration needs at least 1 design and 1 random latent, got {count} and {random_count}")
    for name, value in (("random-latent valid fraction", min_random_valid), ("occupied IoU", min_occupied_iou)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"the {name} to keep must lie in [0, 1], got {value}")
    from eco.morph.spec import FIRST_BONE

    by_pair = threshold_metrics(vae, calibration_designs(vae, count), calibration_random_latents(vae, random_count),
                                offsets, empty_offsets)
    best = choose_thresholds(by_pair, min_random_valid, min_occupied_iou)
    if best is not None:
        with torch.no_grad():
            vae.logit_bias[0] += best[0]
            vae.logit_bias[FIRST_BONE:] += best[1]
    return {"count": int(count), "random_count": int(random_count),
            "seed": vae.genome_config.train.heldout_seed + CALIBRATION_SEED_OFFSET,
            "min_random_valid": float(min_random_valid), "min_occupied_iou": float(min_occupied_iou),
            "empty_offset": None if best is None else best[0], "bone_offset": None if best is None else best[1],
            "grid": [{"empty": e, "bone": b, **m} for (e, b), m in by_pair.items()]}

"""The paper's Fig. 6, "Converting a predefined design into a latent prior": per demo, the demo (A), two of its
revoxelisations (B: the same body, its bones re-indexed at random), the latent genotypes of all of them (C:
the first 32 of the d latent dimensions, one column per revoxelisation) and the design decoded from their
mean (D), the centre of the prior that PredesignOnly and CoSteering start CMA-ES from.

Computed afresh with the VAE the trials used (their ``vae_checkpoint``; ``shipped``: the package's VAE for
their grid) and ``eco.genome.prior.demo_prior``'s recipe (``prior_count`` revoxelisations, seeded per copy);
the figure uses seed 0, a trial its own seed (``seeds.demo_prior``), so its prior differs from a trial's by
the sampling of the re-indexings only. Needs torch (the VAE); CPU is enough at 16³ and 32³.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eco.analysis.figures.common import FigureResult, save
from eco.analysis.figures.designs import draw_design, part_grid
from eco.analysis.load import Sweep, _nested
from eco.morph.spec import design_voxel_size

#: Latent dimensions shown in panel C (the paper shows 32 of 512).
SHOWN_DIMENSIONS = 32
#: The paper's three demos (Demo 1-3), drawn in this order; demos of the sweep's conditions come first.
PAPER_DEMOS = ("quadruped-radial-8dof", "quadruped-bilateral-4dof", "quadruped-bilateral-8dof")


def prior_demos(sweep: Sweep) -> tuple[list[str], int, float, str, int] | None:
    """The demos to draw (the sweep's, then the paper's others), the grid, voxel size, VAE checkpoint and
    revoxelisation count of the sweep's predesign conditions; None when no condition has a predesigned prior."""
    trials = [t for c in sweep.conditions for t in c.trials
              if t.demo_name and bool(_nested(t.config, "demo.predesign"))]
    if not trials:
        return None
    first = trials[0]
    grid = first.grid or 16
    voxel = first.voxel_size or design_voxel_size(grid)
    checkpoint = str(first.config.get("vae_checkpoint") or "shipped")
    count = int(_nested(first.config, "demo.prior_count", 128) or 128)
    used = list(dict.fromkeys(t.demo_name for t in trials))
    return used + [d for d in PAPER_DEMOS if d not in used], grid, voxel, checkpoint, count


def _load_vae(checkpoint: str, grid: int):
    from eco.genome import shipped_checkpoint
    from eco.genome.checkpoint import load_vae

    path = shipped_checkpoint(grid) if checkpoint == "shipped" else Path(checkpoint)
    return load_vae(path, expect_grid=grid), path


def _occupancy_iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a > 0, b > 0
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else float("nan")


def plot_prior(sweep: Sweep, out: Path, name: str = "demo_prior") -> FigureResult | str:
    """The figure, or a line saying why it was not drawn."""
    from eco.genome.prior import demo_prior
    from eco.morph import demo_design, demo_names, revoxelize

    found = prior_demos(sweep)
    if found is None:
        return "demo prior figure: no condition starts from a predesigned prior (demo.predesign)"
    demos, grid, voxel, checkpoint, count = found
    demos = [d for d in demos if d in demo_names()]
    vae, path = _load_vae(checkpoint, grid)
    from matplotlib.figure import Figure

    rows = len(demos)
    fig = Figure(figsize=(10.0, 2.4 * rows + 0.6), layout="constrained", dpi=150)
    grid_spec = fig.add_gridspec(rows, 5, width_ratios=(1, 1, 1, 2.0, 1.1))
    notes = []
    for r, demo in enumerate(demos):
        labels = demo_design(demo, grid)
        mean, std = demo_prior(vae, labels, count=count, seed=0)
        copies = np.stack([revoxelize(labels, seed=int(np.random.SeedSequence([0, i]).generate_state(1)[0]))
                           for i in range(count)])
        latents, _ = vae.encode(copies)
        decoded = vae.decode(mean[None, :])[0]
        iou = _occupancy_iou(labels, decoded)
        shown = [labels, copies[0], copies[1]]
        titles = [f"demo {r + 1 if demo in PAPER_DEMOS else ''}".strip(), "revoxelisation 1", "revoxelisation 2"]
        letter = "ABCD" if r == 0 else None
        for j, (design, title) in enumerate(zip(shown, titles)):
            ax = fig.add_subplot(grid_spec[r, j], projection="3d")
            draw_design(ax, part_grid(design, voxel))
            head = f"{letter[0 if j == 0 else 1]}  " if letter and j < 2 else ""
            ax.set_title(f"{head}{title}", fontsize=9, loc="left", fontweight="bold" if head else "normal")
            if j == 0:
                ax.text2D(0.5, 0.0, demo, transform=ax.transAxes, ha="center", va="top", fontsize=8)
        ax = fig.add_subplot(grid_spec[r, 3])
        block = latents[:, :SHOWN_DIMENSIONS].T
        limit = float(np.nanmax(np.abs(block))) or 1.0
        image = ax.imshow(block, aspect="auto", cmap="PiYG", vmin=-limit, vmax=limit, interpolation="nearest")
        ax.set_xlabel(f"revoxelisation (of {count}); prior, means over the {mean.size} dims: |mu| "
                      f"{np.abs(mean).mean():.2f}, sigma {std.mean():.2f}", fontsize=8)
        ax.set_ylabel(f"latent dim (first {SHOWN_DIMENSIONS})", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(("C  " if letter else "") + "latent genotypes", fontsize=9, loc="left",
                     fontweight="bold" if letter else "normal")

        fig.colorbar(image, ax=ax, shrink=0.8, pad=0.01).ax.tick_params(labelsize=6)
        ax = fig.add_subplot(grid_spec[r, 4], projection="3d")
        draw_design(ax, part_grid(decoded, voxel))
        ax.set_title(("D  " if letter else "") + f"decoded mean\noccupancy IoU {iou:.2f}", fontsize=9, loc="left",
                     fontweight="bold" if letter else "normal")
        notes.append(f"{demo}: occupancy IoU of the decoded mean with the demo {iou:.2f}")
    fig.suptitle(f"Converting a predesigned demo into a latent prior ({grid}³, VAE {path.name})", fontsize=10)
    files = save(fig, out, name)
    caption = (f"The paper's Fig. 6 at {grid}³ with the VAE the trials used ({path.name}). Per demo (rows; "
               f"{', '.join(demos)}): A the demo; B two of its {count} revoxelisations (the same body with its "
               f"bones re-indexed at random: colours are bones); C the latent genotypes of all {count} (posterior "
               f"means; the first {SHOWN_DIMENSIONS} of {int(vae.latent_mean.shape[0])} dimensions); D the design "
               "decoded from their mean, the centre of the prior N(mu^P, sigma^P) from which PredesignOnly and "
               "CoSteering start (Eq. 8). Occupancy IoU: |demo and decoded| / |demo or decoded| over non-empty "
               "cells (" + "; ".join(notes) + "). Recomputed with seed 0; each trial draws its re-indexings with "
               "its own seed.")
    return FigureResult(name, "Demo prior (paper Fig. 6)", files, caption)

"""The latent genome: a 3D VAE between latent genotypes z (R^d) and voxel label grids (G³).

Labels follow eco.morph: 0 empty, 1 soft, 2..9 bone id. ``load_vae(path)`` returns a ``VAE``
whose ``encode(labels) -> (mean, logvar)`` and ``decode(z) -> labels`` work on numpy arrays;
``vae.latent_mean`` / ``vae.latent_std`` scale CMA-ES, in the genome coordinates of
``vae.latent_basis`` (the principal axes of the encoded designs); ``demo_prior`` is the predesigned prior
(paper Eq. 8). ``shipped_checkpoint(grid)`` is the path of the trained model shipped for that grid in
``eco/assets/vae/`` (``shipped_grids()``: which ship). Imports torch, numpy, eco.config and eco.morph only.
"""

from pathlib import Path

from eco.genome.checkpoint import CheckpointError, load_vae, save_checkpoint
from eco.genome.config import LABEL_COUNT, GenomeConfig, TrainConfig, VAEConfig, load_genome_config
from eco.genome.model import VAE
from eco.genome.prior import demo_prior

SHIPPED_GRID = 16


ASSETS = Path(__file__).resolve().parent.parent / "assets" / "vae"


#: The grids with a GPU training job in the repository, ``scripts/gpu/vae{G}.sh`` (named by the
#: missing-checkpoint error only for these).
GPU_JOB_GRIDS = (32, 64)


def shipped_grids() -> list[int]:
    """The grids with a VAE shipped in ``eco/assets/vae/`` (files ``gridG.pt``), ascending."""
    return sorted(int(p.stem[4:]) for p in ASSETS.glob("grid*.pt") if p.stem[4:].isdigit())


def shipped_checkpoint(grid: int = SHIPPED_GRID) -> Path:
    """Path of the VAE checkpoint shipped with the package for ``grid`` (``eco/assets/vae/gridG.pt``);
    a CheckpointError saying which grids ship and how to get the missing one otherwise."""
    path = ASSETS / f"grid{grid}.pt"
    if not path.is_file():
        how = f"scripts/gpu/vae{grid}.sh on a GPU, or eco genome train" if grid in GPU_JOB_GRIDS else "eco genome train"
        raise CheckpointError(
            f"no shipped VAE checkpoint for grid {grid} ({path} is missing; shipped grids: "
            f"{', '.join(map(str, shipped_grids())) or 'none'}): train one ({how}) and place it there, "
            "or set vae_checkpoint to a checkpoint's path"
        )
    return path


__all__ = [
    "CheckpointError",
    "GPU_JOB_GRIDS",
    "GenomeConfig",
    "LABEL_COUNT",
    "SHIPPED_GRID",
    "TrainConfig",
    "VAE",
    "VAEConfig",
    "demo_prior",
    "load_genome_config",
    "load_vae",
    "save_checkpoint",
    "shipped_checkpoint",
    "shipped_grids",
]

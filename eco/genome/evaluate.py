"""Quality metrics of a VAE checkpoint on held-out synthetic designs.

    eco genome evaluate eco/assets/vae/grid16.pt [--count 1000] [--json metrics.json]

Prints (and optionally writes) voxel accuracy, occupied and bone IoU, the valid fraction of
reconstructions, of the held-out designs themselves (base rate) and of designs decoded from
``--random-count`` latents drawn from N(latent_mean, latent_std). The reconstruction metrics are
also given on the first ``--count`` held-out designs that compile (keys ``valid_designs_*``): the
designs a model trained with ``train.valid_only`` was trained on, and the ones evolution keeps.
For the designs that do not compile, ``rejected_{data,reconstructed,random}_invalid_<reason>`` give
the fraction of each set that each compiler rule (``eco.morph.spec.InvalidReason``) turned down.
"""

from __future__ import annotations

import json
import time

import torch

from eco.genome.checkpoint import load_vae
from eco.genome.config import TrainConfig
from eco.genome.data import heldout_designs
from eco.genome.metrics import evaluate_vae, reconstruction_metrics

#: Targets of the shipped checkpoint: the 16³ and 32³ bar.
QUALITY_BAR = {"occupied_iou": 0.90, "bone_iou": 0.75, "valid_fraction_random": 0.5}

#: The bar a shipped model of each grid must meet on 1000 held-out designs (64³: at least
#: 0.85 / 0.65 / 0.4; the 16³ bar is the goal there too).
QUALITY_BARS = {16: QUALITY_BAR, 32: QUALITY_BAR, 64: {"occupied_iou": 0.85, "bone_iou": 0.65, "valid_fraction_random": 0.4}}


def quality_bar(grid: int) -> dict[str, float]:
    """The quality bar of a model for ``grid`` (``QUALITY_BARS``; the 16³ bar for other grids)."""
    return QUALITY_BARS.get(grid, QUALITY_BAR)


def evaluate_checkpoint(path: str, count: int = 1000, random_count: int = 1000, seed: int = 0, device: str = "cpu",
                        design_seed: int | None = None) -> dict:
    """Metrics of the checkpoint at ``path`` on ``count`` held-out designs (the training held-out seed,
    or ``design_seed``: another set of designs, e.g. to confirm a threshold chosen after looking at
    the held-out figures) and ``random_count`` random latents of ``seed``."""
    vae = load_vae(path, device=device)
    if design_seed is not None:
        heldout_seed = design_seed
    else:
        heldout_seed = vae.genome_config.train.heldout_seed if hasattr(vae, "genome_config") else TrainConfig().heldout_seed
    start = time.monotonic()
    designs = heldout_designs(vae.config.grid, count, heldout_seed)
    metrics = evaluate_vae(vae, designs, random_count=random_count, seed=seed, beta=vae.genome_config.train.beta, weighted=vae.genome_config.train.weighted_ce)
    valid = heldout_designs(vae.config.grid, count, heldout_seed, valid_only=True)
    valid_metrics = reconstruction_metrics(valid, vae.decode(vae.encode(valid)[0]))
    metrics.update({f"valid_designs_{k}": v for k, v in valid_metrics.items()})
    metrics["step"] = vae.step
    metrics["grid"] = vae.config.grid
    metrics["parameters"] = sum(p.numel() for p in vae.parameters())
    metrics["evaluate_seconds"] = time.monotonic() - start
    metrics["meets_quality_bar"] = all(metrics[k] >= v for k, v in quality_bar(vae.config.grid).items())
    return metrics


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("genome evaluate", (__doc__ or "").split("\n\n")[0])
    parser.add_argument("checkpoint", help="VAE checkpoint (.pt)")
    parser.add_argument("--count", type=int, default=1000, help="held-out designs")
    parser.add_argument("--random-count", type=int, default=1000, help="latents drawn from N(latent mean, latent std)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random latents")
    parser.add_argument("--design-seed", type=int, help="seed of the designs (default: the training held-out seed)")
    cli.add_device(parser)
    cli.add_threads(parser)
    parser.add_argument("--json", help="also write the metrics to this file")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    def body() -> int:
        from eco.genome.checkpoint import read_checkpoint

        read_checkpoint(args.checkpoint)  # a damaged file: one line before any work
        metrics = evaluate_checkpoint(args.checkpoint, args.count, args.random_count, args.seed, args.device, args.design_seed)
        text = json.dumps(metrics, indent=1)
        print(text)
        if args.json:
            with open(args.json, "w") as f:
                f.write(text + "\n")
        return 0

    return cli.guarded("genome evaluate", body)
    return 0

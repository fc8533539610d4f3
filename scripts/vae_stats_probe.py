"""How a VAE's random-latent valid fraction moves with the number of designs its latent stats are measured on.

CMA-ES and the quality bar draw random genomes from N(latent_mean, latent_std**2) in the principal
basis (``eco.genome.metrics.latent_stats``): the full-covariance Gaussian of the posterior means of
``train.stats_count`` designs (seed ``train.heldout_seed + 1``, valid ones under
``train.valid_only``). A 512-d covariance from 2000 designs is a coarse estimate (its sample
eigenvalues spread by about (1 +- sqrt(512/2000))^2 around the true ones), so this re-measures the
stats on the first N of a larger set of those designs for each N given and decodes the same
random draws each time: ``--random`` latents of each ``--seeds`` seed (seed 0 is what
``eco.genome.evaluate`` reports; the others are fresh draws, not what the bar is read on). It prints
the valid fraction and the compiler's reasons for the rest. docs/benchmarks.md "Latent stats from
more designs" has its figures.

    python scripts/vae_stats_probe.py eco/assets/vae/grid32.pt --counts 2000,5000,10000,20000 --random 1000 --seeds 0,1

At 32³ on the 2-core VM: about 100 valid designs/s to generate, then the encoding and the random
decodes and compiles.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch

from eco.genome.checkpoint import load_vae
from eco.genome.data import latent_stats_designs
from eco.genome.metrics import compile_outcomes, outcome_fractions, random_latents, stats_of_means


def _ints(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers like 2000,8000, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one integer")
    return values


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("checkpoint", help="a VAE checkpoint or export (.pt)")
    parser.add_argument("--counts", type=_ints, default=[2000, 5000, 10000, 20000],
                        help="numbers of stats designs, comma-separated (each a prefix of the largest)")
    parser.add_argument("--random", type=int, default=1000, help="random latents per seed")
    parser.add_argument("--seeds", type=_ints, default=[0, 1], help="seeds of the random latents, comma-separated")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--json", help="also write the rows to this JSON file")
    args = parser.parse_args()
    if min(args.counts) < 2 or args.random < 1:
        parser.error("counts must be at least 2 and --random at least 1")
    torch.set_num_threads(args.threads)
    vae = load_vae(args.checkpoint)
    t = vae.genome_config.train
    start = time.perf_counter()
    # the designs latent_stats_designs measures on, as many as the largest count (a larger count extends a smaller one)
    largest = dataclasses.replace(vae.genome_config, train=dataclasses.replace(t, stats_count=max(args.counts)))
    designs = latent_stats_designs(largest)
    print(f"{max(args.counts)} stats designs of grid {vae.config.grid} in {time.perf_counter() - start:.0f} s", flush=True)
    start = time.perf_counter()
    raw, _ = vae.encode(designs, raw=True)
    print(f"encoded in {time.perf_counter() - start:.0f} s", flush=True)
    rows = []
    for count in sorted(args.counts):
        mean, std, basis = stats_of_means(raw[:count], t.latent_basis)
        vae.set_latent_stats(mean, std, basis)
        for seed in args.seeds:
            # the draws of eco.genome.metrics.evaluate_vae
            fractions = outcome_fractions(compile_outcomes(vae.decode(random_latents(vae, args.random, seed))), "")
            row = {"stats_count": count, "seed": seed, "random": args.random,
                   "valid_fraction_random": fractions.pop("valid"), **fractions,
                   "total_variance": float((std.astype(np.float64) ** 2).sum()),
                   "top_std": float(std[0]), "min_std": float(std.min())}
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"checkpoint": args.checkpoint, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()

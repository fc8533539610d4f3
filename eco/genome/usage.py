"""How much of its latent space a VAE uses: the spread of each latent dimension over encoded designs.

    eco genome usage eco/assets/vae/grid16.pt --count 1000 --write-sidecar

Encodes ``--count`` synthetic designs of the model's grid (by default the first of its held-out
evaluation designs, seed ``train.heldout_seed``, which its latent stats and genome basis were not
measured on; valid designs only when the model was trained on them, as
``eco.genome.data.latent_stats_designs`` takes them) and takes the standard deviation over the
designs of each dimension of the posterior means (``eco.genome.metrics.stats_of_means``, the
function that measures the latent stats the model carries). A dimension is *active* when its
spread is above 0.1 (``ACTIVE_THRESHOLD``; a variance of 0.01, the active-units criterion of Burda
et al. 2016); counts at 0.01 and 0.5 are given beside it. The spreads are reported in two
coordinate systems:

- ``genome``: the model's genome coordinates (``vae.latent_basis``: the principal axes of the
  designs its latent stats were measured on), what CMA-ES searches and what ``vae.latent_std``
  scales; sorted largest first they are the principal spreads.
- ``network``: the network's own latent coordinates (the encoder's output units).

The basis is orthonormal, so the total variance is the same in both; the counts differ because
the genome axes concentrate the variance in the first dimensions. ``carried`` counts the spreads
of ``vae.latent_std`` itself (measured at export, on ``train.stats_count`` designs).
``--write-sidecar`` stores the record under ``latent_usage`` in the checkpoint's JSON sidecar
(the ``.pt`` is not touched).
"""

from __future__ import annotations

import json
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from eco.genome.data import heldout_designs
from eco.genome.metrics import stats_of_means

#: A latent dimension is active when its spread (std of the posterior means over designs) is above this.
ACTIVE_THRESHOLD = 0.1
#: The thresholds the usage counts dimensions at (the active one among them).
USAGE_THRESHOLDS = (0.01, 0.1, 0.5)
#: Spreads listed in the record, largest first.
TOP_SPREADS = 32


def dimensions_above(spreads: np.ndarray, thresholds=USAGE_THRESHOLDS) -> dict[str, int]:
    """Threshold (as text, e.g. ``"0.1"``) -> how many of ``spreads`` are strictly above it."""
    spreads = np.asarray(spreads, np.float64)
    return {f"{t:g}": int((spreads > t).sum()) for t in thresholds}


def spread_summary(spreads: np.ndarray, thresholds=USAGE_THRESHOLDS, top: int = TOP_SPREADS) -> dict:
    """Counts above each threshold, the active count, the ``top`` largest spreads (descending) and the median."""
    spreads = np.asarray(spreads, np.float64)
    ordered = np.sort(spreads)[::-1]
    return {
        "dimensions_above": dimensions_above(spreads, thresholds),
        "active": int((spreads > ACTIVE_THRESHOLD).sum()),
        "top_spreads": [round(float(s), 4) for s in ordered[:top]],
        "median_spread": round(float(np.median(spreads)), 5),
        "total_variance": round(float((spreads**2).sum()), 4),
    }


def usage_of_means(raw: np.ndarray, basis: np.ndarray, thresholds=USAGE_THRESHOLDS, top: int = TOP_SPREADS) -> dict:
    """``spread_summary`` of posterior means ``raw`` (N, d) in the network's coordinates, in the
    genome coordinates of ``basis`` (d, d; columns the genome axes, z = u @ basis) and in the network's."""
    raw = np.asarray(raw, np.float64)
    genome = raw @ np.asarray(basis, np.float64)
    return {name: spread_summary(stats_of_means(means, "identity")[1], thresholds, top)
            for name, means in (("genome", genome), ("network", raw))}


def usage_designs(vae, count: int, seed: int | None = None, workers: int = 0) -> tuple[np.ndarray, int, bool]:
    """(designs, seed, valid_only): ``count`` designs of the model's grid from the stream of ``seed``
    (default: the held-out evaluation designs' seed, ``train.heldout_seed``; the latent stats were
    measured on ``train.heldout_seed + 1``'s), valid ones only when the model was trained on valid
    designs (as ``latent_stats_designs``)."""
    train = vae.genome_config.train
    seed = train.heldout_seed if seed is None else int(seed)
    return heldout_designs(vae.config.grid, count, seed, valid_only=train.valid_only, workers=workers), seed, train.valid_only


def latent_usage(vae, designs: np.ndarray, thresholds=USAGE_THRESHOLDS, top: int = TOP_SPREADS) -> dict:
    """The usage record of ``vae`` on ``designs`` (N, G, G, G): spreads in genome and network
    coordinates (``usage_of_means``) and the counts of the model's own ``latent_std`` (``carried``)."""
    raw, _ = vae.encode(designs, raw=True)
    out = usage_of_means(raw, vae.latent_basis.double().cpu().numpy(), thresholds, top)
    carried = vae.latent_std.double().cpu().numpy()
    out["carried"] = {"dimensions_above": dimensions_above(carried, thresholds), "active": int((carried > ACTIVE_THRESHOLD).sum()),
                      "measured_on": int(vae.genome_config.train.stats_count)}
    return out


def read_sidecar(checkpoint: str | Path) -> dict:
    """The JSON sidecar of ``checkpoint`` (``.json`` beside it); ValueError naming the file when it
    is missing, unreadable or not a JSON object (damaged)."""
    path = Path(checkpoint).with_suffix(".json")
    try:
        sidecar = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path} does not exist (the sidecar eco genome export writes)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise ValueError(f"{path} cannot be read as a JSON sidecar ({' '.join(str(err).split())[:120]}): it is damaged; "
                         "restore it, or write it again with eco genome export") from None
    if not isinstance(sidecar, dict):
        raise ValueError(f"{path} holds a JSON {type(sidecar).__name__}, not the object of a sidecar: it is damaged; "
                         "restore it, or write it again with eco genome export")
    return sidecar


def write_sidecar(checkpoint: str | Path, record: dict) -> Path:
    """Set ``latent_usage`` in the JSON sidecar of ``checkpoint`` (its other keys kept, in order),
    atomically (``eco.files``); ValueError naming the file when the sidecar is damaged."""
    from eco.files import atomic_write_text

    path = Path(checkpoint).with_suffix(".json")
    sidecar = read_sidecar(checkpoint)
    sidecar["latent_usage"] = record
    atomic_write_text(path, json.dumps(sidecar, indent=1) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("genome usage", (__doc__ or "").split("\n\n")[0])
    parser.add_argument("checkpoint", help="VAE checkpoint (.pt)")
    parser.add_argument("--count", type=int, default=1000, help="designs encoded")
    parser.add_argument("--design-seed", type=int, help="seed of the designs (default: the held-out evaluation designs', train.heldout_seed)")
    parser.add_argument("--workers", type=int, default=0, help="processes generating the designs (0: this one)")
    parser.add_argument("--write-sidecar", action="store_true", help="store the record as latent_usage in CHECKPOINT's .json sidecar")
    cli.add_device(parser)
    cli.add_threads(parser)
    args = parser.parse_args(argv)
    if args.count < 2:
        parser.error("--count must be at least 2 designs")
    if args.workers < 0:
        parser.error("--workers must be >= 0 (0: generate in this process)")
    if args.threads:
        torch.set_num_threads(args.threads)

    if args.write_sidecar:  # before any work: a damaged or missing sidecar is one line
        try:
            read_sidecar(args.checkpoint)
        except ValueError as err:
            return cli.fail("genome usage", f"--write-sidecar: {err}")

    def body() -> int:
        from eco.genome.checkpoint import load_vae

        vae = load_vae(args.checkpoint, device=args.device)
        started = time.perf_counter()
        designs, seed, valid_only = usage_designs(vae, args.count, args.design_seed, args.workers)
        generated = time.perf_counter() - started
        record = {
            "active_threshold": ACTIVE_THRESHOLD,
            "designs": len(designs),
            "design_seed": seed,
            "valid_only": valid_only,
        }
        record.update(latent_usage(vae, designs))
        record["seconds"] = {"designs": round(generated, 1), "encode": round(time.perf_counter() - started - generated, 1)}
        record["machine"] = f"{platform.machine()}, {torch.get_num_threads()} torch threads, device {args.device}"
        record["date"] = time.strftime("%Y-%m-%d", time.gmtime())
        record["command"] = "eco genome usage " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
        print(json.dumps(record, indent=1))
        if args.write_sidecar:
            print(f"wrote latent_usage to {write_sidecar(args.checkpoint, record)}", file=sys.stderr)
        return 0

    return cli.guarded("genome usage", body)


"""Export a training checkpoint for shipping: weights only (fp16 by default), plus a JSON sidecar.

    eco genome export runs/vae16/checkpoint.pt eco/assets/vae/grid16.pt \
        --train-command "eco genome train ..."

The sidecar ``DEST`` with suffix ``.json`` holds the metrics of the *exported* weights on 1000
held-out designs, the training command, this export command and the file's size. A model trained
in stages (each ``--init`` from the last export) keeps its history: ``--lineage PREVIOUS.json``
copies the ``lineage`` list of the previous stage's sidecar into this one and appends this stage
(its run name, note, designs seen, commands and headline metrics).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

import torch

from eco.genome.checkpoint import load_vae, save_checkpoint, training_payload
from eco.genome.data import latent_stats_designs
from eco.genome.evaluate import evaluate_checkpoint, quality_bar
from eco.genome.metrics import latent_stats
from eco.genome.model import VAE


def export_checkpoint(source: str | Path, dest: str | Path, half: bool = True, remeasure_latent: bool = False,
                      calibrate: int = 0, stats_count: int | None = None, workers: int = 0,
                      calibrate_bone: int = 0, bone_random: int = 1000, bone_min_valid: float | None = None,
                      bone_empty: tuple[float, ...] = (0.0,), bone_min_occupied: float | None = None,
                      device: str | torch.device = "cpu") -> VAE:
    """Copy the weights, config, step, metrics and latent stats of ``source`` to ``dest`` (no optimizer);
    returns the VAE as exported (``load_vae``: with its ``step`` and ``genome_config``; with
    ``calibration``, the record of ``calibrate_empty_offset``, when ``calibrate`` > 0).

    ``remeasure_latent``: measure the latent mean, std and basis afresh, as the trainer does at each
    save (``train.latent_basis`` of the checkpoint's config, on ``latent_stats_designs``), with the
    weights as exported (fp16-rounded when ``half``), e.g. for a checkpoint trained before
    ``latent_basis`` existed. ``stats_count``: on this many designs instead of the config's
    ``train.stats_count`` (a 512-d covariance from 2000 designs is a coarse estimate: docs/benchmarks.md,
    "Latent stats from more designs"), generated in ``workers`` processes.

    ``calibrate``: fit the empty-class logit offset on this many calibration designs
    (``eco.genome.calibrate``), with the weights as exported.

    ``calibrate_bone``: then fit the bone-logit offset (``calibrate_bone_offset``) on this many
    calibration designs and ``bone_random`` calibration latents, keeping a random-latent valid
    fraction of ``bone_min_valid`` and an occupied IoU of ``bone_min_occupied`` (defaults: the
    grid's quality bar), jointly with an empty-logit offset from ``bone_empty`` (default: 0 only);
    its record becomes ``bone_calibration``.

    ``device``: where the model runs while it is measured (latent stats, calibrations); the file is
    written from a CPU copy either way. The latent stats encode ``stats_count`` designs: 20000 of
    32³ took most of a 127 s GPU export when they were encoded on the CPU.
    """
    vae = load_vae(source, device=device)
    config = vae.genome_config
    if half and (remeasure_latent or calibrate or calibrate_bone):
        # measure with the weights that ship, so that re-exporting an export reproduces it
        with torch.no_grad():
            for parameter in vae.parameters():
                parameter.copy_(parameter.half().float())
    if remeasure_latent:
        if stats_count is not None:
            # the export's config says what its stats were measured on, so that re-exporting it reproduces them
            config = dataclasses.replace(config, train=dataclasses.replace(config.train, stats_count=int(stats_count)))
            vae.genome_config = config
        vae.set_latent_stats(*latent_stats(vae, latent_stats_designs(config, workers=workers), config.train.latent_basis))
    vae.calibration = None
    if calibrate:
        from eco.genome.calibrate import calibrate_empty_offset

        vae.calibration = calibrate_empty_offset(vae, calibrate)
    vae.bone_calibration = None
    if calibrate_bone:
        from eco.genome.calibrate import calibrate_bone_offset

        bar = quality_bar(vae.config.grid)
        vae.bone_calibration = calibrate_bone_offset(
            vae, calibrate_bone, bone_random,
            bar["valid_fraction_random"] if bone_min_valid is None else bone_min_valid,
            empty_offsets=tuple(bone_empty),
            min_occupied_iou=bar["occupied_iou"] if bone_min_occupied is None else bone_min_occupied)
    save_checkpoint(dest, training_payload(vae, config, vae.step, vae.metrics, half=half))
    return vae


#: The metrics each lineage entry keeps.
LINEAGE_METRICS = ("occupied_iou", "bone_iou", "valid_fraction_random", "valid_fraction_reconstructed", "step")


def lineage_stage(run: str, note: str, designs: int | None, train_command: str, export_command: str, metrics: dict) -> dict:
    """One entry of a sidecar's ``lineage``: a training stage (``designs`` seen, None if not known)
    and the held-out metrics of its export."""
    return {"run": run, "note": note, "designs": None if designs is None else int(designs), "train_command": train_command,
            "export_command": export_command, "metrics": {k: metrics[k] for k in LINEAGE_METRICS if k in metrics}}


def previous_lineage(path: str | Path) -> list[dict]:
    """The ``lineage`` of the sidecar at ``path``; a sidecar without one is a single stage. ValueError
    naming the file when it is missing or damaged (not a JSON object, a lineage that is no list)."""
    from eco.genome.usage import read_sidecar

    try:
        sidecar = read_sidecar(path)
    except ValueError as err:
        raise ValueError(f"--lineage: {err}; pass the .json next to the --init checkpoint") from None
    if "lineage" in sidecar:
        if not isinstance(sidecar["lineage"], list):
            raise ValueError(f"--lineage {path}: its lineage is a {type(sidecar['lineage']).__name__}, not a list (damaged)")
        return list(sidecar["lineage"])
    return [lineage_stage(Path(sidecar.get("checkpoint", path)).stem, sidecar.get("note", ""), None,
                          sidecar.get("train_command", ""), sidecar.get("export_command", ""), sidecar.get("metrics", {}))]


def _offsets(text: str) -> tuple[float, ...]:
    """``--bone-empty``'s comma-separated offsets (argparse turns the ValueError into a one-line error)."""
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers like 0,0.2,0.4, got {text!r}") from None
    if not values or not all(abs(v) <= 5.0 for v in values):
        raise argparse.ArgumentTypeError(f"expected one or more offsets in [-5, 5] logit units, got {text!r}")
    return values


def _checked(path: str) -> int:
    """Load ``path`` as a VAE (``load_vae``) so a damaged file is refused before anything is written."""
    load_vae(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("genome export", (__doc__ or "").split("\n\n")[0])
    parser.add_argument("source", help="training checkpoint (.pt)")
    parser.add_argument("dest", help="checkpoint to write (.pt; its sidecar gets .json)")
    parser.add_argument("--fp32", action="store_true", help="keep fp32 weights (default: fp16)")
    parser.add_argument("--train-command", default="", help="the exact command that trained SOURCE, for the sidecar")
    parser.add_argument("--note", default="", help="free text for the sidecar (machine, wall time)")
    parser.add_argument("--lineage", help="sidecar (.json) of the stage this one continued (--init): its lineage is kept")
    parser.add_argument("--remeasure-latent", action="store_true",
                        help="measure the latent mean, std and basis afresh (train.latent_basis of SOURCE's config)")
    parser.add_argument("--stats-count", type=int, metavar="COUNT",
                        help="with --remeasure-latent: measure on COUNT designs (default: train.stats_count of SOURCE's config)")
    parser.add_argument("--workers", type=int, default=0, help="processes generating the latent-stats designs (0: this one)")
    parser.add_argument("--calibrate-empty", type=int, default=0, metavar="COUNT",
                        help="fit the empty-class logit offset on COUNT calibration designs (eco.genome.calibrate; 0: keep SOURCE's)")
    parser.add_argument("--calibrate-bone", type=int, default=0, metavar="COUNT",
                        help="then fit the bone-logit offset on COUNT calibration designs (eco.genome.calibrate; 0: keep SOURCE's)")
    parser.add_argument("--bone-random", type=int, default=1000, metavar="N",
                        help="with --calibrate-bone: calibration latents whose valid fraction the offset must keep")
    parser.add_argument("--bone-min-valid", type=float, metavar="F",
                        help="with --calibrate-bone: the random-latent valid fraction to keep (default: the grid's quality bar)")
    parser.add_argument("--bone-empty", type=_offsets, default=(0.0,), metavar="E,E,...",
                        help="with --calibrate-bone: empty-logit offsets searched jointly with the bone offset "
                             "(comma-separated logit units, e.g. 0,0.2,0.4; default: 0 only)")
    parser.add_argument("--bone-min-occupied", type=float, metavar="F",
                        help="with --calibrate-bone: the occupied IoU of the calibration designs to keep (default: the grid's quality bar)")
    parser.add_argument("--count", type=int, default=1000, help="held-out designs of the evaluation")
    cli.add_threads(parser)
    cli.add_device(parser, what="device of the measurements (latent stats, calibrations) and the evaluation")
    args = parser.parse_args(argv)
    if args.calibrate_empty < 0:
        parser.error("--calibrate-empty must be >= 0 (0: no calibration)")
    if args.calibrate_bone < 0 or args.bone_random < 1:
        parser.error("--calibrate-bone must be >= 0 (0: no calibration) and --bone-random >= 1")
    for flag, value in (("--bone-min-valid", args.bone_min_valid), ("--bone-min-occupied", args.bone_min_occupied)):
        if value is not None and not 0.0 <= value <= 1.0:
            parser.error(f"{flag} is a fraction in [0, 1], got {value}")
    if args.stats_count is not None and (args.stats_count < 2 or not args.remeasure_latent):
        parser.error("--stats-count needs --remeasure-latent and at least 2 designs")
    if args.workers < 0:
        parser.error("--workers must be >= 0 (0: generate in this process)")
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        earlier = previous_lineage(args.lineage) if args.lineage else None  # read first: a bad path loses nothing
    except ValueError as err:
        return cli.fail("genome export", err)
    status = cli.guarded("genome export", lambda: _checked(args.source))
    if status:
        return status
    started = time.perf_counter()
    source = export_checkpoint(args.source, args.dest, half=not args.fp32, remeasure_latent=args.remeasure_latent,
                               calibrate=args.calibrate_empty, stats_count=args.stats_count, workers=args.workers,
                               calibrate_bone=args.calibrate_bone, bone_random=args.bone_random, bone_min_valid=args.bone_min_valid,
                               bone_empty=args.bone_empty, bone_min_occupied=args.bone_min_occupied, device=args.device)
    # progress on stderr (stdout is the sidecar): where the time goes, and how far a cut-off run got
    print(f"wrote {args.dest} in {time.perf_counter() - started:.1f} s"
          + (f" (latent stats measured on {source.genome_config.train.stats_count} designs)" if args.remeasure_latent else ""),
          file=sys.stderr, flush=True)
    started = time.perf_counter()
    metrics = evaluate_checkpoint(args.dest, count=args.count, random_count=args.count, device=args.device)
    print(f"evaluated on {args.count} held-out designs and {args.count} random latents in {time.perf_counter() - started:.1f} s",
          file=sys.stderr, flush=True)
    dest = Path(args.dest)
    sidecar = {
        "checkpoint": dest.name,
        "bytes": dest.stat().st_size,
        "weights_dtype": "float32" if args.fp32 else "float16",
        "quality_bar": quality_bar(source.config.grid),
        "metrics": metrics,
        "train_command": args.train_command,
        "export_command": "eco genome export " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])),
        "note": args.note,
    }
    if source.calibration is not None:
        sidecar["calibration"] = source.calibration
    if source.bone_calibration is not None:
        sidecar["bone_calibration"] = source.bone_calibration
    if earlier is not None:
        t = source.genome_config.train
        designs = source.step * (t.batch_size // t.reuse)  # fresh designs; with train.reuse each was presented reuse times on average
        stage = lineage_stage(dest.stem, args.note, designs, args.train_command, sidecar["export_command"], metrics)
        if t.reuse > 1:
            stage["presented"] = source.step * t.batch_size
        sidecar["lineage"] = earlier + [stage]
    dest.with_suffix(".json").write_text(json.dumps(sidecar, indent=1) + "\n")
    print(json.dumps(sidecar, indent=1))
    return 0

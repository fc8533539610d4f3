"""How a VAE's reconstruction IoUs move with offsets on its decoder's logits (a probe, not a fit).

A decoded design is the per-voxel argmax of the logits (labels: 0 empty, 1 tissue, >= 2 bone ids).
Adding ``e`` to the empty logit moves every surface (``eco/genome/calibrate.py`` fits that one);
adding ``b`` to every bone logit moves the bone/tissue boundary. This prints occupied IoU, bone IoU
and bone-id accuracy (on true bone voxels) over a grid of (e, b), on the reconstructions (posterior
means) of the calibration designs (seed ``train.heldout_seed + 2``, never the held-out ones the
quality bar is measured on). ``--random N`` also decodes N random latents (seed 0, the quality
bar's draws) under each offset and prints the fraction that compiles and the two main reasons the
rest do not. docs/benchmarks.md "Decision thresholds" has its figures (docs/log.md the earlier probes).

    python scripts/vae_offset_probe.py eco/assets/vae/grid32.pt 200 [--empty=-0.5,0,0.5] [--bone=-1,0,1] [--random 1000]

About 35 s of decoding per 200 32³ designs on one CPU thread, then about 1 s per grid point (with
``--random 1000``, about a minute more per grid point).
"""

from __future__ import annotations

import argparse

import torch

from eco.genome.calibrate import calibration_designs
from eco.genome.checkpoint import load_vae
from eco.genome.metrics import compile_outcomes, outcome_fractions, random_latents, reconstruction_metrics
from eco.morph.spec import FIRST_BONE


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers like -1,0,0.5, got {text!r}") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("checkpoint", help="a VAE checkpoint or export (.pt)")
    parser.add_argument("count", type=int, help="calibration designs to decode")
    parser.add_argument("--empty", type=_floats, default=[-1.0, -0.5, -0.25, 0.0, 0.25, 0.5],
                        help="empty-logit offsets [logit units], comma-separated")
    parser.add_argument("--bone", type=_floats, default=[-2.0, -1.5, -1.0, -0.75, -0.5, -0.25, 0.0, 0.5, 1.0],
                        help="offsets added to every bone class's logit, comma-separated")
    parser.add_argument("--random", type=int, default=0, help="random latents to decode under each offset (0: none)")
    args = parser.parse_args()
    if args.count < 1 or args.random < 0:
        parser.error(f"count must be at least 1 and --random at least 0, got {args.count} and {args.random}")
    torch.set_num_threads(1)
    vae = load_vae(args.checkpoint)
    designs = calibration_designs(vae, args.count)
    mean, _ = vae.encode(designs, raw=True)
    z = torch.as_tensor(mean)
    with torch.no_grad():
        # the model's own logit_bias is part of decode_logits; the offsets are relative to it
        logits = torch.cat([vae.decode_logits(z[i : i + 16]).float() for i in range(0, args.count, 16)])
    print(f"{args.checkpoint}: {args.count} calibration designs of grid {vae.config.grid}")
    base = vae.logit_bias.clone()
    random_z = random_latents(vae, args.random, 0) if args.random else None
    print("  empty    bone   occupied_iou  bone_iou  bone_id_accuracy"
          + ("  random_valid  rigid_ratio  too_few_joints" if args.random else ""))
    for e in args.empty:
        for b in args.bone:
            offset = torch.zeros(logits.shape[1])
            offset[0] = e
            offset[FIRST_BONE:] = b
            decoded = (logits + offset.view(1, -1, 1, 1, 1)).argmax(1).numpy().astype(designs.dtype)
            m = reconstruction_metrics(designs, decoded)
            row = f"  {e:+6.2f}  {b:+6.2f}   {m['occupied_iou']:.4f}       {m['bone_iou']:.4f}    {m['bone_id_accuracy']:.3f}"
            if random_z is not None:
                vae.logit_bias.copy_(base + offset)  # decode() applies the model's logit_bias
                f = outcome_fractions(compile_outcomes(vae.decode(random_z)), "")
                vae.logit_bias.copy_(base)
                row += f"             {f['valid']:.3f}         {f['invalid_rigid_ratio']:.3f}        {f['invalid_too_few_joints']:.3f}"
            print(row, flush=True)


if __name__ == "__main__":
    main()

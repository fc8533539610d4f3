"""Capacity probe: how well does a VAE config fit a fixed set of designs (scored on that set)?

    python -m eco.genome.probe --config configs/vae/grid16.yaml --designs 256 --steps 2000

The trainer draws fresh designs every step, so its held-out IoU measures generalisation. This
probe trains the same model with the same loss on ``--designs`` fixed synthetic designs and
reports the IoU of their reconstructions (posterior means decoded) as it goes: if it cannot fit
even a small fixed set, the architecture is the limit; if it can, the budget of distinct designs
is. Prints one JSON line per report and returns the curve. Timing only goes in the printout.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import torch

from eco.genome.config import GenomeConfig, load_genome_config
from eco.genome.loss import vae_loss
from eco.genome.metrics import reconstruction_metrics
from eco.genome.model import VAE
from eco.morph import generate_body_plans


def probe(config: GenomeConfig, designs: int = 256, steps: int = 2000, report_every: int = 250,
          seed: int = 5, log=print) -> list[dict[str, float]]:
    """Train ``config.model`` on ``designs`` fixed designs (generator seed ``seed``) for ``steps``
    AdamW steps of ``config.train.batch_size``, constant lr ``config.train.lr``, beta and
    class-weighted CE from ``config.train`` (no warm-ups); report the fit every ``report_every``.

    Returns rows {step, seconds, occupied_iou, bone_iou, voxel_accuracy, kl} (step 0 included).
    """
    t = config.train
    torch.manual_seed(t.seed)
    designs_np = generate_body_plans(designs, grid=config.model.grid, seed=seed)
    data = torch.as_tensor(designs_np).long()
    vae = VAE(config.model)
    opt = torch.optim.AdamW(vae.parameters(), lr=t.lr, weight_decay=t.weight_decay)
    pick = torch.Generator().manual_seed(t.seed)
    rows, start, kl = [], time.perf_counter(), float("nan")

    def report(step: int) -> None:
        m = reconstruction_metrics(designs_np, vae.decode(vae.encode(designs_np)[0]))
        row = {"step": step, "seconds": time.perf_counter() - start, "occupied_iou": m["occupied_iou"],
               "bone_iou": m["bone_iou"], "voxel_accuracy": m["voxel_accuracy"], "kl": kl}
        rows.append(row)
        log(json.dumps(row))

    report(0)
    for step in range(1, steps + 1):
        batch = data[torch.randint(0, designs, (t.batch_size,), generator=pick)]
        logits, mean, logvar = vae(batch, generator=pick)
        out = vae_loss(logits, batch, mean, logvar, t.beta, t.class_weight_floor, t.weighted_ce)
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        torch.nn.utils.clip_grad_norm_(vae.parameters(), t.grad_clip)
        opt.step()
        kl = float(out["kl"].detach())
        if step % report_every == 0 or step == steps:
            report(step)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eco.genome.probe", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", help="YAML overrides of GenomeConfig (configs/vae/*.yaml)")
    parser.add_argument("--designs", type=int, default=256, help="fixed designs to fit (default 256)")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--report-every", type=int, default=250)
    parser.add_argument("--seed", type=int, default=5, help="generator seed of the fixed designs")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides, e.g. train.beta=0.02")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    from eco.config import parse_overrides

    config = load_genome_config(args.config, parse_overrides(args.set))
    probe(config, args.designs, args.steps, args.report_every, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())

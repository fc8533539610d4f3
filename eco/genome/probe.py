"""Capacity probe: how well does a VAE config fit a fixed set of designs (scored on that set)?

    eco genome probe --config configs/vae/grid16.yaml --designs 256 --steps 2000

The trainer draws fresh designs every step, so its held-out IoU measures generalisation. This
probe trains the same model with the same loss on ``--designs`` fixed synthetic designs and
reports the IoU of their reconstructions (posterior means decoded) as it goes: if it cannot fit
even a small fixed set, the architecture is the limit; if it can, the budget of distinct designs
is. Each report also scores as many other designs of the same stream (generator seed + 1), which
the probe never trains on (keys ``heldout_*``): the gap between the two is what fitting a fixed set
does not generalise. ``--init CHECKPOINT`` starts from trained weights (an export or a training
checkpoint of the same model config) instead of a fresh model: whether a trained model can still
fit designs its training has not reached. With ``train.valid_only`` both sets hold only designs
that compile. Prints one JSON line per report and returns the curve. Timing only goes in the
printout.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch

from eco.config import ConfigError, to_dict
from eco.genome.checkpoint import CheckpointError, load_vae
from eco.genome.config import GenomeConfig, load_genome_config
from eco.genome.data import heldout_designs
from eco.genome.loss import vae_loss
from eco.genome.metrics import reconstruction_metrics
from eco.genome.model import VAE


def probe(config: GenomeConfig, designs: int = 256, steps: int = 2000, report_every: int = 250,
          seed: int = 5, log=print, init: str | Path | None = None) -> list[dict[str, float]]:
    """Train ``config.model`` on ``designs`` fixed designs (generator seed ``seed``) for ``steps``
    AdamW steps of ``config.train.batch_size``, constant lr ``config.train.lr``, beta and
    class-weighted CE from ``config.train`` (no warm-ups from a fresh model); report the fit every ``report_every``.
    ``init``: start from that checkpoint's weights (its model config must be ``config.model``);
    the lr then ramps up linearly over ``train.warmup_steps``, because a fresh AdamW's first
    full-size steps knock a trained model off its minimum (at 32³, 10 steps at 3e-4 cost 0.09
    occupied IoU).

    Returns rows {step, seconds, occupied_iou, bone_iou, voxel_accuracy, heldout_occupied_iou,
    heldout_bone_iou, heldout_voxel_accuracy, kl} (step 0 included); ``heldout_*`` score
    ``designs`` designs of seed ``seed + 1``, never trained on.
    """
    t = config.train
    torch.manual_seed(t.seed)
    if init is None:
        vae = VAE(config.model)
    else:
        vae = load_vae(init)
        if vae.genome_config.model != config.model:
            raise ConfigError(
                f"--init {init}: its model config {to_dict(vae.genome_config.model)} differs from the probe's "
                f"{to_dict(config.model)}; pass the --config it was trained with"
            )
        vae.train()
    designs_np = heldout_designs(config.model.grid, designs, seed, t.valid_only)
    others = heldout_designs(config.model.grid, designs, seed + 1, t.valid_only)
    data = torch.as_tensor(designs_np).long()
    opt = torch.optim.AdamW(vae.parameters(), lr=t.lr, weight_decay=t.weight_decay)
    pick = torch.Generator().manual_seed(t.seed)
    rows, start, kl = [], time.perf_counter(), float("nan")

    def report(step: int) -> None:
        vae.eval()
        fit = reconstruction_metrics(designs_np, vae.decode(vae.encode(designs_np)[0]))
        held = reconstruction_metrics(others, vae.decode(vae.encode(others)[0]))
        vae.train()
        row = {"step": step, "seconds": time.perf_counter() - start}
        for prefix, m in (("", fit), ("heldout_", held)):
            row.update({prefix + k: m[k] for k in ("occupied_iou", "bone_iou", "voxel_accuracy")})
        row["kl"] = kl
        rows.append(row)
        log(json.dumps(row))

    report(0)
    for step in range(1, steps + 1):
        if init is not None:
            for group in opt.param_groups:
                group["lr"] = t.lr * min(1.0, step / max(t.warmup_steps, 1))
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
    from eco import cli

    parser = cli.parser("genome probe", __doc__.split("\n\n")[0])
    parser.add_argument("--config", help="YAML overrides of GenomeConfig (configs/vae/*.yaml)")
    parser.add_argument("--designs", type=int, default=256, help="fixed designs to fit")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--report-every", type=int, default=250)
    parser.add_argument("--seed", type=int, default=5, help="generator seed of the fixed designs")
    parser.add_argument("--init", metavar="CHECKPOINT", help="start from these weights (same model config as --config)")
    cli.add_threads(parser)
    cli.add_overrides(parser, "train.beta=0.02")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    from eco.config import parse_overrides

    try:
        config = load_genome_config(args.config, parse_overrides(cli.overrides(args)))
        probe(config, args.designs, args.steps, args.report_every, args.seed, init=args.init)
    except (ConfigError, CheckpointError) as err:
        return cli.fail("genome probe", err)
    return 0

"""What a coarse VAE (``model.resample`` r) can reach at most: the IoU of G³ designs mode-pooled by r
and upsampled back, with no model in between, nearest and trilinear (the coarse model's
upsampling of logits; here of the pooled one-hot).

    python scripts/vae_resample_ceiling.py [--grid 64] [--resample 2] [--count 300] [--seed 0]

Prints one JSON line per upsampling: occupied and bone IoU (pooled over designs) and bone-id accuracy.
"""

from __future__ import annotations

import argparse
import json

import torch
from torch.nn import functional as F

from eco.genome.config import LABEL_COUNT
from eco.genome.metrics import reconstruction_metrics
from eco.genome.model import mode_pool
from eco.morph import generate_body_plans


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grid", type=int, default=64)
    parser.add_argument("--resample", type=int, default=2)
    parser.add_argument("--count", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    designs = generate_body_plans(args.count, args.grid, args.seed)
    for mode in ("nearest", "trilinear"):
        decoded = []
        for start in range(0, len(designs), 16):
            with torch.no_grad():
                pooled = mode_pool(torch.as_tensor(designs[start : start + 16]), args.resample, LABEL_COUNT)
                pooled = F.one_hot(pooled, LABEL_COUNT).permute(0, 4, 1, 2, 3).float()
                kw = {"align_corners": False} if mode == "trilinear" else {}
                decoded.append(F.interpolate(pooled, scale_factor=args.resample, mode=mode, **kw).argmax(1).to(torch.uint8))
        metrics = reconstruction_metrics(designs, torch.cat(decoded).numpy())
        keep = ("occupied_iou", "bone_iou", "bone_id_accuracy")
        print(json.dumps({"grid": args.grid, "resample": args.resample, "count": args.count, "seed": args.seed,
                          "upsampling": mode, **{k: round(metrics[k], 4) for k in keep}}))


if __name__ == "__main__":
    main()

"""``eco bench policy``: forward / forward+backward time of the paper controllers.

Times one PPO-sized pass (policy + critic) over a batch of synthetic robots for 1, 2, 4 and 8
experts, with the sparse voxel branch and the dense U-Net (``--grid`` cells per side; the paper
uses 64, which needs a GPU). The last printed line is one JSON object with the figures [ms].
Options: ``--robots N`` (16), ``--voxels N`` (5000 per robot), ``--grid N`` (16), ``--device``,
``--repeats N`` (3), ``--experts 1,2,4,8`` and ``--pooling sparse,unet`` (the variants to time).
``--deterministic`` times every variant a second time with the deterministic segment ops (the run
config's ``deterministic``, ``eco.policy.segment.set_deterministic``) and prints the cost ratio.
``--unet-dtype float32,bfloat16`` times the U-Net variants with each ``GraphEncoderConfig.unet_dtype``
(default float32). ``--profile N`` prints, per variant, the N device kernels (CUDA) or operators
(CPU) with the most self time in one forward+backward pass (``torch.profiler``).
"""

from __future__ import annotations

from eco import cli

import json
import sys
import time

import torch

from eco.config import replace
from eco.policy.batch import GraphBatch
from eco.policy.config import PAPER_EXPERTS, PolicyConfig
from eco.policy.critic import Critic
from eco.policy.mixture import MixturePolicy
from eco.policy.segment import deterministic_segments
from eco.policy.synthetic import random_robot


def _variant(expert_count: int, pooling: str, grid: int, unet_dtype: str = "float32"):
    config = PolicyConfig.paper(expert_count)
    def encoder(e):
        return replace(e, voxel_pooling=pooling, grid_cells=grid, unet_dtype=unet_dtype)
    return replace(
        config,
        expert=replace(config.expert, encoder=encoder(config.expert.encoder)),
        critic=replace(config.critic, encoder=encoder(config.critic.encoder)),
    )


def _time(fn, device: torch.device, repeats: int) -> float:
    fn()  # warm-up
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return 1000.0 * (time.perf_counter() - start) / repeats


def _profile(fn, device: torch.device, rows: int) -> str:
    """The ``rows`` kernels (CUDA) or operators (CPU) with the most self time in one call of ``fn``."""
    from torch.profiler import ProfilerActivity, profile

    fn()  # warm-up: allocations and autotuning stay out of the table
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
    with profile(activities=activities) as prof:
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
    key = "self_cuda_time_total" if device.type == "cuda" else "self_cpu_time_total"
    return prof.key_averages().table(sort_by=key, row_limit=rows, max_name_column_width=60)


def main(argv: list[str] | None = None) -> int:
    parser = cli.parser("bench policy", __doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=16)
    parser.add_argument("--voxels", type=int, default=5000)
    parser.add_argument("--grid", type=int, default=16)
    parser.add_argument("--device", default="cpu", type=cli.device, metavar="cpu|cuda|cuda:N")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--experts", default=",".join(str(k) for k in PAPER_EXPERTS),
                        help="comma-separated expert counts to time (default: all of the paper's)")
    parser.add_argument("--pooling", default="sparse,unet", help="comma-separated voxel poolings: sparse, unet")
    parser.add_argument("--deterministic", action="store_true",
                        help="also time each variant with the deterministic segment ops; print the cost ratio")
    parser.add_argument("--unet-dtype", default="float32",
                        help="comma-separated U-Net compute dtypes to time: float32, bfloat16 (unet pooling only)")
    parser.add_argument("--profile", type=int, default=0, metavar="N",
                        help="print the N kernels (or operators) with the most self time of one forward+backward")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    experts = [int(k) for k in args.experts.split(",") if k.strip()]
    if not experts or any(k not in PAPER_EXPERTS for k in experts):
        parser.error(f"--experts takes expert counts among {PAPER_EXPERTS}, got {args.experts!r}")
    poolings = [p.strip() for p in args.pooling.split(",") if p.strip()]
    if not poolings or any(p not in ("sparse", "unet") for p in poolings):
        parser.error(f"--pooling takes sparse and/or unet, got {args.pooling!r}")
    dtypes = [d.strip() for d in args.unet_dtype.split(",") if d.strip()]
    if not dtypes or any(d not in ("float32", "bfloat16") for d in dtypes):
        parser.error(f"--unet-dtype takes float32 and/or bfloat16, got {args.unet_dtype!r}")
    if args.profile < 0:
        parser.error(f"--profile takes a number of rows >= 0, got {args.profile}")
    device = torch.device(args.device)
    g = torch.Generator().manual_seed(0)
    robots = [random_robot(g, 3 + r % 6, args.voxels, 512) for r in range(args.robots)]
    batch = GraphBatch.from_robots(robots).to(device)
    figures = {}
    print(f"{args.robots} robots, {args.voxels} voxels each, device {device}; times per pass [ms]")
    forms = (False, True) if args.deterministic else (False,)
    variants = [(p, d) for p in poolings for d in (dtypes if p == "unet" else ["float32"])]
    for pooling, dtype in variants:
        for expert_count in experts:
            torch.manual_seed(0)
            config = _variant(expert_count, pooling, args.grid, dtype)
            policy, critic = MixturePolicy(config).to(device), Critic(config.critic).to(device)

            def forward():
                with torch.no_grad():
                    policy(batch)
                    critic(batch)

            def backward():
                distribution = policy(batch)
                loss = distribution.log_prob(distribution.mode()).sum() + distribution.entropy().sum() + critic(batch).sum()
                loss.backward()

            name = f"{pooling}{'' if pooling == 'sparse' else args.grid}{'' if dtype == 'float32' else '_bf16'}_k{expert_count}"
            figures[name] = {}
            for deterministic in forms:
                prefix = "deterministic_" if deterministic else ""
                with deterministic_segments(deterministic):
                    figures[name][f"{prefix}forward_ms"] = round(_time(forward, device, args.repeats), 2)
                    figures[name][f"{prefix}forward_backward_ms"] = round(_time(backward, device, args.repeats), 2)
            f = figures[name]
            line = f"  {name:12s} forward {f['forward_ms']:9.2f}   forward+backward {f['forward_backward_ms']:9.2f}"
            if args.deterministic:
                f["deterministic_forward_ratio"] = round(f["deterministic_forward_ms"] / f["forward_ms"], 3)
                f["deterministic_forward_backward_ratio"] = round(
                    f["deterministic_forward_backward_ms"] / f["forward_backward_ms"], 3)
                line += (f"   deterministic: forward {f['deterministic_forward_ms']:9.2f} "
                         f"(x{f['deterministic_forward_ratio']:.2f})   forward+backward "
                         f"{f['deterministic_forward_backward_ms']:9.2f} (x{f['deterministic_forward_backward_ratio']:.2f})")
            print(line)
            if args.profile:
                print(_profile(backward, device, args.profile))
    print(json.dumps(figures))
    return 0

"""Does ``deterministic: true`` make the controller reproducible on CUDA, and what does it cost?

For each voxel pooling (sparse, dense U-Net) and each form of the segment ops (default scatters,
deterministic sorted segments) the paper's 4-expert controller + critic runs on one synthetic
batch (``--robots`` robots of ``--voxels`` voxels):

- forward twice (no_grad, same weights): max |difference| of the mixture's per-joint log
  probabilities and of the critic's values between the two passes;
- forward + backward twice: max |difference| of every parameter gradient;
- ``--steps`` Adam steps twice from the same initial weights and the same batch: max |difference|
  of the parameters after them (how far two "identical" training runs drift apart);
- time per forward and per forward + backward [ms] (CUDA-synchronised, median of ``--repeats``).

Each result is one JSON line appended to ``--out`` as soon as it exists (and printed).
Usage: python scripts/gpu/determinism.py --out OUT/determinism.jsonl [--device cuda] (scripts/gpu/check.sh's step determinism)
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository's eco, not an installed one

from eco.config import replace
from eco.policy.batch import GraphBatch
from eco.policy.config import PolicyConfig
from eco.policy.critic import Critic
from eco.policy.mixture import MixturePolicy
from eco.policy.segment import deterministic_segments
from eco.policy.synthetic import random_robot


def _config(pooling: str, grid: int, experts: int):
    config = PolicyConfig.paper(experts)

    def encoder(e):
        return replace(e, voxel_pooling=pooling, grid_cells=grid)

    return replace(config, expert=replace(config.expert, encoder=encoder(config.expert.encoder)),
                   critic=replace(config.critic, encoder=encoder(config.critic.encoder)))


def _models(config, device, state=None):
    torch.manual_seed(0)
    policy, critic = MixturePolicy(config).to(device), Critic(config.critic).to(device)
    if state is not None:
        policy.load_state_dict(state[0])
        critic.load_state_dict(state[1])
    return policy, critic


def _loss(policy, critic, batch):
    distribution = policy(batch)
    return (distribution.log_prob(distribution.mode()).sum() + 0.01 * distribution.entropy().sum()
            + critic(batch).pow(2).mean())


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _timed(fn, device, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        _sync(device)
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(1000.0 * (time.perf_counter() - t0))
    return statistics.median(times)


def _max_diff(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    return max(float((x.float() - y.float()).abs().max()) for x, y in zip(a, b))


def _case(pooling, grid, experts, deterministic, batch, device, args) -> dict:
    config = _config(pooling, grid, experts)
    policy, critic = _models(config, device)
    initial = ({k: v.clone() for k, v in policy.state_dict().items()}, {k: v.clone() for k, v in critic.state_dict().items()})
    with deterministic_segments(deterministic):
        outputs = []
        for _ in range(2):
            with torch.no_grad():
                outputs.append([policy(batch).joint_log_probs, critic(batch)])
        grads = []
        for _ in range(2):
            policy.zero_grad(set_to_none=True)
            critic.zero_grad(set_to_none=True)
            _loss(policy, critic, batch).backward()
            grads.append([p.grad.clone() for m in (policy, critic) for p in m.parameters() if p.grad is not None])
        trained = []
        for _ in range(2):
            p_run, c_run = _models(config, device, initial)
            optimizer = torch.optim.Adam(list(p_run.parameters()) + list(c_run.parameters()), lr=1e-3)
            for _ in range(args.steps):
                optimizer.zero_grad(set_to_none=True)
                _loss(p_run, c_run, batch).backward()
                optimizer.step()
            trained.append([p.detach().clone() for m in (p_run, c_run) for p in m.parameters()])

        def forward():
            with torch.no_grad():
                policy(batch)
                critic(batch)

        def forward_backward():
            policy.zero_grad(set_to_none=True)
            critic.zero_grad(set_to_none=True)
            _loss(policy, critic, batch).backward()

        forward_ms = _timed(forward, device, args.repeats)
        forward_backward_ms = _timed(forward_backward, device, args.repeats)
    return {
        "pooling": pooling, "grid": grid, "experts": experts, "deterministic": deterministic,
        "robots": args.robots, "voxels": args.voxels, "device": str(device),
        "forward_max_abs_diff_log_probs": _max_diff(outputs[0][:1], outputs[1][:1]),
        "forward_max_abs_diff_values": _max_diff(outputs[0][1:], outputs[1][1:]),
        "gradient_max_abs_diff": _max_diff(grads[0], grads[1]),
        "gradient_max_abs": max(float(g.abs().max()) for g in grads[0]),
        f"params_after_{args.steps}_adam_steps_max_abs_diff": _max_diff(trained[0], trained[1]),
        "forward_ms": round(forward_ms, 3), "forward_backward_ms": round(forward_backward_ms, 3),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="JSON lines file the results are appended to")
    p.add_argument("--device", default="cuda")
    p.add_argument("--robots", type=int, default=64)
    p.add_argument("--voxels", type=int, default=5000)
    p.add_argument("--experts", type=int, default=4)
    p.add_argument("--grid", type=int, default=16, help="U-Net cells per side (the paper: 64)")
    p.add_argument("--pooling", default="sparse,unet")
    p.add_argument("--steps", type=int, default=10, help="Adam steps of the drift check")
    p.add_argument("--repeats", type=int, default=10)
    args = p.parse_args(argv)
    device = torch.device(args.device)
    g = torch.Generator().manual_seed(0)
    batch = GraphBatch.from_robots([random_robot(g, 3 + r % 6, args.voxels, 512) for r in range(args.robots)]).to(device)
    with open(args.out, "a") as out:
        for pooling in [s.strip() for s in args.pooling.split(",") if s.strip()]:
            for deterministic in (False, True):
                record = _case(pooling, args.grid, args.experts, deterministic, batch, device, args)
                line = json.dumps(record)
                print(line, flush=True)
                out.write(line + "\n")
                out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())

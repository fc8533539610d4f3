"""Where a rollout synchronises the host with the GPU (the goal: no host synchronisation inside a rollout).

    python scripts/gpu/sync_calls.py --device cuda [--robots 8] [--steps 10]

Builds the embedded default's controller and a population of synthetic 16^3 designs, then runs
one learning rollout (sampled actions, PPO storage) and one evaluation rollout (modes) of
``--steps`` control steps (``eco.run.generation.run_episode``) under
``torch.cuda.set_sync_debug_mode("warn")``. Every synchronising torch call is counted with the
source line (in eco) that made it; the end of an episode (trajectory copies to the host) is
expected to synchronise, the steps are not. Last line: one JSON record. On the CPU it runs the
same rollouts and reports no counts (there is nothing to synchronise with).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--robots", type=int, default=8)
    p.add_argument("--steps", type=int, default=10)
    args = p.parse_args()
    import numpy as np
    import torch

    from eco.env.observe import fixed_voxel_sample
    from eco.policy import Critic, MixturePolicy
    from eco.rl import PPO, RolloutStorage
    from eco.run.config import load_run_config, policy_config
    from eco.run.generation import run_episode, voxel_sample_generator
    from eco.run.progress import quiet_warp
    from eco.sim import build_simulation
    from eco.sim.examples import synthetic_robots

    quiet_warp()
    torch.set_num_threads(1)
    config = load_run_config(None, {"device": args.device, "voxel_samples": 128})
    specs = synthetic_robots(args.robots, config.grid, seed=0, voxel_size=config.voxel_size)
    sim = build_simulation(specs, config.sim, device=args.device)
    sim.reset()
    sample = fixed_voxel_sample(sim, config.voxel_samples, voxel_sample_generator(np.random.default_rng(0)))
    pc = policy_config(config, 16)
    device = torch.device(args.device)
    learner = PPO(MixturePolicy(pc).to(device), Critic(pc.critic).to(device), config.ppo)
    latent = torch.zeros(len(specs), 16, device=device)
    cuda = args.device.startswith("cuda")
    record = {"device": args.device, "robots": len(specs), "steps": args.steps}
    for name, deterministic in (("learning", False), ("evaluation", True)):
        storage = None if deterministic else RolloutStorage()
        run_episode(sim, learner, sample, latent, 2, config, deterministic=deterministic, storage=storage)  # warm-up
        storage = None if deterministic else RolloutStorage()
        sites: collections.Counter = collections.Counter()
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if cuda:
                torch.cuda.set_sync_debug_mode("warn")
            try:
                run_episode(sim, learner, sample, latent, args.steps, config, deterministic=deterministic, storage=storage)
            finally:
                if cuda:
                    torch.cuda.set_sync_debug_mode("default")
        wall = time.perf_counter() - t0
        for w in caught:
            if "synchroniz" not in str(w.message).lower():
                continue
            # the warning's location: the Python line whose torch call synchronised
            sites[f"{Path(w.filename).name}:{w.lineno}"] += 1
        total = sum(sites.values())
        record[name] = {"syncs": total if cuda else None, "syncs_per_step": total / args.steps if cuda else None,
                        "sites": dict(sites.most_common()), "wall_s": wall}
        print(f"{name} rollout, {args.steps} steps: {total if cuda else 'n/a'} synchronising calls "
              f"({wall:.2f} s)", flush=True)
        for site, count in sites.most_common():
            print(f"  {count:5d}  {site}")
    print(json.dumps(record))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``eco bench generation``: the cost of one generation of a run config, phase by phase.

    eco bench generation --config configs/default.yaml --device cpu
    eco bench generation --config configs/paper/upright-moe.yaml --device cuda --synthetic-designs
    eco bench generation --config configs/smoke.yaml episode_seconds=0.5   # key=value overrides

One generation (``eco.run.generation.evaluate_generation``, the function ``eco.run`` calls) of
``population_size + elite_count`` designs (a steady-state generation re-evaluates its elites)
whose latents are drawn from the VAE's latent prior N(mean, std), with a freshly initialised
controller and learner seeded as ``eco.run`` seeds them. No run directory, checkpoint or CMA-ES
step (that costs milliseconds). ``--warmup N`` runs N untimed generations first (kernel loading,
allocator warm-up, the learner's first updates).

``--synthetic-designs`` replaces the VAE decode by valid synthetic body plans of the config's
grid (``eco.morph.generate_body_plans``, the first n that compile at the config's voxel size),
generated before the clock starts: the paper's 64^3 configs can be timed before a 64^3 VAE
exists. The decode phase is then a table look-up; compilation is still timed. The latent size
is the VAE checkpoint's when the file exists, else ``--latent-dim`` (default 512, the
reference VAE's).

Printed: one line per phase, then one JSON record as the last line: ``phases`` (wall seconds
per phase, see ``evaluate_generation``; the rollouts split into ``*_physics`` and
``*_controller``), ``phases_cpu`` (process CPU seconds per phase), ``wall_s`` and ``cpu_s`` (process CPU seconds, all threads: the figure a
shared machine can compare) of the generation, ``designs_per_s``, ``node_substeps_per_s``
(lattice nodes x substeps of the learning and evaluation rollouts over their physics seconds),
peak memory (process RSS on the CPU; torch's and Warp's device high-water marks on CUDA).

On CUDA every phase boundary synchronises the device (``PhaseClock(sync=...)``) so that the
split is exact; ``--no-sync`` leaves the run's asynchrony alone (then only ``wall_s`` and the
phases that end in a host copy are exact).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

#: the reference VAE's latent size (configs/vae/grid64.yaml), used when no checkpoint exists
DEFAULT_LATENT_DIM = 512


def _parser() -> argparse.ArgumentParser:
    from eco import cli

    p = cli.parser("bench generation", __doc__.split("\n\n")[0])
    p.add_argument("--config", default=None, help="run config YAML (None: the embedded configs/default.yaml)")
    cli.add_device(p, default=None, what="cpu, cuda or cuda:N")
    p.add_argument("--seed", type=int, default=None, help="run seed (None: the config's)")
    p.add_argument("--synthetic-designs", action="store_true",
                   help="synthetic body plans of the config's grid instead of VAE-decoded designs")
    p.add_argument("--latent-dim", type=int, default=None,
                   help=f"latent size when the VAE checkpoint is absent (default {DEFAULT_LATENT_DIM}); "
                        "only with --synthetic-designs")
    p.add_argument("--warmup", type=int, default=0, help="untimed generations before the timed one")
    p.add_argument("--no-sync", action="store_true", help="CUDA: no device synchronisation at phase boundaries")
    cli.add_overrides(p, "episode_seconds=2")
    return p


@dataclasses.dataclass
class SyntheticDesigns:
    """A stand-in for the VAE: ``decode(latents)`` returns the first n of ``labels`` (n_max, G, G, G)."""

    labels: np.ndarray
    latent_mean: np.ndarray
    latent_std: np.ndarray

    def decode(self, latents: np.ndarray) -> np.ndarray:
        n = len(latents)
        if n > len(self.labels):
            raise ValueError(f"asked to decode {n} designs, only {len(self.labels)} synthetic ones were prepared")
        return self.labels[:n].copy()


def synthetic_labels(count: int, grid: int, voxel_size: float, seed: int, max_batches: int = 50) -> np.ndarray:
    """The first ``count`` synthetic body plans (G = ``grid``) that compile at ``voxel_size`` [m],
    shape (count, G, G, G) uint8; plans are drawn in batches with seeds ``seed``, ``seed + 1``, ..."""
    from eco.morph.bodyplans import generate_body_plans
    from eco.morph.compiler import compile_robot

    kept: list[np.ndarray] = []
    for batch in range(max_batches):
        for labels in generate_body_plans(max(count, 8), grid, seed=seed + batch):
            if compile_robot(labels, voxel_size=voxel_size):
                kept.append(labels)
                if len(kept) == count:
                    return np.stack(kept)
    raise RuntimeError(f"only {len(kept)} of {count} synthetic {grid}^3 body plans compiled in {max_batches} batches")


def _latent_dim(config, synthetic: bool, asked: int | None) -> tuple[int, object | None]:
    """(latent size, the loaded VAE or None)."""
    from eco.config import ConfigError
    from eco.run.loop import load_run_vae, vae_path

    path = vae_path(config)
    if not synthetic:
        if asked is not None:
            raise ConfigError("--latent-dim is only for --synthetic-designs (a VAE fixes the latent size)")
        vae = load_run_vae(config)
        return int(vae.latent_mean.shape[0]), vae
    if Path(path).is_file():
        vae = load_run_vae(config)
        size = int(vae.latent_mean.shape[0])
        if asked is not None and asked != size:
            raise ConfigError(f"--latent-dim {asked} but the VAE checkpoint {path} has latent size {size}; drop --latent-dim")
        return size, vae
    return asked or DEFAULT_LATENT_DIM, None


def _peak_memory(device: str) -> dict:
    import torch
    import warp as wp

    if device.startswith("cuda"):
        out = {"peak_memory_kind": "device", "peak_torch_mb": torch.cuda.max_memory_allocated() / 2**20}
        try:
            out["peak_warp_mb"] = wp.get_mempool_used_mem_high(device) / 2**20
        except Exception:  # no mempool on this device
            out["peak_warp_mb"] = None
        out["peak_memory_mb"] = out["peak_torch_mb"] + (out["peak_warp_mb"] or 0.0)
        return out
    return {"peak_memory_kind": "rss", "peak_memory_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


class GenerationBench:
    """Everything one timed generation needs, built as ``eco.run.Run`` builds it."""

    def __init__(self, config, synthetic: bool, latent_dim: int | None = None):
        import torch

        from eco.policy import Critic, MixturePolicy
        from eco.rl import PPO
        from eco.run.config import policy_config
        from eco.run.process import prepare_process

        self.config = config
        self.seeds = prepare_process(config)  # as eco.run.Run: device check, torch threads, seeds, global streams
        size, vae = _latent_dim(config, synthetic, latent_dim)
        self.latent_dim = size
        mean, std = (np.zeros(size), np.ones(size)) if vae is None else vae.latent_prior()
        self.design_count = config.evo.population_size + config.evo.elite_count
        if synthetic:
            labels = synthetic_labels(self.design_count, config.grid, config.voxel_size, seed=config.seed)
            self.designs = SyntheticDesigns(labels, mean, std)
        else:
            self.designs = vae
        device = torch.device(config.device)
        self.policy_config = policy_config(config, size)
        self.policy = MixturePolicy(self.policy_config).to(device)
        self.critic = Critic(self.policy_config.critic).to(device)
        self.learner = PPO(self.policy, self.critic, config.ppo, cuda_graphs=config.cuda_graphs)
        self.rng = np.random.default_rng(self.seeds.voxel_samples)
        self.latent_rng = np.random.default_rng(self.seeds.cmaes)
        self.mean, self.std = mean, std

    def latents(self) -> np.ndarray:
        """(n, d) latents from the prior N(mean, std)."""
        return self.mean + self.std * self.latent_rng.standard_normal((self.design_count, self.latent_dim))

    def generation(self, sync: bool) -> dict:
        """One generation; its figures (see the module docstring)."""
        import torch

        from eco.run.clock import PhaseClock
        from eco.run.generation import evaluate_generation

        cuda = self.config.device.startswith("cuda")
        clock = PhaseClock(sync=torch.cuda.synchronize if (cuda and sync) else None)
        latents = self.latents()
        if cuda:
            torch.cuda.synchronize()
            torch.cuda.reset_peak_memory_stats()
        wall0, cpu0 = time.perf_counter(), time.process_time()
        result = evaluate_generation(latents, self.designs, self.learner, self.config, self.rng, clock=clock)
        if cuda:
            torch.cuda.synchronize()
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        phases = result.seconds
        rollouts = self.config.ppo.learning_epochs + 1
        node_substeps = result.simulated_nodes * result.substeps_per_period * self.config.control_steps * rollouts
        physics = phases.get("learn_rollout_physics", 0.0) + phases.get("evaluate_physics", 0.0)
        return {
            "designs": int(len(latents)),
            "compiled": int(sum(r in ("", "diverged") for r in result.reason)),
            "valid": int(result.valid.sum()),
            "nodes": int(result.simulated_nodes),
            "substeps_per_period": int(result.substeps_per_period),
            "phases": {k: round(v, 4) for k, v in sorted(phases.items())},
            "phases_cpu": {k: round(v, 4) for k, v in sorted(clock.cpu_seconds.items())},
            "wall_s": wall,
            "cpu_s": cpu,
            "designs_per_s": len(latents) / wall,
            "node_substeps": int(node_substeps),
            "node_substeps_per_s": node_substeps / physics if physics > 0 else None,
            "cuda_graphs": self.graph_figures(),
            **_peak_memory(self.config.device),
        }

    def graph_figures(self) -> dict | None:
        """Captures so far and any capture failure of the learner's acting CUDA graphs (None: eager)."""
        act = self.learner.act_graphs
        return None if act is None else {"act_captures": act.captures, "act_failed": act.failed}


PHASE_ORDER = ("decode", "compile", "build", "learn_rollout", "learn_rollout_physics", "learn_rollout_controller",
               "learn_update", "evaluate", "evaluate_physics", "evaluate_controller", "record")


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    from eco.config import ConfigError, parse_overrides
    from eco.run.config import load_run_config
    from eco.run.progress import quiet_warp

    quiet_warp()
    try:
        if args.warmup < 0:
            raise ConfigError(f"--warmup must be >= 0, got {args.warmup}")
        if args.latent_dim is not None and args.latent_dim < 1:
            raise ConfigError(f"--latent-dim must be a positive integer, got {args.latent_dim}")
        overrides = parse_overrides(cli.overrides(args))
        if args.device is not None:
            overrides["device"] = args.device
        if args.seed is not None:
            overrides["seed"] = args.seed
        config = load_run_config(args.config, overrides)
        t0 = time.perf_counter()
        bench = GenerationBench(config, args.synthetic_designs, args.latent_dim)
        setup_s = time.perf_counter() - t0
    except (ConfigError, ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"eco.bench generation: {args.config or 'configs/default.yaml (embedded)'} on {config.device}, "
          f"{bench.design_count} designs at {config.grid}^3 ({'synthetic' if args.synthetic_designs else 'VAE-decoded'}), "
          f"{config.ppo.learning_epochs} x ({config.control_steps}-step rollout + PPO) + evaluation; setup {setup_s:.1f} s",
          flush=True)
    for k in range(args.warmup):
        w = bench.generation(sync=not args.no_sync)
        print(f"warm-up generation {k + 1}/{args.warmup}: {w['wall_s']:.2f} s wall, {w['cpu_s']:.2f} s CPU", flush=True)
    figures = bench.generation(sync=not args.no_sync)
    for name in PHASE_ORDER:
        if name in figures["phases"]:
            print(f"  {name:28s}{figures['phases'][name]:10.3f} s wall {figures['phases_cpu'][name]:10.3f} s CPU")
    print(f"  {'generation (wall)':28s}{figures['wall_s']:10.3f} s   CPU {figures['cpu_s']:.3f} s   "
          f"{figures['designs_per_s']:.3g} designs/s   "
          f"{figures['node_substeps_per_s'] or 0:.3e} node-substeps/s   peak {figures['peak_memory_mb']:.0f} MiB "
          f"({figures['peak_memory_kind']})")
    import torch

    record = {
        "benchmark": "generation",
        "config": args.config or "configs/default.yaml",
        "overrides": cli.overrides(args),
        "device": config.device,
        "device_name": torch.cuda.get_device_name() if config.device.startswith("cuda") else platform.processor() or platform.machine(),
        "synthetic_designs": bool(args.synthetic_designs),
        "grid": config.grid,
        "latent_dim": bench.latent_dim,
        "policy_preset": config.policy_preset,
        "control_steps": config.control_steps,
        "learning_epochs": config.ppo.learning_epochs,
        "torch_threads": config.torch_threads,
        "warmup": args.warmup,
        "synced_phases": config.device.startswith("cuda") and not args.no_sync,
        "setup_s": setup_s,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        **figures,
    }
    print(json.dumps(record))
    return 0


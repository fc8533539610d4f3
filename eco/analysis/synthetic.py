"""Synthetic run directories with known answers, in the format ``python -m eco.run`` writes.

For the analysis tests and for trying the report without running evolution: fitness drawn from a
known distribution per generation, latents on a known plane of R^d along a known path, routing
weights from a known Dirichlet, label grids from the demo designs (so they compile), a rollout of
the best design that walks along +x. numpy, PyYAML and eco.morph only.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path
from typing import Callable

import numpy as np

from eco.morph import compile_robot, demo_design, demo_names, design_voxel_size, effective_limb_count, mass_bias_magnitude, revoxelize
from eco.rundata import GenerationRecord, generation_name, write_generation_arrays

__all__ = ["planar_path", "write_sweep", "write_trial"]


def planar_path(generations: int) -> np.ndarray:
    """The known 2D path the synthetic latent means follow, shape (generations, 2): a quarter turn of radius 3."""
    t = np.linspace(0.0, 1.0, generations)
    return np.stack([3.0 * np.cos(0.5 * np.pi * t), 3.0 * np.sin(0.5 * np.pi * t)], axis=1)


def _config(task: str, generations: int, grid: int, voxel_size: float, seed: int, expert_count: int,
            diversity_weight: float, demo: dict | None) -> dict:
    demo = dict(demo or {})
    return {
        "seed": seed,
        "device": "cpu",
        "task": task,
        "generations": generations,
        "grid": grid,
        "voxel_size": voxel_size,
        "policy_preset": f"small-{expert_count}",
        "ppo": {"diversity_weight": diversity_weight},
        "evo": {"population_size": 0, "elite_count": 0},
        "fitness": {"task": task},
        "demo": {
            "name": demo.get("name"),
            "predesign": bool(demo.get("predesign", False)),
            "pretrained_expert": demo.get("pretrained_expert"),
            "alpha": 2.0,
        },
    }


def write_trial(
    path: str | Path,
    *,
    task: str = "flat",
    generations: int = 6,
    population: int = 8,
    latent_dim: int = 16,
    expert_count: int = 4,
    seed: int = 0,
    grid: int = 16,
    fitness_mean: Callable[[int], float] | None = None,
    fitness_sd: float = 0.05,
    invalid_fraction: float = 0.25,
    peak: bool = True,
    routing_concentration: float = 1.0,
    path_fn: Callable[[int], np.ndarray] | None = None,
    plane: np.ndarray | None = None,
    latent_noise: float = 0.05,
    diversity_weight: float = 0.01,
    demo: dict | None = None,
    status: str = "finished",
    rollout_frames: int = 12,
    designs: tuple[str, ...] | None = None,
    low_fraction: float | None = None,
) -> Path:
    """Write one run directory; returns its path.

    Generation g's designs have fitness ~ N(fitness_mean(g), fitness_sd) (``peak_fitness`` when
    ``peak``, else only ``fitness``), a fraction ``invalid_fraction`` invalid (null / NaN); latents
    ``plane.T @ path_fn(g) + N(0, latent_noise)`` per design, where ``plane`` (2, latent_dim) has
    orthonormal rows (default: the first two coordinate axes); routing ~ Dirichlet(concentration)
    of width ``expert_count`` (none when 1). The designs are revoxelized demo bodies, cycling through
    ``designs`` (demo names; default every demo), so their form is known: one name gives designs of that
    demo's limb count and mass bias. ``low_fraction`` f, when given: each record also holds two rollouts'
    d_T and f apart (``rollout_distance`` [peak_fitness, fitness], or [fitness, fitness] without ``peak``: the evaluation rollout last, and
    ``rollout_low_fraction`` f in both; null where invalid), as ``python -m eco.run`` records them, so that a
    fitness recomputed from them (``eco.analysis.claims.bounded_upright_fitness``) is known.
    """
    path = Path(path)
    rng = np.random.default_rng([seed, zlib.crc32(path.parent.name.encode())])
    fitness_mean = fitness_mean or (lambda g: 0.1 + 0.02 * g)
    voxel_size = design_voxel_size(grid)
    path_fn = path_fn or (lambda g: planar_path(generations)[g])
    if plane is None:
        plane = np.zeros((2, latent_dim))
        plane[0, 0] = plane[1, 1] = 1.0
    (path / "generations").mkdir(parents=True, exist_ok=True)
    (path / "rollouts").mkdir(parents=True, exist_ok=True)
    import yaml

    (path / "config.yaml").write_text(yaml.safe_dump(_config(task, generations, grid, voxel_size, seed, expert_count,
                                                             diversity_weight, demo), sort_keys=False))
    (path / "run.json").write_text(json.dumps({"status": status, "task": task, "grid": grid, "voxel_size": voxel_size,
                                               "expert_count": expert_count, "latent_dim": latent_dim}))
    names = tuple(designs) if designs else demo_names()
    history = []
    for g in range(generations):
        n = population
        labels = np.stack([revoxelize(demo_design(names[(g + i) % len(names)], grid), seed=int(rng.integers(1 << 30)))
                           for i in range(n)])
        valid = rng.random(n) >= invalid_fraction
        valid[0] = True
        fit = rng.normal(fitness_mean(g), fitness_sd, n)
        fit = np.where(valid, fit, np.nan)
        latents = (plane.T @ path_fn(g))[None, :] + rng.normal(0.0, latent_noise, (n, latent_dim))
        routing = rng.dirichlet(np.full(expert_count, routing_concentration), n) if expert_count > 1 else np.zeros((n, 0))
        elc = np.full(n, np.nan)
        mass = np.full(n, np.nan)
        specs = [compile_robot(labels[i], voxel_size) if valid[i] else None for i in range(n)]
        for i, spec in enumerate(specs):
            if spec:
                elc[i] = effective_limb_count(spec)
                mass[i] = mass_bias_magnitude(spec)
        best = int(np.nanargmax(fit))
        arrays = dict(
            latents=latents.astype(np.float32), labels=labels, fitness=fit, told_fitness=fit, valid=valid,
            reason=np.asarray(["" if v else "too_few_joints" for v in valid], dtype="U32"),
            is_elite=np.zeros(n, bool), routing=routing.astype(np.float32), effective_limb_count=elc, mass_bias=mass,
            joint_count=np.zeros(n, np.int64),
        )
        record = {
            "generation": g,
            "fitness": [None if not np.isfinite(v) else float(v) for v in fit],
            "valid": valid.tolist(),
            "routing": routing.tolist(),
            "best_index": best,
            "best_fitness": float(np.nanmax(fit)),
            "mean_fitness": float(np.nanmean(fit)),
            "effective_limb_count": float(np.nanmean(elc)),
            "mass_bias": float(np.nanmean(mass)),
            "sigma": float(0.98 ** g),  # CMA-ES's step size, shrinking
        }
        if peak:
            peak_fit = fit + 0.05  # the peak over an episode is at least its final value
            arrays["peak_fitness"] = peak_fit
            record["peak_fitness"] = [None if not np.isfinite(v) else float(v) for v in peak_fit]
        if low_fraction is not None:
            distance = np.stack([fit + 0.05 if peak else fit, fit], axis=1)  # the evaluation rollout last
            low = np.where(valid[:, None], float(low_fraction), np.nan) * np.ones_like(distance)
            arrays.update(rollout_distance=distance, rollout_low_fraction=low)
            record.update(rollout_distance=distance, rollout_low_fraction=low)
        write_generation_arrays(path / "generations" / generation_name(g), **arrays)
        spec = specs[best]
        frames = rollout_frames
        com = np.stack([np.linspace(0, 0.3, frames), np.zeros(frames), np.full(frames, 0.2)], axis=1)
        base = spec.voxel_positions - spec.voxel_positions.mean(axis=0)
        wobble = 0.01 * np.sin(np.linspace(0, 2 * np.pi, frames))[:, None, None]
        offset = (base[None] + wobble * np.array([0.0, 0.0, 1.0])).astype(np.float16)
        write_generation_arrays(path / "rollouts" / generation_name(g), index=np.int64(best), com=com.astype(np.float32),
                                offset=offset, labels=spec.voxel_labels, voxel_coords=spec.voxel_coords,
                                frame_dt=np.float64(0.1))
        history.append(GenerationRecord.new(**record))
    (path / "history.jsonl").write_text("".join(r.to_json_line() + "\n" for r in history))
    return path


def write_sweep(root: str | Path, conditions: dict[str, dict], seeds: int = 3) -> Path:
    """``root/<condition>/seed-<k>/`` trials, each ``write_trial(**conditions[name], seed=k)``, and a sweep.yaml."""
    root = Path(root)
    for name, kwargs in conditions.items():
        for k in range(seeds):
            write_trial(root / name / f"seed-{k}", seed=k, **kwargs)
    import yaml

    (root / "sweep.yaml").write_text(yaml.safe_dump({"conditions": list(conditions), "seeds": seeds}))
    return root

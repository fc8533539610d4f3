"""A small synthetic run directory in the format of ``python -m eco.run`` (for tests and screenshots).

Designs are the demo body plans plus synthetic ones from ``eco.morph.generate_body_plans``;
fitness, routing and latents are random but shaped like a real run's; each generation has a
made-up rollout of its best design (a gait-like wobble of the bones about their joints).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eco.morph import (
    compile_robot,
    demo_design,
    demo_names,
    design_voxel_size,
    effective_limb_count,
    generate_body_plans,
    mass_bias_magnitude,
)
from eco.run.rundir import RunDirectory
from eco.rundata import GenerationRecord


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def fake_rollout(spec, frames: int = 24, frame_dt: float = 0.1) -> dict[str, np.ndarray]:
    """A rollout in ``record_replay``'s format: each child bone swings about its joint, soft voxels follow."""
    rest = spec.voxel_positions
    # rigid transform per bone, composed down the joint tree (joints are breadth-first)
    out = np.zeros((frames, spec.voxel_count, 3))
    soft = spec.voxel_bone < 0
    if soft.any():
        from scipy.spatial import cKDTree

        bones = np.flatnonzero(~soft)
        nearest = bones[cKDTree(rest[bones]).query(rest[soft])[1]]
    for f in range(frames):
        t = f * frame_dt
        rot = {spec.root_bone: np.eye(3)}
        trans = {spec.root_bone: np.array([0.3 * t, 0.0, 0.0])}
        for j in range(spec.joint_count):
            p, c = int(spec.joint_parent[j]), int(spec.joint_child[j])
            local = _rotation(spec.joint_axis[j], 0.5 * np.sin(2 * np.pi * t + j))
            anchor = spec.joint_anchor[j]
            rot[c] = rot[p] @ local
            trans[c] = rot[p] @ (anchor - local @ anchor) + trans[p]
        x = rest.copy()
        for b in range(spec.bone_count):
            mine = spec.voxel_bone == b
            x[mine] = rest[mine] @ rot[b].T + trans[b]
        if soft.any():  # soft tissue: follow the nearest bone voxel's displacement, damped
            x[soft] = rest[soft] + 0.8 * (x[nearest] - rest[nearest])
        out[f] = x
    com = out.mean(axis=1)
    return {
        "com": com.astype(np.float32),
        "offset": (out - com[:, None]).astype(np.float16),
        "labels": spec.voxel_labels,
        "voxel_coords": spec.voxel_coords,
        "frame_dt": np.float64(frame_dt),
    }


def write_demo_run(path: str | Path, *, grid: int = 16, generations: int = 3, population: int = 8,
                   experts: int = 4, latent_dim: int = 64, status: str = "finished", planned: int | None = None,
                   seed: int = 0, rollouts: bool = True) -> RunDirectory:
    """Write a synthetic run directory; returns it. ``population`` includes the demo designs."""
    import yaml

    rng = np.random.default_rng(seed)
    voxel_size = design_voxel_size(grid)
    run = RunDirectory.create(path)
    config = {"task": "flat", "grid": grid, "voxel_size": None, "generations": planned or generations, "seed": seed}
    run.config_path.write_text(yaml.safe_dump(config, sort_keys=False))
    run.write_status(status="running", latent_dim=latent_dim, expert_count=experts, grid=grid,
                     voxel_size=voxel_size, task="flat", started="2026-01-01T00:00:00")
    demos = [demo_design(n, grid) for n in demo_names()]
    for g in range(generations):
        synthetic = generate_body_plans(max(population - len(demos), 0), grid, seed + g)
        labels = np.concatenate([np.stack(demos), synthetic])[:population].astype(np.uint8)
        specs = [compile_robot(lab, voxel_size) for lab in labels]
        n = len(specs)
        valid = np.array([bool(s) for s in specs])
        fitness = np.where(valid, rng.normal(0.1 * (g + 1), 0.05, n), np.nan)
        logits = rng.normal(0, 1.5, (n, experts))
        routing = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
        best = int(np.nanargmax(fitness))
        run.save_generation(
            g,
            latents=rng.normal(0, 1, (n, latent_dim)).astype(np.float32),
            labels=labels,
            fitness=fitness,
            told_fitness=np.where(valid, fitness, -1.0),
            valid=valid,
            reason=np.asarray(["" if s else s.reason.value for s in specs], dtype="U32"),
            is_elite=np.arange(n) >= n - 1,
            routing=routing.astype(np.float32),
            effective_limb_count=np.array([effective_limb_count(s) if s else np.nan for s in specs]),
            mass_bias=np.array([mass_bias_magnitude(s) if s else np.nan for s in specs]),
            joint_count=np.array([s.joint_count if s else 0 for s in specs]),
        )
        if rollouts:
            run.save_rollout(g, index=np.int64(best), **fake_rollout(specs[best]))
        finite = fitness[np.isfinite(fitness)]
        usage = routing.mean(axis=0)
        run.append_history(GenerationRecord.new(
            generation=g,
            best_fitness=float(finite.max()),
            mean_fitness=float(finite.mean()),
            best_index=best,
            valid_fraction=float(valid.mean()),
            effective_limb_count=float(np.nanmean([effective_limb_count(s) for s in specs if s])),
            mass_bias=float(np.nanmean([mass_bias_magnitude(s) for s in specs if s])),
            expert_usage=usage.tolist(),
            gate_entropy=float(-(routing * np.log(routing)).sum(axis=1).mean()),
        ))
    run.write_status(status=status)
    return run

"""``python -m eco.export RUN_DIR --generation N --rank R --out FILE.usd [--animate]``."""

from __future__ import annotations

import argparse
import sys

from eco.viewer.rundata import RunDirectoryError, RunView


def export_design(run_dir: str, generation: int | None, rank: int, out: str, animate: bool = False,
                  collision: bool = True) -> str:
    """Export one design of a run as USD; returns a one-line summary. Raises ValueError / RunDirectoryError."""
    from eco.viewer.usd import design_to_usd

    view = RunView(run_dir)
    if not view.generations:
        raise ValueError(f"{run_dir} holds no generation yet")
    number = view.generations[-1] if generation is None else generation
    if number not in view.generations:
        raise ValueError(f"generation {number} is not on disk; generations available: {view.generations[0]}..{view.generations[-1]}")
    gen = view.generation(number)
    if gen is None:
        raise ValueError("; ".join(view.notes()[-1:]) or f"generation {number} cannot be read")
    ranking = gen.ranking()
    if not ranking:
        raise ValueError(f"generation {number} has no valid design with a finite fitness")
    if not 0 <= rank < len(ranking):
        raise ValueError(f"--rank {rank} is out of range: generation {number} has {len(ranking)} valid designs (ranks 0..{len(ranking) - 1})")
    index = ranking[rank]
    spec = gen.specs()[index]
    if not spec:
        raise ValueError(f"design {index} of generation {number} does not compile ({spec.reason.value}: {spec.detail})")
    rollout = None
    if animate:
        rollout = view.rollout(number)
        if rollout is None:
            raise ValueError(f"--animate: generation {number} has no recorded rollout ({view.dir.rollout_path(number)})")
        recorded = int(rollout.get("index", -1))
        if recorded != index:
            r = gen.rank_of(recorded)
            raise ValueError(f"--animate: the run recorded a rollout only of design {recorded} of generation {number}"
                             f" (rank {r}); export that one with --rank {r}, or leave out --animate")
    path = design_to_usd(spec, out, rollout, collision=collision)
    frames = f", {len(rollout['com'])} animated frames" if rollout is not None else ""
    return (f"wrote {path}: generation {number}, rank {rank} (design {index}, fitness {gen.fitness[index]:.4f}), "
            f"{spec.bone_count} bones, {spec.joint_count} revolute joints{frames}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eco.export", description=(
        "Write one design of a run directory as a USD stage: voxel surface meshes with materials, "
        "bones as UsdPhysics rigid bodies, joints as revolute joints; --animate adds the recorded rollout."))
    parser.add_argument("run_dir", help="run directory written by python -m eco.run")
    parser.add_argument("--generation", type=int, default=None, help="generation number (default: the last on disk)")
    parser.add_argument("--rank", type=int, default=0, help="rank by fitness among valid designs (0 = best)")
    parser.add_argument("--out", required=True, help="output file (.usd, .usda or .usdc)")
    parser.add_argument("--animate", action="store_true", help="add the generation's recorded rollout as time samples")
    parser.add_argument("--no-collision", action="store_true", help="leave out collision shapes on the bone meshes")
    args = parser.parse_args(argv)
    if not args.out.endswith((".usd", ".usda", ".usdc")):
        parser.error(f"--out must end in .usd, .usda or .usdc, got {args.out}")
    try:
        print(export_design(args.run_dir, args.generation, args.rank, args.out, args.animate, not args.no_collision))
    except (RunDirectoryError, ValueError) as err:
        print(f"eco.export: error: {err}", file=sys.stderr)
        return 2
    return 0

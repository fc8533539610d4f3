"""A text summary of a batch of synthetic body plans run through the compiler (used by ``eco.run``)."""

from __future__ import annotations

import collections

import numpy as np

from eco.morph.bodyplans import generate_body_plans
from eco.morph.compiler import compile_robot
from eco.morph.metrics import effective_limb_count, mass_bias_magnitude


def preview_body_plans(count: int, grid: int, seed: int) -> dict[str, float]:
    """Generate ``count`` plans at ``grid``^3, compile them, print one line each and a summary.

    Returns the summary: valid fraction, mean joints, mean N_eff and mean mass bias of valid designs.
    """
    plans = generate_body_plans(count, grid, seed)
    reasons: collections.Counter[str] = collections.Counter()
    joints, limbs, biases = [], [], []
    print(f"{'design':>6} {'voxels':>7} {'result':<22} {'bones':>5} {'joints':>6} {'N_eff':>6} {'bias[vox]':>9}")
    for i, labels in enumerate(plans):
        result = compile_robot(labels)
        voxels = int(np.count_nonzero(labels))
        if not result:
            reasons[result.reason.value] += 1
            print(f"{i:6d} {voxels:7d} {'invalid: ' + result.reason.value:<22}")
            continue
        reasons["valid"] += 1
        n_eff, bias = effective_limb_count(result), mass_bias_magnitude(result)
        joints.append(result.joint_count)
        limbs.append(n_eff)
        biases.append(bias)
        print(f"{i:6d} {voxels:7d} {'valid':<22} {result.bone_count:5d} {result.joint_count:6d} {n_eff:6.2f} {bias:9.2f}")
    summary = {
        "valid_fraction": reasons["valid"] / max(count, 1),
        "mean_joints": float(np.mean(joints)) if joints else float("nan"),
        "mean_effective_limb_count": float(np.mean(limbs)) if limbs else float("nan"),
        "mean_mass_bias": float(np.mean(biases)) if biases else float("nan"),
    }
    print(f"\n{reasons['valid']}/{count} valid; rejected by rule: {dict((k, v) for k, v in reasons.items() if k != 'valid')}")
    print(
        f"valid designs: mean joints {summary['mean_joints']:.2f}, mean effective limb count "
        f"{summary['mean_effective_limb_count']:.2f}, mean mass bias {summary['mean_mass_bias']:.2f} voxels"
    )
    return summary

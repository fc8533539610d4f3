"""Does a pretrained expert walk? Its 10 s rollout on its demo against zero-action and random policies.

``walk_report`` rolls out ``robots`` copies of the demo for ``seconds`` under three controllers:
the expert (each joint's most probable action, as ``eco.run``'s evaluation rollout), zero action
(every target angle 0, the demo's rest pose) and a uniformly random categorical policy (seeded),
and reports per controller the whole-body COM displacement along +x [m] (mean over copies), the
fraction of control steps the torso passes the paper's uprightness test (<u_body, z> >= eta_cos)
and the demo's body length (its extent along x [m]).

The criterion (``WalkCriterion``): the expert's COM moves forward at least ``margin_body_lengths``
body lengths more than the better of the two reference policies, and its torso is upright for at
least ``upright_fraction`` of the steps.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eco.tasks.demo_reward import upright


@dataclasses.dataclass(frozen=True)
class WalkCriterion:
    """What counts as walking (see the module docstring and ``tests/test_demo_expert.py``)."""

    margin_body_lengths: float = 2.0
    """Forward COM displacement over the episode beyond max(zero action, random) [body lengths]."""
    upright_fraction: float = 0.8
    """Least fraction of control steps with the torso upright (eta_cos)."""
    eta_cos: float = 0.9
    """The uprightness test's cosine threshold (the pretraining reward's default)."""


def body_length(spec) -> float:
    """Extent of the body along x [m] (voxel centres' span plus one voxel)."""
    x = spec.voxel_coords[:, 0]
    return float((x.max() - x.min() + 1) * spec.voxel_size)


def _rollout(sim, steps: int, choose) -> tuple[np.ndarray, np.ndarray]:
    """COM (R, T+1, 3) and root pose (R, T+1, 7) of a rollout whose step t applies ``choose(t)``."""
    sim.reset()
    obs, root = sim.obs, sim.layout.root_bone
    com, pose = [obs.robot_com.clone()], [obs.bone_pose[root]]
    for t in range(steps):
        sim.step(choose(t))
        com.append(obs.robot_com.clone())
        pose.append(obs.bone_pose[root])
    return torch.stack(com, 1).double().cpu().numpy(), torch.stack(pose, 1).double().cpu().numpy()


def walk_report(expert_path: str | Path, demo: str, grid: int = 16, robots: int = 2, seconds: float = 10.0,
                seed: int = 0, eta_cos: float = 0.9, voxel_samples: int = 512, device: str = "cpu") -> dict[str, Any]:
    """Roll out the expert, zero action and a random policy; see the module docstring."""
    from eco.env.observe import fixed_voxel_sample, observation_batch
    from eco.morph import compile_robot, demo_design
    from eco.morph.spec import design_voxel_size
    from eco.policy import GraphTransformerExpert, action_angles
    from eco.sim import SimConfig, build_simulation, control_steps

    voxel_size = design_voxel_size(grid)
    spec = compile_robot(demo_design(demo, grid), voxel_size=voxel_size)
    sim = build_simulation([spec] * robots, SimConfig(voxel_size=voxel_size, terrain="flat"), device=device)
    steps = control_steps(seconds, sim.model.config.control_hz)
    joints = int(sim.layout.joint_robot.shape[0])
    expert = GraphTransformerExpert.load(expert_path).to(device).eval()
    sim.reset()
    sample = fixed_voxel_sample(sim, voxel_samples, torch.Generator().manual_seed(seed))
    latent = torch.zeros(robots, 1, device=device)

    @torch.no_grad()
    def expert_action(_t):
        logits = expert(observation_batch(sim, sample, latent))
        return action_angles(logits.argmax(dim=1)).to(sim.actions.device)

    generator = torch.Generator().manual_seed(seed)
    count = expert.config.action_count

    def random_action(_t):
        return action_angles(torch.randint(count, (joints,), generator=generator)).to(sim.actions.device)

    zero = torch.zeros(joints, dtype=torch.float32, device=sim.actions.device)
    report: dict[str, Any] = {"demo": demo, "grid": grid, "seconds": seconds, "robots": robots,
                              "body_length": body_length(spec), "eta_cos": eta_cos}
    for name, choose in (("expert", expert_action), ("zero", lambda _t: zero), ("random", random_action)):
        com, pose = _rollout(sim, steps, choose)
        report[name] = {
            "com_forward": float(np.mean(com[:, -1, 0] - com[:, 0, 0])),
            "upright_fraction": float(upright(torch.from_numpy(pose[:, 1:]), eta_cos).numpy().mean()),
            "frozen": int(sim.obs.robot_frozen.sum()),
        }
    reference = max(report["zero"]["com_forward"], report["random"]["com_forward"])
    report["margin_body_lengths"] = (report["expert"]["com_forward"] - reference) / report["body_length"]
    return report


def walks(report: dict[str, Any], criterion: WalkCriterion = WalkCriterion()) -> bool:
    """Whether a ``walk_report`` meets ``criterion``."""
    return (report["margin_body_lengths"] >= criterion.margin_body_lengths
            and report["expert"]["upright_fraction"] >= criterion.upright_fraction
            and report["expert"]["frozen"] == 0)


def main(argv: list[str] | None = None) -> int:
    """``eco pretrain walk EXPERT --demo NAME``: print the walk report as JSON."""
    import json

    from eco import cli
    from eco.run.progress import quiet_warp

    parser = cli.parser("pretrain walk", "Does a pretrained expert walk? Its rollout on its demo against zero-action and "
                        "random policies (the walk report, as JSON; \"walks\": whether it meets WalkCriterion).")
    parser.add_argument("expert", help="expert file (RUN/expert.pt)")
    parser.add_argument("--demo", required=True, help="the demo it was trained on")
    parser.add_argument("--grid", type=int, default=16)
    parser.add_argument("--robots", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=10.0)
    cli.add_device(parser)
    args = parser.parse_args(argv)
    quiet_warp()
    torch.set_num_threads(1)
    report = walk_report(args.expert, args.demo, args.grid, args.robots, args.seconds, device=args.device)
    report["walks"] = walks(report)
    print(json.dumps(report, indent=1))
    return 0

"""``python -m eco.run.pretrain``: pretrain an expert on a demo body for evo by demo (Appx. B).

The expert learns forward (+x) locomotion of copies of a predesigned demo with the paper's shaped
reward (Eq. 10): r_t = w_move c_move + w_stand c_stand + w_height c_height + w_act c_act with

- c_move = (x_{t+1} - x_t) . d / dt, the torso (root bone) COM velocity along d = +x [m/s];
- c_stand = 1[<u_body, u_world> >= eta_cos], the torso's up axis against the world's;
- c_height = 1[h_t >= h_min], h the torso COM height, h_min = 0.15 m (the paper's default,
  "roughly 0.75 of the starting Z height of the torso CoM": the demos start at 0.20 m), scaled
  with the body when the voxel size is not the run config's 0.64 m / grid;
- c_act = -||a_t - a_{t-1}||^2 over the target angles (0 at t = 0).

Defaults are the paper's selected values (Table 6): gamma 0.99, GAE lambda 0.95, entropy bonus
0.01, w_stand = w_height = 0.005, w_act = 1e-4. The expert's architecture is that of expert 0 of
the run config given with ``--config``, so the saved file plugs into that run's mixture
(``demo.pretrained_expert``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class DemoReward:
    """Weights and thresholds of the pretraining reward."""

    move: float = 1.0
    stand: float = 0.005
    height: float = 0.005
    act: float = 1e-4
    eta_cos: float = 0.9
    """cos of the largest torso tilt still counted as standing (about 26 degrees)."""
    h_min: float = 0.15
    """Lowest torso COM height still counted as standing [m] (the paper's default, 0.75 of the
    demos' 0.20 m start; at 16^3 the bilateral demos start at 0.22 m)."""


def rotate_up(quat_xyzw: np.ndarray) -> np.ndarray:
    """The body's +z axis in the world for quaternions (..., 4) xyzw: shape (..., 3)."""
    x, y, z, w = np.moveaxis(quat_xyzw, -1, 0)
    # third column of the rotation matrix of a unit quaternion
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def demo_rewards(trajectory, weights: DemoReward, period: float, joint_robot: np.ndarray) -> np.ndarray:
    """Per-step rewards (R, T) of Eq. 10 from a ``Trajectory`` (see module docstring)."""
    root = trajectory.root_pose  # (R, T+1, 7)
    move = np.diff(root[:, :, 0], axis=1) / period
    stand = (rotate_up(root[:, 1:, 3:7])[..., 2] >= weights.eta_cos).astype(np.float64)
    height = (root[:, 1:, 2] >= weights.h_min).astype(np.float64)
    actions = trajectory.actions  # (T, J)
    change = np.zeros_like(actions)
    change[1:] = actions[1:] - actions[:-1]
    robot_count = root.shape[0]
    act = -np.stack([np.bincount(joint_robot, weights=c * c, minlength=robot_count) for c in change], axis=1)
    return weights.move * move + weights.stand * stand + weights.height * height + weights.act * act


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("pretrain", (__doc__ or "").splitlines()[0])
    parser.add_argument("--config", help="run config whose expert architecture to train (None: the embedded default)")
    parser.add_argument("--demo", default="quadruped-radial-8dof", help="demo body (eco.morph.demo_names())")
    parser.add_argument("--out", required=True, help="where to save the expert (.pt)")
    cli.add_device(parser, default=None, what="cpu, cuda or cuda:N")
    cli.add_threads(parser)
    parser.add_argument("--robots", type=int, default=8, help="copies of the demo rolled out in parallel")
    parser.add_argument("--iterations", type=int, default=50, help="rollout + PPO update rounds")
    parser.add_argument("--seconds", type=float, default=None, help="episode length [s] (None: the config's)")
    parser.add_argument("--lr", type=float, default=6e-5, help="actor and critic learning rate (the paper: 6e-5)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of every random stream, derived as a run's are (eco.run.config.run_seeds); None: the config's seed")
    cli.add_overrides(parser)
    args = parser.parse_args(argv)

    import torch

    from eco.run.progress import quiet_warp

    quiet_warp()
    from eco.config import ConfigError, parse_overrides
    from eco.morph import compile_robot, demo_design, demo_names
    from eco.policy import Critic, MixturePolicy
    from eco.rl import PPO, RolloutStorage
    from eco.run.config import load_run_config, policy_config, run_seeds
    from eco.run.generation import run_episode, voxel_sample_generator
    from eco.run.loop import check_device, load_run_vae, seed_global_streams
    from eco.run.observe import fixed_voxel_sample
    from eco.sim import build_simulation

    try:
        overrides = parse_overrides(cli.overrides(args))
        if args.device:
            overrides["device"] = args.device
        if args.threads is not None:
            overrides["torch_threads"] = args.threads
        config = load_run_config(args.config, overrides)
        check_device(config.device)
        if args.demo not in demo_names():
            raise ConfigError(f"unknown demo {args.demo!r}; choose one of {', '.join(demo_names())}")
        if args.robots < 1 or args.iterations < 1:
            raise ConfigError(f"--robots and --iterations must be at least 1, got {args.robots} and {args.iterations}")
        latent_dim = int(load_run_vae(config).latent_mean.shape[0])
        seeds = run_seeds(config.seed if args.seed is None else args.seed)
    except cli.refusals() as err:
        return cli.fail("pretrain", err)
    if config.torch_threads > 0:
        torch.set_num_threads(config.torch_threads)
    seed_global_streams(seeds)
    spec = compile_robot(demo_design(args.demo, config.grid), voxel_size=config.resolved_voxel_size)
    assert spec, f"demo {args.demo} does not compile at grid {config.grid}: {spec}"
    run_policy = policy_config(config, latent_dim)
    single = dataclasses.replace(run_policy, expert_count=1)
    device = torch.device(config.device)
    policy, critic = MixturePolicy(single).to(device), Critic(single.critic).to(device)
    ppo_config = dataclasses.replace(config.ppo, gamma=0.99, gae_lambda=0.95, entropy_weight=0.01, diversity_weight=0.0,
                                     actor_lr=args.lr, critic_lr=args.lr, seed=seeds.ppo)
    learner = PPO(policy, critic, ppo_config)
    sim = build_simulation([spec] * args.robots, config.sim, device=config.device)
    sim.reset()
    sample = fixed_voxel_sample(sim, config.voxel_samples, voxel_sample_generator(np.random.default_rng(seeds.voxel_samples)))
    latent = torch.zeros(args.robots, latent_dim, device=device)
    steps = max(1, round((args.seconds or config.episode_seconds) * config.sim.control_hz))
    # the demos are laid out for the voxel size 0.64 m / grid (a 64^3 body of 1 cm voxels); h_min
    # scales with the body under another voxel size
    body_scale = config.resolved_voxel_size * config.grid / 0.64
    weights = DemoReward(h_min=DemoReward.h_min * body_scale)
    joint_robot = sim.layout.joint_robot.cpu().numpy()

    def reward_fn(trajectory, _config):
        return demo_rewards(trajectory, weights, 1.0 / config.sim.control_hz, joint_robot)

    print(f"pretraining an expert on {args.demo} ({spec.joint_count} joints, grid {config.grid}^3): "
          f"{args.robots} copies x {steps} steps x {args.iterations} iterations on {config.device}; "
          f"h_min {weights.h_min:.3f} m", flush=True)
    for iteration in range(args.iterations):
        storage = RolloutStorage()
        trajectory = run_episode(sim, learner, sample, latent, steps, config, False, storage, reward_fn)
        logs = learner.update(storage.finish(None, ppo_config.gamma, ppo_config.gae_lambda))
        reward = reward_fn(trajectory, config).sum(axis=1).mean()
        forward = float(np.mean(trajectory.root_pose[:, -1, 0] - trajectory.root_pose[:, 0, 0]))
        print(f"iteration {iteration + 1:4d}: episode reward {reward:8.3f}, forward {forward:+.3f} m, "
              f"entropy {logs['entropy']:.3f}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    policy.experts[0].save(out)
    print(f"saved the expert to {out}; use it with demo.pretrained_expert={out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

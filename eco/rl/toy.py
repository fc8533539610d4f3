"""A dummy task (no physics) where the right joint action depends only on the latent z.

Robots come from two clusters of latents, z = +-center + noise. Every joint of a cluster-0 robot
should pick action 0 (-1.4 rad), every joint of a cluster-1 robot action 4 (+1.4 rad). The bodies
are redrawn at random every step, so the observation carries no hint of the cluster: only the
gate (which reads z) can tell the clusters apart, and a mixture solves the task only by routing
the clusters to different experts. One step per episode; reward = fraction of correct joints.

``eco toy`` trains a 4-expert mixture on it and prints the progress (a smoke run).
"""

from __future__ import annotations

import dataclasses
import sys

import torch

from eco.policy.batch import GraphBatch
from eco.policy.config import PolicyConfig
from eco.policy.critic import Critic
from eco.policy.mixture import MixturePolicy
from eco.policy.segment import segment_mean
from eco.policy.synthetic import random_robot
from eco.rl.config import PPOConfig
from eco.rl.ppo import PPO
from eco.rl.storage import RolloutStorage

#: Correct action index per cluster.
CLUSTER_ACTIONS = (0, 4)


class LatentMatchingTask:
    """The environment: ``observe()`` -> GraphBatch, ``reward(actions)`` -> (R,)."""

    def __init__(self, robot_count: int, latent_dim: int, seed: int = 0, noise: float = 0.3, bone_range=(3, 5), voxel_range=(10, 30)):
        self.generator = torch.Generator().manual_seed(seed)
        self.robot_count = robot_count
        self.bone_range, self.voxel_range = bone_range, voxel_range
        center = torch.randn(latent_dim, generator=self.generator)
        center = center / center.norm() * 2.0
        self.cluster = torch.arange(robot_count) % 2  # (R,) 0 or 1
        sign = (2 * self.cluster - 1).float().unsqueeze(1)
        self.latent = sign * center + noise * torch.randn(robot_count, latent_dim, generator=self.generator)
        self._batch: GraphBatch | None = None

    def observe(self) -> GraphBatch:
        """New random bodies (random sizes) for the same latents."""
        g = self.generator
        robots = []
        for r in range(self.robot_count):
            bones = int(torch.randint(self.bone_range[0], self.bone_range[1] + 1, (1,), generator=g))
            voxels = int(torch.randint(self.voxel_range[0], self.voxel_range[1] + 1, (1,), generator=g))
            robots.append(random_robot(g, bones, voxels, self.latent.shape[1], latent=self.latent[r]))
        self._batch = GraphBatch.from_robots(robots)
        return self._batch

    def target_actions(self, batch: GraphBatch) -> torch.Tensor:
        """The correct action per joint, (J,)."""
        return torch.tensor(CLUSTER_ACTIONS)[self.cluster[batch.joint_robot]]

    def reward(self, actions: torch.Tensor) -> torch.Tensor:
        """Fraction of each robot's joints that chose the correct action, (R,)."""
        batch = self._batch
        correct = (actions == self.target_actions(batch)).float()
        return segment_mean(correct, batch.joint_robot, batch.robot_count)

    @torch.no_grad()
    def success(self, policy: MixturePolicy) -> float:
        """Expected fraction of correct joints under the policy (mean probability of the right action)."""
        batch = self.observe()
        probs = policy(batch).joint_probs
        return float(probs.gather(1, self.target_actions(batch).unsqueeze(1)).mean())


@dataclasses.dataclass
class ToyResult:
    """Success before and after training, per-update logs and each cluster's mean gate weights (2, K)."""

    initial_success: float
    final_success: float
    logs: list[dict]
    cluster_gate_weights: torch.Tensor


def train_toy(
    policy_config: PolicyConfig,
    ppo_config: PPOConfig,
    updates: int,
    robot_count: int = 32,
    steps_per_rollout: int = 2,
    seed: int = 0,
    policy: MixturePolicy | None = None,
    verbose: bool = False,
) -> tuple[ToyResult, PPO]:
    """Train on the toy task for ``updates`` rollout-and-update rounds; deterministic given ``seed``."""
    torch.manual_seed(seed)
    policy = policy if policy is not None else MixturePolicy(policy_config)
    critic = Critic(policy_config.critic)
    learner = PPO(policy, critic, ppo_config)
    task = LatentMatchingTask(robot_count, policy_config.latent_dim, seed=seed)
    initial = task.success(policy)
    logs = []
    for update in range(updates):
        storage = RolloutStorage()
        for _ in range(steps_per_rollout):
            batch = task.observe()
            step = learner.act(batch)
            storage.add(batch, step.actions, step.log_probs, step.values, task.reward(step.actions), torch.ones(robot_count))
        logs.append(learner.update(storage.finish(None, ppo_config.gamma, ppo_config.gae_lambda)))
        if verbose and (update % 10 == 0 or update == updates - 1):
            usage = " ".join(f"{u:.2f}" for u in logs[-1]["expert_usage"])
            print(f"update {update:4d}  success {task.success(policy):.3f}  entropy {logs[-1]['entropy']:.3f}  usage {usage}")
    with torch.no_grad():
        weights = policy.gate_weights(task.latent)
        cluster_weights = torch.stack([weights[task.cluster == c].mean(dim=0) for c in (0, 1)])
    return ToyResult(initial, task.success(policy), logs, cluster_weights), learner


def toy_configs(expert_count: int = 4, diversity_weight: float = 0.05) -> tuple[PolicyConfig, PPOConfig]:
    """The small controller and the (faster than the paper's) PPO settings used for the toy task."""
    policy_config = PolicyConfig.tiny(expert_count=expert_count, latent_dim=8, width=16)
    ppo_config = PPOConfig(actor_lr=3e-3, critic_lr=3e-3, batch_size=32, steps_per_epoch=8, diversity_weight=diversity_weight, seed=0)
    return policy_config, ppo_config


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("toy", "PPO on the mixture of experts on the toy task of eco.rl.toy (a smoke test that the "
                        "controller learns): prints the success rate before and after, and the gate weights per cluster.")
    parser.add_argument("updates", nargs="?", type=int, default=60, help="PPO updates")
    cli.add_threads(parser, default=1)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.updates < 1:
        parser.error(f"updates must be at least 1, got {args.updates}")
    updates = args.updates
    torch.set_num_threads(args.threads)
    policy_config, ppo_config = toy_configs()
    result, _ = train_toy(policy_config, ppo_config, updates, verbose=True)
    print(f"success {result.initial_success:.3f} -> {result.final_success:.3f}")
    print("mean gate weights per cluster:\n", result.cluster_gate_weights)
    return 0

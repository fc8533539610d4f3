"""Rollout storage for a population: one row per robot-step, per-joint data stored flat.

Robots have different joint counts, so per-joint actions are stored as one flat vector per step
(length J of that step's batch, in the batch's joint order); everything per robot is (R,) per step.
After ``finish`` the rollout is flattened into ``RolloutSamples``: sample n = t * R + r.

Every sample carries a ``valid`` flag: False marks a sample that must not teach the controller (a
robot whose simulation diverged). PPO leaves such samples out of the policy loss, the value loss,
the advantage normalisation and the logged diagnostics (``eco.rl.ppo``). They stay in the storage
so that returns are still computed over a full (steps, robots) grid.
"""

from __future__ import annotations

import dataclasses

import torch

from eco.policy.batch import GraphBatch
from eco.rl.returns import advantages_and_returns


@dataclasses.dataclass(frozen=True)
class RolloutSamples:
    """Flattened rollout (N = steps * robots samples); minibatch it with ``select``.

    ``observations``: a GraphBatch of N robots; ``actions`` (sum of joints,) int64 in its joint
    order; ``log_probs``, ``values``, ``advantages``, ``returns`` (N,); ``latent`` (R, d) the
    generation's latents (for the routing diversity loss).
    """

    observations: GraphBatch
    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    valid: torch.Tensor
    latent: torch.Tensor

    @property
    def sample_count(self) -> int:
        return int(self.log_probs.shape[0])

    @property
    def valid_index(self) -> torch.Tensor:
        """Indices (N_valid,) of the valid samples, in storage order."""
        return torch.nonzero(self.valid).flatten()

    def select(self, index: torch.Tensor) -> "RolloutSamples":
        """The samples ``index`` (M,), observations and per-joint actions sliced together."""
        index = index.to(self.log_probs.device)
        return RolloutSamples(
            observations=self.observations.select(index),
            actions=self.actions[self.observations.joint_rows(index)],
            log_probs=self.log_probs[index],
            values=self.values[index],
            advantages=self.advantages[index],
            returns=self.returns[index],
            valid=self.valid[index],
            latent=self.latent,
        )


class RolloutStorage:
    """Collects a rollout step by step: ``add`` per control step, then ``finish`` to get samples."""

    def __init__(self) -> None:
        self.observations: list[GraphBatch] = []
        self.actions: list[torch.Tensor] = []
        self.log_probs: list[torch.Tensor] = []
        self.values: list[torch.Tensor] = []
        self.rewards: list[torch.Tensor] = []
        self.dones: list[torch.Tensor] = []
        self.valid: list[torch.Tensor] = []

    @property
    def step_count(self) -> int:
        return len(self.rewards)

    @property
    def robot_count(self) -> int:
        return self.observations[0].robot_count if self.observations else 0

    def add(
        self,
        observation: GraphBatch,
        actions: torch.Tensor,
        log_probs: torch.Tensor,
        values: torch.Tensor,
        rewards: torch.Tensor,
        dones: torch.Tensor,
        valid: torch.Tensor | None = None,
    ) -> None:
        """One control step of R robots: ``actions`` (J,), ``log_probs``, ``values``, ``rewards``,
        ``dones`` (R,) (done = the episode ended with this step); ``valid`` (R,) bool, False for a
        robot whose sample must not be learnt from (None: every robot is valid)."""
        robots = observation.robot_count
        if self.observations and robots != self.robot_count:
            raise ValueError(f"every step must hold the same {self.robot_count} robots, got {robots}")
        if actions.shape != (observation.total_joint_count,):
            raise ValueError(f"actions must be (joints,) = ({observation.total_joint_count},), got {tuple(actions.shape)}")
        if valid is None:
            valid = torch.ones(robots, dtype=torch.bool, device=rewards.device)
        for name, value in (("log_probs", log_probs), ("values", values), ("rewards", rewards), ("dones", dones), ("valid", valid)):
            if value.shape != (robots,):
                raise ValueError(f"{name} must be (robots,) = ({robots},), got {tuple(value.shape)}")
        self.observations.append(observation)
        self.actions.append(actions.detach().long())
        self.log_probs.append(log_probs.detach().float())
        self.values.append(values.detach().float())
        self.rewards.append(rewards.detach().float())
        self.dones.append(dones.detach().float())
        self.valid.append(valid.detach().bool())

    def finish(self, last_values: torch.Tensor | None, gamma: float, gae_lambda: float | None) -> RolloutSamples:
        """Advantages and value targets (see ``eco.rl.returns``), flattened into samples.

        ``last_values`` (R,): V of the state after the last step (ignored where it was done);
        None means zeros (every episode ended).
        """
        if not self.rewards:
            raise ValueError("the rollout is empty")
        values = torch.stack(self.values)
        if last_values is None:
            last_values = torch.zeros_like(values[0])
        advantages, returns = advantages_and_returns(
            torch.stack(self.rewards), values, torch.stack(self.dones), last_values.detach().float(), gamma, gae_lambda
        )
        return RolloutSamples(
            observations=GraphBatch.concat(self.observations),
            actions=torch.cat(self.actions),
            log_probs=torch.cat(self.log_probs),
            values=values.reshape(-1),
            advantages=advantages.reshape(-1),
            returns=returns.reshape(-1),
            valid=torch.stack(self.valid).reshape(-1),
            latent=self.observations[0].latent,
        )

    def clear(self) -> None:
        self.__init__()

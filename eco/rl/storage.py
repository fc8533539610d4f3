"""Rollout storage for a population: one row per robot-step, per-joint data stored flat.

Robots have different joint counts, so per-joint actions are stored as one flat vector per step
(length J of that step's batch, in the batch's joint order); everything per robot is (R,) per
step, in buffers preallocated on the device.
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
    """Collects a rollout step by step: ``add`` per control step, then ``finish`` to get samples.

    The per-step tensors live in buffers preallocated on the device of the first step's tensors
    when that step is added: ``capacity`` steps (the episode's length when the caller knows it;
    None: 64, doubled whenever full). ``log_probs``, ``values``, ``rewards``, ``dones`` (float32)
    and ``valid`` (bool) read as (steps, R) views of them. Observations and the per-joint
    ``actions`` (J,) int64 are kept as lists of the steps' tensors (each step's ``GraphBatch`` and
    actions are fresh tensors already, and a step's joint count may differ from another's when
    the batches are not of one population; ``finish`` concatenates them once).
    """

    def __init__(self, capacity: int | None = None) -> None:
        if capacity is not None and int(capacity) < 1:
            raise ValueError(f"capacity must be a positive number of steps (or None), got {capacity}")
        self.capacity = None if capacity is None else int(capacity)
        self.observations: list[GraphBatch] = []
        self.actions: list[torch.Tensor] = []
        self._buffers: dict[str, torch.Tensor] | None = None
        self._count = 0

    @property
    def step_count(self) -> int:
        return self._count

    @property
    def robot_count(self) -> int:
        return self.observations[0].robot_count if self.observations else 0

    def _view(self, name: str) -> torch.Tensor:
        if self._buffers is None:
            raise ValueError("the rollout is empty")
        return self._buffers[name][: self._count]

    log_probs = property(lambda self: self._view("log_probs"), doc="(steps, R) float32 log pi(a | s).")
    values = property(lambda self: self._view("values"), doc="(steps, R) float32 V(s).")
    rewards = property(lambda self: self._view("rewards"), doc="(steps, R) float32 rewards.")
    dones = property(lambda self: self._view("dones"), doc="(steps, R) float32, 1 where the episode ended with the step.")
    valid = property(lambda self: self._view("valid"), doc="(steps, R) bool, False for samples not to learn from.")

    def _allocate(self, robots: int, device: torch.device) -> None:
        rows = self.capacity or 64
        f32 = dict(dtype=torch.float32, device=device)
        self._buffers = {
            "log_probs": torch.empty(rows, robots, **f32), "values": torch.empty(rows, robots, **f32),
            "rewards": torch.empty(rows, robots, **f32), "dones": torch.empty(rows, robots, **f32),
            "valid": torch.empty(rows, robots, dtype=torch.bool, device=device),
        }

    def _grow(self) -> None:
        self._buffers = {k: torch.cat([v, torch.empty_like(v)]) for k, v in self._buffers.items()}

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
        robot whose sample must not be learnt from (None: every robot is valid). Values are
        copied into the buffers (rewards rounded to float32)."""
        robots = observation.robot_count
        if self.observations and robots != self.robot_count:
            raise ValueError(f"every step must hold the same {self.robot_count} robots, got {robots}")
        if actions.shape != (observation.total_joint_count,):
            raise ValueError(f"actions must be (joints,) = ({observation.total_joint_count},), got {tuple(actions.shape)}")
        for name, value in (("log_probs", log_probs), ("values", values), ("rewards", rewards), ("dones", dones)) + (
                (("valid", valid),) if valid is not None else ()):
            if value.shape != (robots,):
                raise ValueError(f"{name} must be (robots,) = ({robots},), got {tuple(value.shape)}")
        if self._buffers is None:
            self._allocate(robots, log_probs.device)
        elif self._count == self._buffers["rewards"].shape[0]:
            self._grow()
        t, b = self._count, self._buffers
        self.observations.append(observation)
        self.actions.append(actions.detach().long())
        b["log_probs"][t] = log_probs.detach()
        b["values"][t] = values.detach()
        b["rewards"][t] = rewards.detach()
        b["dones"][t] = dones.detach()
        if valid is None:
            b["valid"][t] = True
        else:
            b["valid"][t] = valid.detach()
        self._count = t + 1

    def exclude(self, robots: torch.Tensor) -> None:
        """Mark the whole stored episode of ``robots`` ((R,) bool mask) as not to be learnt from:
        ``valid`` False and rewards 0 at every stored step (so that a non-finite reward of a
        diverged robot cannot reach the returns). Stays on the device."""
        if robots.shape != (self.robot_count,):
            raise ValueError(f"robots must be an (R,) = ({self.robot_count},) bool mask, got {tuple(robots.shape)}")
        mask = robots.to(device=self.rewards.device, dtype=torch.bool)
        keep = ~mask
        self.valid.logical_and_(keep)
        self.rewards.masked_fill_(mask.expand_as(self.rewards), 0.0)

    def finish(self, last_values: torch.Tensor | None, gamma: float, gae_lambda: float | None) -> RolloutSamples:
        """Advantages and value targets (see ``eco.rl.returns``), flattened into samples.

        ``last_values`` (R,): V of the state after the last step (ignored where it was done);
        None means zeros (every episode ended).
        """
        if self.step_count == 0:
            raise ValueError("the rollout is empty")
        values = self.values
        if last_values is None:
            last_values = torch.zeros_like(values[0])
        advantages, returns = advantages_and_returns(
            self.rewards, values, self.dones, last_values.detach().float(), gamma, gae_lambda
        )
        return RolloutSamples(
            observations=GraphBatch.concat(self.observations),
            actions=torch.cat(self.actions),
            log_probs=self.log_probs.reshape(-1),
            values=values.reshape(-1),
            advantages=advantages.reshape(-1),
            returns=returns.reshape(-1),
            valid=self.valid.reshape(-1),
            latent=self.observations[0].latent,
        )

    def clear(self) -> None:
        """Forget the stored steps (and the buffers: samples ``finish`` returned are views of them)."""
        self.observations, self.actions = [], []
        self._buffers = None
        self._count = 0

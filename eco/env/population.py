"""A population of robots as one vectorised environment, with rsl_rl's narrow ``VecEnv`` contract.

``env.reset() -> observations`` and ``env.step(actions) -> (observations, rewards, dones, info)``
over R robots simulated together (one ``eco.sim`` Simulation built once per generation from the
population's specs). Observations are the controller's ``GraphBatch`` (``eco.env.observe.
ObservationBuilder``: the graph structure, i.e. edge index and rows per robot, built once when the
environment is made, only the features refreshed per step). ``actions`` are the controller's raw
action indices (``ActStep.actions``, (J,) int64); the environment turns them into target angles
(``eco.policy.action_angles``) itself, so a caller never handles angles.

Every episode is ``steps`` control periods long and all robots start and end together: ``dones``
is True for every robot at the last step, False before. Rewards come from a reward function
(a task's, ``eco.tasks``) called once per step, in torch on the simulation's device. The trajectory
(COM, root pose, low fraction, target angles, rewards) is accumulated in buffers preallocated on
the device; ``trajectory()`` copies it to the host once, after the episode. Inside ``reset`` and
``step`` nothing waits for the device on CUDA (no ``.item()``, ``.cpu()`` or numpy).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from eco.env.observe import ObservationBuilder, VoxelSample
from eco.policy import action_angles
from eco.policy.batch import GraphBatch
from eco.policy.mixture import ACTION_ANGLES
from eco.tasks import RewardFn, StepView

F64 = torch.float64


@dataclasses.dataclass
class Trajectory:
    """What a rollout leaves behind (host arrays): ``com`` (R, T+1, 3) [m] whole-body COM,
    ``root_pose`` (R, T+1, 7) the root bone's COM [m] and xyzw quaternion, ``low_fraction``
    (R, T), ``actions`` (T, J) target angles [rad], ``frozen`` (R,) bool."""

    com: np.ndarray
    root_pose: np.ndarray
    low_fraction: np.ndarray
    actions: np.ndarray
    frozen: np.ndarray
    rewards: np.ndarray | None = None
    """(R, T) float64 per-step rewards of the rollout (``PopulationEnv``'s reward function), None
    where the trajectory was not made by an environment."""
    voxel_frames: list | None = None
    """Only when asked (``PopulationEnv(keep_frames=k)``, ``eco.run.generation.run_episode(keep_frames=k)``):
    the voxel positions (V, 3) [m] of every robot (torch tensors on the simulation's device) at
    steps 0, k, 2k, ..., in ``eco.run.generation.record_replay``'s frame order."""


class PopulationEnv:
    """R robots of one simulation stepped together for episodes of ``steps`` control periods.

    ``sim`` an ``eco.sim`` Simulation (reset by ``reset``); ``sample`` the generation's
    ``VoxelSample``; ``latent`` (R, d) float32 the robots' latents on the simulation's device;
    ``reward_fn`` a ``RewardFn`` (``StepView`` -> (R,) float64), None for no reward (zeros);
    ``keep_frames`` k > 0 also keeps every robot's voxel positions (V, 3) [m] at steps 0, k, 2k,
    ... (``frames``, on the device); ``clock`` (an ``eco.run.clock.PhaseClock``) gets
    ``{phase}_physics`` (reset and the simulator's steps) and ``{phase}_controller`` (building
    observations).
    """

    def __init__(self, sim, sample: VoxelSample, latent: torch.Tensor, steps: int, reward_fn: RewardFn | None = None,
                 keep_frames: int = 0, clock=None, phase: str = "rollout"):
        if int(steps) < 1:
            raise ValueError(f"an episode needs at least one control step, got steps={steps}")
        self.sim, self.steps, self.reward_fn, self.keep_frames = sim, int(steps), reward_fn, int(keep_frames)
        self.clock, self._physics, self._controller = clock, f"{phase}_physics", f"{phase}_controller"
        self.robot_count = int(latent.shape[0])
        self.joint_count = int(sim.layout.joint_robot.shape[0])
        self.device = sim.obs.robot_com.device
        self.root = sim.layout.root_bone.to(self.device, torch.int64)
        self._angle_table = action_angles(torch.arange(len(ACTION_ANGLES))).to(sim.actions.device, torch.float32)
        with self._phase(self._controller):
            self.observe = ObservationBuilder(sim, sample, latent)  # the graph structure, once
        r, t, j, dev = self.robot_count, self.steps, self.joint_count, self.device
        self.com = torch.empty(r, t + 1, 3, dtype=torch.float32, device=dev)
        """(R, T+1, 3) float32 whole-body COM [m] after each step, index 0 at the start."""
        self.root_pose = torch.empty(r, t + 1, 7, dtype=torch.float32, device=dev)
        """(R, T+1, 7) float32 the root bone's COM [m] and xyzw quaternion."""
        self.low_fraction = torch.empty(r, t, dtype=torch.float32, device=dev)
        """(R, T) float32 fraction of voxels below the low height after each step [-]."""
        self.angles = torch.empty(t, j, dtype=torch.float32, device=dev)
        """(T, J) float32 target angles of each step [rad]."""
        self.rewards = torch.empty(r, t, dtype=F64, device=dev)
        """(R, T) float64 reward of each step."""
        self.frames: list[torch.Tensor] | None = None
        self.t = -1  # no episode yet

    def configure(self, phase: str | None = None, keep_frames: int | None = None) -> "PopulationEnv":
        """Settings for the next episodes of this environment (one per generation, its graph structure
        built once): ``phase`` the clock's phase prefix, ``keep_frames`` as in the constructor."""
        if phase is not None:
            self._physics, self._controller = f"{phase}_physics", f"{phase}_controller"
        if keep_frames is not None:
            self.keep_frames = int(keep_frames)
        return self

    def _phase(self, name: str):
        if self.clock is None:
            from contextlib import nullcontext

            return nullcontext()
        return self.clock(name)

    @property
    def step_index(self) -> int:
        """Control steps taken in this episode (0 after ``reset``; -1 before the first reset)."""
        return self.t

    def reset(self) -> GraphBatch:
        """Start an episode: the simulation back at its start pose; returns the observations."""
        obs = self.sim.obs
        with self._phase(self._physics):
            self.sim.reset()
        self.com[:, 0] = obs.robot_com
        self.root_pose[:, 0] = obs.bone_pose[self.root]
        self._com_start = self.com[:, 0].to(F64)
        self.frames = [obs.voxel_position.clone()] if self.keep_frames > 0 else None
        self.t = 0
        with self._phase(self._controller):
            return self.observe()

    def step(self, actions: torch.Tensor) -> tuple[GraphBatch, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Advance one control period with the controller's action indices ``actions`` (J,) int64.

        Returns ``observations`` (the ``GraphBatch`` after the step), ``rewards`` (R,) float64,
        ``dones`` (R,) bool (True at the episode's last step) and ``info``: ``com`` (R, 3) float32
        whole-body COM [m], ``root_pose`` (R, 7) float32 root bone COM [m] and xyzw quaternion,
        ``low_fraction`` (R,) float32 [-], ``frozen`` (R,) bool (the robot's simulation
        diverged; it stays frozen), ``angles`` (J,) float32 the target angles applied [rad].
        All on the simulation's device; the tensors are the environment's (copy what you keep
        past the next ``reset``).
        """
        if self.t < 0:
            raise RuntimeError("call reset() before step()")
        if self.t >= self.steps:
            raise RuntimeError(f"the episode ended after its {self.steps} steps; call reset() to start another")
        if not isinstance(actions, torch.Tensor) or actions.shape != (self.joint_count,) or actions.is_floating_point():
            got = f"{tuple(actions.shape)} {actions.dtype}" if isinstance(actions, torch.Tensor) else type(actions).__name__
            raise ValueError(f"actions must be the controller's action indices, an integer tensor of shape "
                             f"(joints,) = ({self.joint_count},), got {got}")
        t, obs = self.t, self.sim.obs
        angles = self._angle_table[actions]  # action_angles, its table kept on the device
        with self._phase(self._physics):
            self.sim.step(angles)
        self.com[:, t + 1] = obs.robot_com
        self.root_pose[:, t + 1] = obs.bone_pose[self.root]
        self.low_fraction[:, t] = obs.robot_low_fraction
        self.angles[t] = angles
        if self.reward_fn is None:
            self.rewards[:, t] = 0.0
        else:
            view = StepView(
                com_start=self._com_start, com_before=self.com[:, t].to(F64), com_after=self.com[:, t + 1].to(F64),
                root_before=self.root_pose[:, t].to(F64), root_after=self.root_pose[:, t + 1].to(F64),
                low_fraction=self.low_fraction[:, t].to(F64), angles=self.angles[t],
                previous_angles=self.angles[t - 1] if t > 0 else None, step=t,
            )
            self.rewards[:, t] = self.reward_fn(view)
        self.t = t + 1
        if self.frames is not None and self.t % self.keep_frames == 0:
            self.frames.append(obs.voxel_position.clone())
        done = torch.full((self.robot_count,), self.t == self.steps, dtype=torch.bool, device=self.device)
        info = {"com": self.com[:, t + 1], "root_pose": self.root_pose[:, t + 1], "low_fraction": self.low_fraction[:, t],
                "frozen": obs.robot_frozen.to(torch.bool), "angles": self.angles[t]}
        with self._phase(self._controller):
            batch = self.observe()
        return batch, self.rewards[:, t], done, info

    @property
    def frozen(self) -> torch.Tensor:
        """(R,) bool on the device: the robot's simulation diverged during this episode."""
        return self.sim.obs.robot_frozen.to(torch.bool)

    def trajectory(self):
        """The finished episode on the host, one copy per buffer (a ``Trajectory`` with ``rewards``
        (R, T) float64)."""
        if self.t != self.steps:
            raise RuntimeError(f"the episode is not finished ({self.t} of {self.steps} steps)")
        # copies, never views: on the CPU .cpu().numpy() shares the buffers the next episode overwrites
        return Trajectory(
            com=self.com.double().cpu().numpy(),
            root_pose=self.root_pose.double().cpu().numpy(),
            low_fraction=self.low_fraction.double().cpu().numpy(),
            actions=self.angles.cpu().numpy().copy(),
            frozen=self.frozen.cpu().numpy().copy(),
            voxel_frames=self.frames,
            rewards=self.rewards.cpu().numpy().copy(),
        )

"""What a task is (``Task``), what its per-step reward sees (``StepView``), and the registry of tasks.

A task says what the robots are asked to do: the terrain the simulation builds, the motor torque
limit that applies where the config leaves ``sim.torque_limit`` unset, the per-step reward that
PPO learns from (torch, on the simulation's device, one call per control step) and the episode
fitness that evolution ranks designs by (numpy, on the host, once per finished rollout). The run
chooses its task by name (``RunConfig.task``, recorded in ``FitnessConfig.task``) and asks the
registry for it (``get``); a new task is one module that defines a ``Task`` subclass and calls
``register`` with an instance (the built-in ones: ``eco.tasks.flat``, ``upright``, ``potholes``,
``demo``).
"""

from __future__ import annotations

import abc
import dataclasses
from typing import TYPE_CHECKING, Any, Callable, ClassVar

import numpy as np

if TYPE_CHECKING:  # torch is loaded where a reward is made (the task modules stay light: see eco.tasks)
    import torch

    from eco.sim.config import SimConfig
    from eco.tasks.config import FitnessConfig


@dataclasses.dataclass(frozen=True)
class StepView:
    """One control step of R robots as a reward function sees it (all on the simulation's device).

    ``com_start`` (R, 3) the whole-body COM at the episode's start [m]; ``com_before``,
    ``com_after`` (R, 3) before and after the step [m]; ``root_before``, ``root_after`` (R, 7) the
    root bone's COM [m] and xyzw quaternion; ``low_fraction`` (R,) the fraction of voxels below
    the low height after the step [-] (all float64, converted from the simulator's float32);
    ``angles`` (J,) the step's target angles [rad] (float32 from the environment);
    ``previous_angles`` (J,) the previous step's, None at the episode's first step; ``step`` the
    step's index t (0-based).
    """

    com_start: torch.Tensor
    com_before: torch.Tensor
    com_after: torch.Tensor
    root_before: torch.Tensor
    root_after: torch.Tensor
    low_fraction: torch.Tensor
    angles: torch.Tensor
    previous_angles: torch.Tensor | None
    step: int


RewardFn = Callable[[StepView], "torch.Tensor"]
"""A per-step reward: ``StepView`` -> (R,) float64 rewards of the step."""


class Task(abc.ABC):
    """A task: its name, terrain, default torque limit, per-step reward and episode fitness.

    Subclasses set the class attributes and implement ``reward`` and ``episode_fitness``;
    ``register(MyTask())`` makes the task known by its ``name`` (``RunConfig.task``).
    """

    name: ClassVar[str]
    """The registry key: what ``task:`` in a run's config names."""
    title: ClassVar[str]
    """How figures and reports name the task ("Flat Ground")."""
    terrain: ClassVar[str] = "flat"
    """The ground the simulation builds (``SimConfig.terrain``: flat or potholes)."""
    torque_limit: ClassVar[float] = 6.0
    """Motor torque limit [N m] where the config leaves ``sim.torque_limit`` unset (None)."""
    fitness_unit: ClassVar[str] = "m"
    """The unit the episode fitness is printed in ("m"; "" for a dimensionless score)."""

    @abc.abstractmethod
    def reward(self, config: FitnessConfig, sim: Any) -> RewardFn:
        """The per-step reward of an episode of ``sim`` (an ``eco.sim`` Simulation, whose
        ``layout`` and ``config`` a reward may read; rewards that need neither accept None) under
        the settings ``config``: a ``RewardFn``, ``StepView`` -> (R,) float64, in torch on the
        simulation's device."""

    @abc.abstractmethod
    def episode_fitness(self, trajectory: Any, config: FitnessConfig) -> np.ndarray:
        """The fitness (higher is better) of each robot of a finished rollout, shape (...,) float64.

        ``trajectory`` holds host arrays (an ``eco.env.Trajectory`` or any object with these
        attributes): ``com`` (..., T+1, 3) whole-body COM [m], index 0 at the start;
        ``low_fraction`` (..., T) fraction of voxels below the low height [-]; ``rewards``
        (..., T) the per-step rewards of the rollout, or None."""

    def sim_config(self, sim: SimConfig) -> SimConfig:
        """``sim`` with this task's terrain, and its torque limit where ``sim.torque_limit`` is None:
        the config a simulation of this task is built from."""
        torque = sim.torque_limit if sim.torque_limit is not None else self.torque_limit
        return dataclasses.replace(sim, terrain=self.terrain, torque_limit=torque)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


_REGISTRY: dict[str, Task] = {}


class UnknownTaskError(ValueError):
    """A task name that no module registered."""


def register(task: Task) -> Task:
    """Make ``task`` known by its ``name`` (a second task of one name is refused); returns it."""
    if not isinstance(task, Task):
        raise TypeError(f"register takes a Task instance, got {type(task).__name__}")
    known = _REGISTRY.get(task.name)
    if known is not None and known is not task:
        raise ValueError(f"a task named {task.name!r} is already registered ({known!r})")
    _REGISTRY[task.name] = task
    return task


def unregister(name: str) -> None:
    """Forget the task ``name`` (tests that register a task of their own remove it again)."""
    _REGISTRY.pop(name, None)


def names() -> tuple[str, ...]:
    """The registered tasks' names, sorted."""
    return tuple(sorted(_REGISTRY))


def get(name: str) -> Task:
    """The registered task ``name``; an unknown name is refused in one line naming the known ones."""
    task = _REGISTRY.get(name) if isinstance(name, str) else None
    if task is None:
        raise UnknownTaskError(f"unknown task {name!r}; registered tasks: {', '.join(names())}")
    return task

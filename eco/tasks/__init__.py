"""Tasks as plug-ins: each one a ``Task`` (terrain, default torque limit, per-step reward in torch,
episode fitness) registered by name; ``get(name)`` is what the environment, the run and the
analysis ask.

Built in: ``flat`` (Flat Ground), ``upright`` (Upright Locomotion), ``potholes`` (Potholes), which
share the progress reward and final-distance fitness of ``eco.tasks.locomotion``, and ``demo`` (the
pretraining reward of evo by demo, Eq. 10). A new task is one module: a ``Task`` subclass and
``register(MyTask())``. ``FitnessConfig`` holds the settings of the locomotion tasks.

Importing ``eco.tasks`` loads numpy but not torch: the task modules (names, titles, terrains,
fitness) stay light for readers such as ``eco.analysis``; the torch rewards (``eco.tasks.progress``,
``eco.tasks.demo_reward``, on ``eco.tasks.exact``) are imported where a task makes its reward.
"""

from eco.tasks.base import RewardFn, StepView, Task, UnknownTaskError, get, names, register, unregister
from eco.tasks.config import FitnessConfig

# the built-in tasks register themselves on import
from eco.tasks import demo, flat, potholes, upright  # noqa: E402,F401  (isort: skip)

__all__ = [
    "FitnessConfig", "RewardFn", "StepView", "Task", "UnknownTaskError", "get", "names", "register", "unregister",
]

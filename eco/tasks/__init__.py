"""Tasks: the names of the tasks and the settings of their reward and fitness (``FitnessConfig``)."""

from eco.tasks.config import TASKS, FitnessConfig

__all__ = ["TASKS", "FitnessConfig"]

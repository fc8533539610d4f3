"""The population environment (rsl_rl's narrow ``VecEnv`` contract); its per-step rewards are the
tasks' (``eco.tasks``: ``StepView`` -> (R,) float64, in torch on the simulation's device)."""

from eco.env.population import PopulationEnv, Trajectory
from eco.tasks import RewardFn, StepView

__all__ = ["PopulationEnv", "RewardFn", "StepView", "Trajectory"]

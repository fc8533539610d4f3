"""The population environment (rsl_rl's narrow ``VecEnv`` contract) and its per-step rewards in torch."""

from eco.env.population import PopulationEnv, Trajectory
from eco.env.rewards import DemoReward, RewardFn, StepView, TaskReward

__all__ = ["DemoReward", "PopulationEnv", "RewardFn", "StepView", "TaskReward", "Trajectory"]

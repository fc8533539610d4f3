"""Evolution over latent genotypes: CMA-ES with elite re-evaluation, fitness, evo-by-demo scores."""

from eco.evo.cmaes import LatentSearch, LatentSearchConfig
from eco.evo.fitness import (
    augmented_fitness,
    episode_fitness,
    peak_fitness,
    step_rewards,
)

__all__ = [
    "LatentSearch",
    "LatentSearchConfig",
    "augmented_fitness",
    "episode_fitness",
    "peak_fitness",
    "step_rewards",
]

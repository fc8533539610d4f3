"""Evolution over latent genotypes: CMA-ES with elite re-evaluation, peak and evo-by-demo fitness."""

from eco.evo.cmaes import LatentSearch, LatentSearchConfig
from eco.evo.fitness import augmented_fitness, peak_fitness

__all__ = ["LatentSearch", "LatentSearchConfig", "augmented_fitness", "peak_fitness"]

"""CMA-ES over latent genotypes z (pycma), with re-evaluated elites.

The search distribution starts at the VAE's latent mean (or a demo prior, Eq. 8) with
per-dimension standard deviations from the VAE's encoded synthetic designs, sigma0 = 1, and box
bounds mean +- 6 std. Each generation evaluates the ``population_size`` new samples plus the
``elite_count`` best designs of the previous generation (re-evaluated, not cloned). CMA-ES is told
only its own samples: the elites are there so that good designs stay in the population the
controller trains on, not to bias the distribution update.

What each design's fitness is (``fitness_signal``): ``peak``, the best task fitness the design
reached in any rollout of its generation (the ``learning_epochs`` learning rollouts and the
evaluation rollout), which is what the paper's fitness curves average ("the peak fitness achieved
by each design"); or ``evaluation``, the fitness of the one deterministic rollout after learning
(Eq. 2's F under theta_{e+n}). The loop (``eco.run.generation``) computes both and tells the chosen
one; this class only ranks what it is told.

pycma minimises, eco maximises fitness: ``tell`` negates. Invalid designs (fitness NaN) are told
as the worst value of their generation minus 1, which keeps CMA-ES's rank-based update correct.
"""

from __future__ import annotations

import dataclasses
import pickle
import warnings
from typing import Literal

import numpy as np

with warnings.catch_warnings():
    # pycma warns when matplotlib is missing; plotting is not used here
    warnings.simplefilter("ignore")
    import cma


@dataclasses.dataclass(frozen=True)
class LatentSearchConfig:
    """Settings of the latent CMA-ES."""

    population_size: int = 64
    """New samples per generation (the paper: 64)."""
    elite_count: int = 4
    """Best designs of the previous generation re-evaluated alongside (the paper: 4, no clones)."""
    sigma0: float = 1.0
    """Initial step size, in units of the per-dimension latent std."""
    bound_stds: float = 6.0
    """Box bounds at mean +- bound_stds * std per dimension."""
    fitness_signal: Literal["peak", "evaluation"] = "peak"
    """What CMA-ES (and the elite choice) is told per design: ``peak`` (the paper's) the maximum of
    its task fitness over the generation's rollouts (learning rollouts and evaluation rollout),
    ``evaluation`` the task fitness of the deterministic evaluation rollout alone. A design that
    diverged in the evaluation rollout is invalid under both; one that diverged only in learning
    rollouts has as peak the maximum over the rollouts it survived. Under evo by demo the chosen
    signal is the F of F * c^alpha (Eq. 9)."""


class LatentSearch:
    """Ask/tell CMA-ES over z in R^d, shape conventions (n, d)."""

    def __init__(self, mean: np.ndarray, std: np.ndarray, config: LatentSearchConfig, seed: int):
        """``seed`` a non-negative integer; pycma is given ``seed % (2**32 - 1) + 1`` (in pycma's
        range, and never 0, which pycma reads as "seed from the clock"; for seeds below 2^32 - 1 that is
        ``seed + 1``)."""
        mean = np.asarray(mean, dtype=np.float64).ravel()
        std = np.asarray(std, dtype=np.float64).ravel()
        if mean.shape != std.shape:
            raise ValueError(f"latent mean and std differ in size: {mean.shape} vs {std.shape}")
        if not np.all(np.isfinite(mean)) or not np.all(np.isfinite(std)) or np.any(std <= 0):
            raise ValueError("latent mean must be finite and latent std finite and positive")
        if config.population_size < 2:
            raise ValueError(f"population_size must be at least 2, got {config.population_size}")
        self.config = config
        self.mean0 = mean
        self.std0 = std
        options = {
            "CMA_stds": std,
            "bounds": [mean - config.bound_stds * std, mean + config.bound_stds * std],
            "popsize": config.population_size,
            # pycma seeds numpy's global generator with this; the run saves and restores that
            # state around every ask so that resume reproduces the same samples
            "seed": int(seed) % (2**32 - 1) + 1,
            "verbose": -9,
        }
        saved = np.random.get_state()
        try:
            self._es = cma.CMAEvolutionStrategy(mean, config.sigma0, options)
            self._es = pickle.loads(pickle.dumps(self._es))
            self._rng_state = np.random.get_state()
        finally:
            np.random.set_state(saved)
        self._pending: np.ndarray | None = None
        self.elite_latents = np.zeros((0, mean.size))
        self.elite_fitness = np.zeros(0)

    @property
    def dimension(self) -> int:
        return int(self.mean0.size)

    @property
    def sigma(self) -> float:
        return float(self._es.sigma)

    @property
    def generation(self) -> int:
        """Number of completed tells."""
        return int(self._es.countiter)

    @property
    def mean(self) -> np.ndarray:
        """Current distribution mean, shape (d,)."""
        return np.asarray(self._es.mean, dtype=np.float64).copy()

    def ask(self) -> tuple[np.ndarray, np.ndarray]:
        """New samples (population_size, d) and the elites to re-evaluate (<= elite_count, d)."""
        if self._pending is not None:
            return self._pending.copy(), self.elite_latents.copy()
        saved = np.random.get_state()
        np.random.set_state(self._rng_state)
        try:
            samples = np.asarray(self._es.ask(), dtype=np.float64)
        finally:
            self._rng_state = np.random.get_state()
            np.random.set_state(saved)
        self._pending = samples
        return samples.copy(), self.elite_latents.copy()

    def tell(self, sample_fitness: np.ndarray, elite_fitness: np.ndarray | None = None) -> None:
        """Report fitness (higher is better; NaN = invalid) of the last ``ask``'s samples and elites.

        Only the samples update CMA-ES. The next elites are the ``elite_count`` best of samples and
        re-evaluated elites together.
        """
        if self._pending is None:
            raise RuntimeError("tell() without a pending ask()")
        samples = self._pending
        sample_fitness = np.asarray(sample_fitness, dtype=np.float64).ravel()
        if sample_fitness.shape[0] != samples.shape[0]:
            raise ValueError(f"got {sample_fitness.shape[0]} fitness values for {samples.shape[0]} samples")
        elite_fitness = np.zeros(0) if elite_fitness is None else np.asarray(elite_fitness, dtype=np.float64).ravel()
        if elite_fitness.shape[0] != self.elite_latents.shape[0]:
            raise ValueError(f"got {elite_fitness.shape[0]} elite fitness values for {self.elite_latents.shape[0]} elites")
        finite = sample_fitness[np.isfinite(sample_fitness)]
        worst = (finite.min() - 1.0) if finite.size else -1.0
        told = np.where(np.isfinite(sample_fitness), sample_fitness, worst)
        saved = np.random.get_state()
        np.random.set_state(self._rng_state)
        try:
            self._es.tell(list(samples), list(-told))
        finally:
            self._rng_state = np.random.get_state()
            np.random.set_state(saved)
        # pycma does not survive pickling bit for bit (an unpickled copy samples differently from
        # the live object), so the live object goes through the same round trip as a resumed one
        self._es = pickle.loads(pickle.dumps(self._es))
        self._pending = None
        pool = np.concatenate([samples, self.elite_latents])
        pool_fitness = np.concatenate([sample_fitness, elite_fitness])
        valid = np.flatnonzero(np.isfinite(pool_fitness))
        # stable sort: ties keep the order samples-then-elites
        best = valid[np.argsort(-pool_fitness[valid], kind="stable")][: self.config.elite_count]
        self.elite_latents = pool[best].copy()
        self.elite_fitness = pool_fitness[best].copy()

    def state_dict(self) -> dict:
        """Everything needed to continue the search bit for bit."""
        return {
            "config": dataclasses.asdict(self.config),
            "es": pickle.dumps(self._es),
            "rng_state": self._rng_state,
            "pending": self._pending,
            "elite_latents": self.elite_latents,
            "elite_fitness": self.elite_fitness,
            "mean0": self.mean0,
            "std0": self.std0,
        }

    @classmethod
    def from_state_dict(cls, state: dict) -> "LatentSearch":
        config = LatentSearchConfig(**state["config"])
        search = cls.__new__(cls)
        search.config = config
        search.mean0 = np.asarray(state["mean0"])
        search.std0 = np.asarray(state["std0"])
        search._es = pickle.loads(state["es"])
        search._rng_state = state["rng_state"]
        search._pending = state["pending"]
        search.elite_latents = np.asarray(state["elite_latents"])
        search.elite_fitness = np.asarray(state["elite_fitness"])
        return search

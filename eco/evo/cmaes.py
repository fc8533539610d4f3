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

import copy
import dataclasses
import warnings
from typing import Any, Literal

import numpy as np

from eco.config import AT_LEAST_2, NON_NEGATIVE, POSITIVE, check_fields, checked, invariant
from eco.evo import cma_state

with warnings.catch_warnings():
    # pycma warns when matplotlib is missing; plotting is not used here
    warnings.simplefilter("ignore")
    import cma


@dataclasses.dataclass(frozen=True)
class LatentSearchConfig:
    """Settings of the latent CMA-ES."""

    population_size: int = invariant(64, AT_LEAST_2)
    """New samples per generation (the paper: 64)."""
    elite_count: int = checked(4, NON_NEGATIVE)
    """Best designs of the previous generation re-evaluated alongside (the paper: 4, no clones)."""
    sigma0: float = checked(1.0, POSITIVE)
    """Initial step size, in units of the per-dimension latent std."""
    bound_stds: float = checked(6.0, POSITIVE)
    """Box bounds at mean +- bound_stds * std per dimension."""
    fitness_signal: Literal["peak", "evaluation"] = "peak"
    """What CMA-ES (and the elite choice) is told per design: ``peak`` (the paper's) the maximum of
    its task fitness over the generation's rollouts (learning rollouts and evaluation rollout),
    ``evaluation`` the task fitness of the deterministic evaluation rollout alone. A design that
    diverged in the evaluation rollout is invalid under both; one that diverged only in learning
    rollouts has as peak the maximum over the rollouts it survived. Under evo by demo the chosen
    signal is the F of F * c^alpha (Eq. 9)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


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
        self.config = config
        self.mean0 = mean
        self.std0 = std
        self.seed = int(seed)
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
            # the sampler draws from its own generator (started at the seeded state), so that no
            # other draw from numpy's global generator changes the samples
            cma_state.own_generator(self._es)
            self._rng_state = np.random.get_state()
        finally:
            np.random.set_state(saved)
        self._pending: np.ndarray | None = None
        self.elite_latents = np.zeros((0, mean.size))
        self.elite_fitness = np.zeros(0)
        self._snapshot = cma_state.capture(self._es)  # the state before the pending ask
        self._snapshot_rng = self._rng_state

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
        self._pending = None
        self._snapshot = cma_state.capture(self._es)
        self._snapshot_rng = self._rng_state
        pool = np.concatenate([samples, self.elite_latents])
        pool_fitness = np.concatenate([sample_fitness, elite_fitness])
        valid = np.flatnonzero(np.isfinite(pool_fitness))
        # stable sort: ties keep the order samples-then-elites
        best = valid[np.argsort(-pool_fitness[valid], kind="stable")][: self.config.elite_count]
        self.elite_latents = pool[best].copy()
        self.elite_fitness = pool_fitness[best].copy()

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue the search bit for bit, as plain numbers and arrays
        (``eco.statefile`` stores it; no pickle). A pending ask is stored as the state before it
        (replayed by ``from_state_dict``) and its samples (checked against the replay)."""
        return {
            "config": dataclasses.asdict(self.config),
            "seed": self.seed,
            "es": copy.deepcopy(self._snapshot),
            "rng_state": self._snapshot_rng,
            "pending": None if self._pending is None else self._pending.copy(),
            "elite_latents": self.elite_latents.copy(),
            "elite_fitness": self.elite_fitness.copy(),
            "mean0": self.mean0.copy(),
            "std0": self.std0.copy(),
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> "LatentSearch":
        """The search ``state_dict`` describes: pycma rebuilt from options and plain state
        (``eco.evo.cma_state``); ``ValueError`` when the state is malformed or inconsistent."""
        try:
            config = LatentSearchConfig(**state["config"])
            search = cls(state["mean0"], state["std0"], config, seed=int(state["seed"]))
            cma_state.rebuild(search._es, state["es"])
            search._snapshot = cma_state.capture(search._es)
            rng = state["rng_state"]
            np.random.RandomState().set_state(rng)  # refuses a malformed generator state
            search._rng_state = search._snapshot_rng = rng
            elites = np.asarray(state["elite_latents"], dtype=np.float64).reshape(-1, search.dimension)
            fitness = np.asarray(state["elite_fitness"], dtype=np.float64).ravel()
        except (KeyError, TypeError, AttributeError) as err:
            raise ValueError(f"CMA-ES state is malformed ({type(err).__name__}: {err})") from None
        if len(elites) != len(fitness) or len(elites) > config.elite_count:
            raise ValueError(f"CMA-ES state has {len(elites)} elites and {len(fitness)} elite fitness values (elite_count {config.elite_count})")
        search.elite_latents, search.elite_fitness = elites, fitness
        if state.get("pending") is not None:
            samples, _ = search.ask()
            if not np.array_equal(samples, np.asarray(state["pending"])):
                raise ValueError("CMA-ES state's pending samples differ from a replay of its ask(): the state is inconsistent")
        return search

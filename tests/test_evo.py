"""CMA-ES wrapper and fitness functions against closed forms and hand-made trajectories."""

from types import SimpleNamespace

import numpy as np
import pytest

from eco import tasks
from eco.evo import LatentSearch, LatentSearchConfig, augmented_fitness
from eco.tasks import FitnessConfig
from reference_rewards import package_step_rewards as step_rewards


def sphere_fitness(x, centre):
    return -np.sum((x - centre) ** 2, axis=1)


def test_cma_es_converges_on_a_sphere():
    d = 8
    centre = np.linspace(-1, 1, d)
    search = LatentSearch(np.zeros(d), np.full(d, 0.5), LatentSearchConfig(population_size=16, elite_count=2), seed=0)
    start = None
    for _ in range(120):
        samples, elites = search.ask()
        f = sphere_fitness(samples, centre)
        start = f.max() if start is None else start
        search.tell(f, sphere_fitness(elites, centre) if len(elites) else None)
    assert np.linalg.norm(search.mean - centre) < 1e-3
    assert -sphere_fitness(search.elite_latents[:1], centre)[0] < 1e-6 < -start


def test_elites_are_reevaluated_and_not_told():
    d = 4
    search = LatentSearch(np.zeros(d), np.ones(d), LatentSearchConfig(population_size=6, elite_count=2), seed=1)
    samples, elites = search.ask()
    assert elites.shape == (0, d)
    fitness = np.array([1.0, 5.0, np.nan, 3.0, 0.0, 2.0])
    search.tell(fitness)
    assert np.array_equal(search.elite_latents, samples[[1, 3]])
    # a twin search told the same samples without any elite bookkeeping has the same state
    twin = LatentSearch(np.zeros(d), np.ones(d), LatentSearchConfig(population_size=6, elite_count=0), seed=1)
    twin.ask()
    twin.tell(fitness)
    samples2, elites2 = search.ask()
    assert np.array_equal(elites2, samples[[1, 3]])
    # the elites re-evaluate worse this time: the next elites come from both pools
    search.tell(np.full(6, 0.5), elite_fitness=np.array([0.1, 4.0]))
    twin_samples, _ = twin.ask()
    twin.tell(np.full(6, 0.5))
    assert np.array_equal(samples2, twin_samples), "elites never enter CMA-ES's update"
    assert np.allclose(search.mean, twin.mean)
    assert np.array_equal(search.elite_latents[0], samples[3]) and search.elite_fitness[0] == 4.0


def test_bounds_and_invalid_inputs():
    d = 3
    std = np.array([0.1, 1.0, 10.0])
    search = LatentSearch(np.ones(d), std, LatentSearchConfig(population_size=200, sigma0=20.0), seed=2)
    samples, _ = search.ask()
    assert np.all(np.abs(samples - 1.0) <= 6 * std + 1e-9)
    with pytest.raises(ValueError, match="fitness values"):
        search.tell(np.zeros(3))
    with pytest.raises(ValueError, match="positive"):
        LatentSearch(np.zeros(2), np.array([1.0, 0.0]), LatentSearchConfig(), seed=0)


def test_state_round_trip_continues_identically():
    d = 5
    a = LatentSearch(np.zeros(d), np.ones(d), LatentSearchConfig(population_size=8), seed=4)
    for _ in range(3):
        s, e = a.ask()
        a.tell(sphere_fitness(s, 1.0), sphere_fitness(e, 1.0) if len(e) else None)
    a.ask()
    b = LatentSearch.from_state_dict(a.state_dict())
    np.random.seed(123)  # unrelated global draws must not change the search
    np.random.rand(10)
    for search in (a, b):
        s, e = search.ask()
        search.tell(sphere_fitness(s, 1.0), sphere_fitness(e, 1.0))
    sa, _ = a.ask()
    sb, _ = b.ask()
    assert np.array_equal(sa, sb)


def episode_fitness(com, config, low_fraction=None):
    """The registered task's episode fitness of a COM trajectory (..., T+1, 3) [m]."""
    return tasks.get(config.task).episode_fitness(SimpleNamespace(com=com, low_fraction=low_fraction, rewards=None), config)


def line(steps, dx, z=0.2):
    """COM moving dx per step along x: shape (steps + 1, 3)."""
    t = np.arange(steps + 1)[:, None]
    return np.concatenate([t * dx, np.zeros_like(t, float), np.full_like(t, z, float)], axis=1)


def test_rewards_and_fitness_on_hand_made_trajectories():
    cfg = FitnessConfig(task="flat", voxel_size=0.01)
    com = line(4, 0.02)  # 2 voxels per step
    assert np.allclose(step_rewards(com, cfg), [2.0, 2.0, 2.0, 2.0])
    assert episode_fitness(com, cfg) == pytest.approx(0.08)
    # moving back toward the start is floored at -0.1; standing still costs -10
    back = np.array([[0, 0, 0.2], [0.05, 0, 0.2], [0.03, 0, 0.2], [0.03, 0.0005, 0.2]])
    assert np.allclose(step_rewards(back, cfg), [5.0, -0.1, -10.0])
    assert episode_fitness(back, cfg) == pytest.approx(np.hypot(0.03, 0.0005))
    # vertical motion is not progress, but it is motion
    hop = np.array([[0, 0, 0.2], [0, 0, 0.25]])
    assert np.allclose(step_rewards(hop, cfg), [0.0])


def test_upright_fitness_forms():
    com = line(4, 0.02)
    low = np.full(4, 0.1)
    cont = FitnessConfig(task="upright")
    ref = FitnessConfig(task="upright", upright_fitness="reference")
    assert np.allclose(step_rewards(com, cont, low), [1.9] * 4)
    assert episode_fitness(com, cont, low) == pytest.approx(0.08 * 0.25 / 0.35)
    assert episode_fitness(com, ref, low) == pytest.approx(0.08 / 0.1)
    # continuity at 0.25 (the reference jumps there by a factor of 4)
    below, above = np.full(4, 0.25 - 1e-9), np.full(4, 0.25 + 1e-9)
    assert episode_fitness(com, cont, below) == pytest.approx(episode_fitness(com, cont, above), rel=1e-6)
    assert episode_fitness(com, ref, below) / episode_fitness(com, ref, above) == pytest.approx(4.0, rel=1e-6)
    with pytest.raises(ValueError, match="low-voxel"):
        episode_fitness(com, cont)


def test_batched_population_and_augmented_fitness():
    coms = np.stack([line(3, 0.01), line(3, 0.03)])
    cfg = FitnessConfig()
    assert np.allclose(episode_fitness(coms, cfg), [0.03, 0.09])
    assert np.allclose(augmented_fitness([0.03, 0.09], [1.0, 0.5]), [0.03, 0.0225])

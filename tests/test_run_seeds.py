"""One run seed seeds every random stream: different seeds give different streams, the same seed
the same ones, checked on the objects a Run builds (not by re-deriving the seeds here)."""

import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from eco.config import ConfigError
from eco.policy.observe import sample_voxels
from eco.run.config import load_run_config, run_seeds
from eco.run.generation import voxel_sample_generator
from eco.run.loop import Run

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.yaml"
DEMO = {"name": "quadruped-radial-8dof", "predesign": True, "prior_count": 4}


def start(tmp_path, name, seed, **overrides):
    return Run.start(load_run_config(SMOKE, {"seed": seed, **overrides}), tmp_path / name)


def streams(run):
    """What every stream of a freshly built run gives first."""
    # the global generators first: nothing else may draw from them before
    drawn = {
        "torch_global": torch.rand(8),
        "python_global": [random.random() for _ in range(4)],
        "numpy_global": np.random.random(4),
    }
    samples, _ = run.search.ask()
    drawn.update(
        ppo_generator_state=run.learner.generator.get_state(),
        ppo_action_sample=torch.randint(0, 5, (16,), generator=run.learner.generator),
        cmaes_first_ask=samples,
        voxel_sample=sample_voxels(torch.tensor([300, 200, 150]), 64, voxel_sample_generator(run.rng)),
        policy_initial_weights=torch.cat([p.detach().flatten() for p in run.policy.parameters()]),
    )
    return drawn


def same(a, b):
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    return np.array_equal(np.asarray(a), np.asarray(b))


def test_every_stream_differs_between_seeds_and_repeats_for_the_same_seed(tmp_path):
    seeds = (0, 1, 7)
    drawn = {s: streams(start(tmp_path, f"s{s}", s)) for s in seeds}
    again = streams(start(tmp_path, "s7-again", 7))
    for name in again:
        for i, a in enumerate(seeds):
            for b in seeds[i + 1:]:
                assert not same(drawn[a][name], drawn[b][name]), f"{name}: seeds {a} and {b} give the same stream"
        assert same(drawn[7][name], again[name]), f"{name}: the same seed gave another stream"


def test_the_demo_prior_follows_the_seed(tmp_path):
    means = {s: start(tmp_path, f"d{s}", s, demo=DEMO).search.mean0 for s in (0, 1)}
    assert not np.array_equal(means[0], means[1])
    assert np.array_equal(start(tmp_path, "d1-again", 1, demo=DEMO).search.mean0, means[1])


def test_ppo_seed_follows_seed_and_is_written_to_the_resolved_config(tmp_path):
    run = start(tmp_path, "r", 7)
    assert run.config.ppo.seed == run_seeds(7).ppo != load_run_config(SMOKE, {"seed": 0}).ppo.seed
    written = yaml.safe_load((tmp_path / "r" / "config.yaml").read_text())
    assert written["seed"] == 7 and written["ppo"]["seed"] == run.config.ppo.seed
    # the resolved config reads back (resume), and a ppo.seed that agrees with seed is accepted
    run.dir.release()  # as when its process ends: one run directory, one writer
    assert Run.resume(tmp_path / "r").config == run.config
    assert load_run_config(SMOKE, {"seed": 7, "ppo": {"seed": run.config.ppo.seed}}) == run.config


@pytest.mark.parametrize("overrides", [{"seed": 7, "ppo": {"seed": 0}}, {"ppo": {"seed": 0}}, {"seed": 2, "ppo": {"seed": 5}}])
def test_a_ppo_seed_that_disagrees_with_seed_is_refused(overrides):
    with pytest.raises(ConfigError, match=r"ppo.seed = \d+ is set, but the key that decides it is seed"):
        load_run_config(SMOKE, overrides)


def test_a_resolved_config_whose_seed_was_edited_is_refused(tmp_path):
    start(tmp_path, "r", 3).dir.release()
    path = tmp_path / "r" / "config.yaml"
    data = yaml.safe_load(path.read_text())
    data["seed"] = 4
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="decides it is seed"):
        Run.resume(tmp_path / "r")


def test_the_cli_refuses_ppo_seed(tmp_path):
    out = tmp_path / "never"
    result = subprocess.run([sys.executable, "-m", "eco.run", "--config", str(SMOKE), "--out", str(out), "--seed", "7",
                             "ppo.seed=0"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 2 and "the key that decides it is seed" in result.stderr
    assert not out.exists()


def test_run_seeds_are_distinct_per_stream_and_refuse_negative_seeds():
    seeds = run_seeds(0)
    values = list(vars(seeds).values())
    assert len(set(values)) == len(values), "two streams of one run share a seed"
    assert 0 <= seeds.cmaes < 2**32 and 0 <= seeds.numpy < 2**32 and 0 <= seeds.ppo < 2**63 and 0 <= seeds.torch < 2**63
    assert run_seeds(5) == run_seeds(5) != run_seeds(6)
    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigError, match="non-negative integer"):
            run_seeds(bad)

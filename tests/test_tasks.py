"""``eco.tasks``: the registry, the built-in tasks' settings, and a new task added in this file
(one class, one ``register``) that a run then uses by name for a whole generation."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from eco import tasks
from eco.config import ConfigError
from eco.run.config import load_run_config
from eco.run.loop import Run
from eco.rundata import parse_history_line
from eco.sim import SimConfig
from eco.tasks import FitnessConfig, StepView, Task

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.yaml"


# ---- the registry ----------------------------------------------------------------------------
def test_the_built_in_tasks_are_registered_with_the_references_terrain_and_motors():
    assert tasks.names() == ("demo", "flat", "potholes", "upright")
    settings = {name: (tasks.get(name).terrain, tasks.get(name).torque_limit, tasks.get(name).title) for name in tasks.names()}
    assert settings == {
        "flat": ("flat", 6.0, "Flat Ground"),
        "upright": ("flat", 6.0, "Upright Locomotion"),
        "potholes": ("potholes", 10.0, "Potholes"),  # the reference's stronger motors on potholes
        "demo": ("flat", 6.0, "Demo reward"),
    }
    assert all(tasks.get(name).name == name for name in tasks.names())
    # fitness in metres (a distance), but the demo task's return, which has no unit
    assert {name: tasks.get(name).fitness_unit for name in tasks.names()} == {
        "flat": "m", "upright": "m", "potholes": "m", "demo": ""}


def test_importing_the_registry_loads_no_torch_and_no_higher_layer():
    # the analysis reads titles from the registry without paying for torch; rewards load it when made
    code = ("import json, sys; import eco.tasks; eco.tasks.get('upright').title; "
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    loaded = set(json.loads(out.stdout.splitlines()[-1]))
    for name in ("torch", "warp", "eco.sim", "eco.policy", "eco.env", "eco.evo", "eco.run"):
        assert not any(m == name or m.startswith(name + ".") for m in loaded), name


def test_an_unknown_name_is_refused_in_one_line_naming_the_registered_tasks():
    with pytest.raises(tasks.UnknownTaskError) as caught:
        tasks.get("walk")
    message = str(caught.value)
    assert message == "unknown task 'walk'; registered tasks: demo, flat, potholes, upright"
    with pytest.raises(ConfigError, match=r"^task: unknown task 'walk'; registered tasks: demo, flat, potholes, upright$"):
        load_run_config(SMOKE, {"task": "walk"})


def test_a_second_task_of_one_name_is_refused():
    class Another(Task):
        name, title = "flat", "Another flat"

        def reward(self, config, sim):
            return lambda view: torch.zeros(view.com_after.shape[0], dtype=torch.float64)

        def episode_fitness(self, trajectory, config):
            return np.zeros(np.shape(trajectory.com)[:-2])

    with pytest.raises(ValueError, match="a task named 'flat' is already registered"):
        tasks.register(Another())
    with pytest.raises(TypeError, match="Task instance"):
        tasks.register(Another)
    assert type(tasks.get("flat")).__name__ == "Flat"


def test_the_task_decides_terrain_and_a_torque_limit_left_unset():
    potholes = tasks.get("potholes")
    built = potholes.sim_config(SimConfig())
    assert (built.terrain, built.effective_torque_limit()) == ("potholes", 10.0)
    assert potholes.sim_config(SimConfig(torque_limit=3.0)).effective_torque_limit() == 3.0  # a set limit stays
    assert tasks.get("flat").sim_config(SimConfig(terrain="potholes")).terrain == "flat"
    assert SimConfig(terrain="potholes").effective_torque_limit() == 6.0  # no task: DEFAULT_TORQUE_LIMIT
    # a run records the derived terrain and leaves the limit unset (None: the task's), as before
    config = load_run_config(SMOKE, {"task": "potholes"})
    assert (config.sim.terrain, config.sim.torque_limit, config.fitness.task) == ("potholes", None, "potholes")


def test_the_demo_tasks_fitness_is_the_episode_return():
    rewards = np.array([[0.5, 0.25, -0.125], [1.0, 2.0, 4.0]])
    trajectory = SimpleNamespace(com=np.zeros((2, 4, 3)), low_fraction=np.zeros((2, 3)), rewards=rewards)
    assert tasks.get("demo").episode_fitness(trajectory, FitnessConfig(task="demo")).tolist() == [0.625, 7.0]
    with pytest.raises(ValueError, match="needs its rewards"):
        tasks.get("demo").episode_fitness(SimpleNamespace(rewards=None), None)


# ---- a new task: this class and its registration are all it takes ------------------------------
class Sideways(Task):
    """Walk along +y: the reward is the COM's y progress per step in voxels, the fitness the final
    y displacement [m]; 4 N m motors on flat ground. Records what the run asked of it."""

    name = "test-sideways"
    title = "Sideways"
    terrain = "flat"
    torque_limit = 4.0

    def __init__(self):
        self.torque_limits: list[float] = []
        self.reward_steps = 0
        self.fitness_values: list[np.ndarray] = []

    def reward(self, config: FitnessConfig, sim):
        self.torque_limits.append(sim.model.config.effective_torque_limit())

        def step_reward(view: StepView) -> torch.Tensor:
            self.reward_steps += 1
            return (view.com_after[:, 1] - view.com_before[:, 1]) / config.voxel_size

        return step_reward

    def episode_fitness(self, trajectory, config: FitnessConfig) -> np.ndarray:
        com = np.asarray(trajectory.com, dtype=np.float64)
        fitness = com[..., -1, 1] - com[..., 0, 1]
        self.fitness_values.append(fitness)
        return fitness


@pytest.fixture
def sideways():
    task = tasks.register(Sideways())
    yield task
    tasks.unregister(task.name)


def test_a_task_defined_here_runs_a_generation_by_name(tmp_path, sideways):
    config = load_run_config(SMOKE, {"task": "test-sideways", "generations": 1})
    assert (config.task, config.fitness.task, config.sim.terrain) == ("test-sideways", "test-sideways", "flat")
    run = Run.start(config, tmp_path / "sideways")
    run.step()
    record = parse_history_line((run.dir.path / "history.jsonl").read_text().splitlines()[0])
    rollouts = config.ppo.learning_epochs + 1  # the learning rollouts and the evaluation rollout
    steps = config.control_steps
    # the simulation was built with the task's motors, the reward called once per step of every rollout
    assert sideways.torque_limits == [4.0]
    valid_robots = sum(r in ("", "diverged") for r in record["reason"])
    assert sideways.reward_steps == rollouts * steps and valid_robots > 0
    # every rollout's fitness is the task's: the y displacement its episode_fitness returned
    assert len(sideways.fitness_values) == rollouts
    ours = np.sort(np.concatenate(sideways.fitness_values))
    stored = np.array([[np.nan if v is None else v for v in row] for row in record["rollout_fitness"]])
    assert np.array_equal(np.sort(stored[np.isfinite(stored)]), ours[np.isfinite(ours)])
    assert not np.allclose(ours, 0.0), "the robots moved along y"

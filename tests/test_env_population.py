"""``eco.env``: the population environment's contract, the tasks' torch rewards (``eco.tasks``)
against their numpy references (``reference_rewards``, bit for bit), and a rollout through it
against the rollout loop it replaced (same trajectory, same PPO samples, bit for bit on the CPU)."""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np
import pytest
import torch

from eco import tasks
from eco.env import PopulationEnv, StepView, Trajectory
from eco.env.observe import ObservationBuilder, fixed_voxel_sample
from eco.policy import Critic, MixturePolicy, PolicyConfig, action_angles
from eco.rl import PPO, PPOConfig, RolloutStorage
from eco.run.generation import population_env, run_episode, store_rollout
from eco.sim import SimConfig, build_simulation
from eco.sim.examples import synthetic_robots
from eco.tasks import FitnessConfig
from eco.tasks.config import DemoRewardConfig as DemoWeights
from eco.tasks.demo_reward import DemoReward
from reference_rewards import demo_components, demo_rewards, step_rewards

torch.set_num_threads(1)

ROBOTS, STEPS, LATENT = 3, 4, 5


# ------------------------------------------------------------------------------ rewards


def views(com, low, root=None, angles=None):
    """``StepView``s of a trajectory: ``com`` (R, T+1, 3), ``low`` (R, T) float32 numpy."""
    com64, low64 = torch.as_tensor(com).double(), torch.as_tensor(low).double()
    root64 = None if root is None else torch.as_tensor(root).double()
    steps = low.shape[1]
    for t in range(steps):
        yield StepView(
            com_start=com64[:, 0], com_before=com64[:, t], com_after=com64[:, t + 1],
            root_before=None if root is None else root64[:, t], root_after=None if root is None else root64[:, t + 1],
            low_fraction=low64[:, t], angles=None if angles is None else torch.as_tensor(angles[t]),
            previous_angles=None if angles is None or t == 0 else torch.as_tensor(angles[t - 1]), step=t,
        )


def TaskReward(config):
    """The registered task's per-step reward under ``config`` (these rewards read no simulation)."""
    return tasks.get(config.task).reward(config, None)


def torch_rewards(reward, *args):
    return torch.stack([reward(v) for v in views(*args)], dim=1).numpy()


def random_walk(rng, robots, steps):
    """float32 COM walks with still steps (< 1 mm), steps back and bouncing in place mixed in."""
    step = rng.normal(0, 0.01, (robots, steps, 3)) * rng.choice([1e-3, 0.05, 1.0, 3.0], (robots, steps, 1))
    com = np.concatenate([rng.normal(0, 0.1, (robots, 1, 3)), step], axis=1).cumsum(axis=1)
    return com.astype(np.float32), rng.uniform(0, 1, (robots, steps)).astype(np.float32)


@pytest.mark.parametrize("task", ["flat", "upright", "potholes"])
@pytest.mark.parametrize("measure", ["displacement", "progress"])
def test_task_reward_equals_numpy_step_rewards_bit_for_bit(task, measure):
    rng = np.random.default_rng(zlib.crc32(f"{task}/{measure}".encode()))  # the same data in every process
    config = FitnessConfig(task=task, still_measure=measure, voxel_size=0.03)
    com, low = random_walk(rng, 64, 50)
    ours = torch_rewards(TaskReward(config), com, low)
    reference = step_rewards(com.astype(np.float64), config, low.astype(np.float64))
    assert ours.dtype == np.float64 and ours.shape == reference.shape == (64, 50)
    # every branch is exercised, so a wrong one cannot hide
    assert (reference == config.still_penalty - (low if task == "upright" else 0)).any()
    assert np.array_equal(ours, reference)


def test_exact_sqrt_is_correctly_rounded():
    from eco.tasks.exact import exact_sqrt, norm_rows

    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, 200_000) * 10.0 ** rng.integers(-60, 20, 200_000)
    x[:6] = [0.0, 1.0, 4.0, 0.25, 2.0, 1e-12]
    assert np.array_equal(exact_sqrt(torch.as_tensor(x)).numpy(), np.sqrt(x))
    assert exact_sqrt(torch.tensor([0.0, 4.0, 2.25], dtype=torch.float64)).tolist() == [0.0, 2.0, 1.5]
    v = rng.normal(size=(50_000, 3))
    assert np.array_equal(norm_rows(torch.as_tensor(v)).numpy(), np.linalg.norm(v, axis=-1))
    assert norm_rows(torch.tensor([[3.0, 4.0], [0.0, 0.0]], dtype=torch.float64)).tolist() == [5.0, 0.0]


def test_task_reward_hand_computed():
    # robot 0 walks +x 2 voxels a step; robot 1 stands; robot 2 steps back 1 voxel; robot 3 bounces in z
    v = 0.01
    com = np.zeros((4, 3, 3), np.float32)
    com[0, :, 0] = [0.0, 0.02, 0.04]
    com[2, :, 0] = [0.05, 0.05, 0.04]
    com[2, 0, 0] = 0.0  # first step: 5 voxels out, second step 1 voxel back
    com[3, :, 2] = [0.10, 0.12, 0.10]
    low = np.array([[0.5, 0.25]] * 4, np.float32)
    flat = torch_rewards(TaskReward(FitnessConfig(voxel_size=v)), com, low)
    np.testing.assert_allclose(flat[0], [2.0, 2.0], rtol=1e-6)
    assert flat[1].tolist() == [-10.0, -10.0]
    np.testing.assert_allclose(flat[2], [5.0, -0.1], rtol=1e-5)  # the floor holds a step back
    assert flat[3].tolist() == [0.0, 0.0]  # displacement: bouncing moves, earning its zero progress
    progress = torch_rewards(TaskReward(FitnessConfig(voxel_size=v, still_measure="progress")), com, low)
    assert progress[3].tolist() == [-10.0, -10.0]  # progress: bouncing in place is still
    upright = torch_rewards(TaskReward(FitnessConfig(voxel_size=v, task="upright")), com, low)
    np.testing.assert_allclose(upright[0], [1.5, 1.75], rtol=1e-6)
    assert upright[1].tolist() == [-10.5, -10.25]


def test_task_reward_refuses_an_unknown_still_measure():
    config = dataclasses.replace(FitnessConfig(), still_measure="speed")
    with pytest.raises(ValueError, match="still_measure must be displacement or progress"):
        TaskReward(config)


def random_quaternions(rng, shape):
    q = rng.normal(size=shape + (4,))
    q[..., 3] += 2.0  # mostly upright, so both sides of eta_cos occur
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_demo_reward_equals_numpy_demo_rewards_bit_for_bit():
    rng = np.random.default_rng(7)
    steps = 30
    robots = 6
    joint_robot = np.array([0, 0, 2, 2, 2, 3, 4, 4, 4, 4, 4], np.int32)  # different counts; robots 1 and 5 have none
    root = np.concatenate([rng.normal(0, 0.1, (robots, steps + 1, 3)) + [0, 0, 0.15],
                           random_quaternions(rng, (robots, steps + 1))], axis=-1).astype(np.float32)
    angles = rng.uniform(-1, 1, (steps, joint_robot.size)).astype(np.float32)
    weights = DemoWeights(move=1.0, stand=0.01, height=0.02, act=5e-4, eta_cos=0.9, h_min=0.15)
    period = 1.0 / 30
    trajectory = Trajectory(com=None, root_pose=root.astype(np.float64), low_fraction=None, actions=angles, frozen=None)
    reference = demo_rewards(trajectory, weights, period, joint_robot)
    com, low = np.zeros((robots, steps + 1, 3), np.float32), np.zeros((robots, steps), np.float32)
    ours = torch_rewards(DemoReward(weights, period, joint_robot), com, low, root, angles)
    assert ours.shape == (robots, steps) and np.array_equal(ours, reference)
    stand = reference - weights.move * np.diff(root[:, :, 0].astype(np.float64), axis=1)
    assert len(np.unique(np.round(stand, 6))) > 2, "the indicator and smoothness terms vary"


@pytest.mark.parametrize("angle_dtype", [np.float32, np.float64])
def test_demo_reward_episode_components_equal_numpy_bit_for_bit(angle_dtype):
    # the pretraining's summaries (float32 angles of the environment) and gait search (float64)
    rng = np.random.default_rng(11)
    steps, robots = 20, 4
    joint_robot = np.array([0, 0, 0, 1, 3, 3], np.int32)  # robot 2 has no joints
    root = np.concatenate([rng.normal(0, 0.1, (robots, steps + 1, 3)) + [0, 0, 0.15],
                           random_quaternions(rng, (robots, steps + 1))], axis=-1).astype(np.float32).astype(np.float64)
    angles = rng.uniform(-1, 1, (steps, joint_robot.size)).astype(np.float32).astype(angle_dtype)
    weights = DemoWeights(act=5e-4)
    trajectory = Trajectory(com=None, root_pose=root, low_fraction=None, actions=angles, frozen=None)
    reference = demo_components(trajectory, weights, 0.1, joint_robot)
    ours = DemoReward(weights, 0.1, joint_robot).episode_components(root, angles)
    for name in reference:
        assert ours[name].dtype == np.float64 and np.array_equal(ours[name], reference[name]), name
    assert 0 < reference["stand"].mean() < 1 and (reference["act"] < 0).any()


def test_demo_reward_hand_computed():
    # one robot of 2 joints: torso moves 0.1 m forward in 0.5 s, upright, above h_min; angles change by (1, 2)
    root = np.zeros((1, 2, 7), np.float32)
    root[0, :, 3:] = [0, 0, 0, 1]
    root[0, :, 2] = 0.2
    root[0, 1, 0] = 0.1
    angles = np.array([[0.0, 0.0], [1.0, 2.0]], np.float32)
    weights = DemoWeights(move=1.0, stand=0.5, height=0.25, act=0.1)
    reward = DemoReward(weights, 0.5, np.array([0, 0]))
    view = StepView(com_start=None, com_before=None, com_after=None, root_before=torch.as_tensor(root[:, 0]).double(),
                    root_after=torch.as_tensor(root[:, 1]).double(), low_fraction=None,
                    angles=torch.as_tensor(angles[1]), previous_angles=torch.as_tensor(angles[0]), step=1)
    c = reward.components(view)
    assert c["stand"].tolist() == [1.0] and c["height"].tolist() == [1.0] and c["act"].tolist() == [-5.0]
    np.testing.assert_allclose(c["move"].numpy(), [0.2], rtol=1e-6)
    np.testing.assert_allclose(reward(view).numpy(), [0.2 + 0.5 + 0.25 - 0.5], rtol=1e-6)
    first = dataclasses.replace(view, previous_angles=None, step=0)
    assert reward.components(first)["act"].tolist() == [0.0]  # no previous action at t = 0


# ------------------------------------------------------------------------------ the environment


@pytest.fixture(scope="module")
def population():
    specs = synthetic_robots(ROBOTS, 16, seed=1, voxel_size=0.04)
    sim = build_simulation(specs, SimConfig(voxel_size=0.04), device="cpu")
    sim.reset()
    sample = fixed_voxel_sample(sim, 40, torch.Generator().manual_seed(0))
    latent = torch.randn(ROBOTS, LATENT, generator=torch.Generator().manual_seed(1))
    return sim, sample, latent


def learner(seed=0):
    torch.manual_seed(seed)
    config = PolicyConfig.tiny(expert_count=2, latent_dim=LATENT, width=8)
    return PPO(MixturePolicy(config), Critic(config.critic), PPOConfig(batch_size=4, steps_per_epoch=2))


def random_actions(sim, g):
    return torch.randint(0, 3, (sim.model.joint_count,), generator=g)


def test_contract_shapes_dtypes_dones_and_reset(population):
    sim, sample, latent = population
    env = PopulationEnv(sim, sample, latent, STEPS, TaskReward(FitnessConfig(voxel_size=0.04)))
    first = env.reset()
    assert first.robot_count == ROBOTS and first.total_joint_count == sim.model.joint_count
    g = torch.Generator().manual_seed(3)
    plan = [random_actions(sim, g) for _ in range(STEPS)]
    outputs = []
    for t, actions in enumerate(plan):
        obs, rewards, dones, info = env.step(actions)
        assert rewards.shape == (ROBOTS,) and rewards.dtype == torch.float64
        assert dones.shape == (ROBOTS,) and dones.dtype == torch.bool
        assert dones.tolist() == [t == STEPS - 1] * ROBOTS  # done only at the last step
        assert info["com"].shape == (ROBOTS, 3) and info["root_pose"].shape == (ROBOTS, 7)
        assert info["low_fraction"].shape == (ROBOTS,) and info["frozen"].dtype == torch.bool
        assert torch.equal(info["angles"], action_angles(actions))
        assert torch.equal(info["com"], sim.obs.robot_com)
        outputs.append((obs.bone_features.clone(), rewards.clone()))
    assert not torch.equal(outputs[-1][0], first.bone_features), "the robots moved"
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(plan[0])
    # reset restarts: the same start observation, and the same actions give the same episode
    again = env.reset()
    assert torch.equal(again.bone_features, first.bone_features) and torch.equal(again.voxel_position, first.voxel_position)
    assert env.step_index == 0
    for actions, (features, rewards) in zip(plan, outputs):
        obs, r, _, _ = env.step(actions)
        assert torch.equal(obs.bone_features, features) and torch.equal(r, rewards)


def test_bad_actions_get_a_one_line_error(population):
    sim, sample, latent = population
    env = PopulationEnv(sim, sample, latent, STEPS)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(torch.zeros(sim.model.joint_count, dtype=torch.int64))
    env.reset()
    for bad in (torch.zeros(sim.model.joint_count + 1, dtype=torch.int64), torch.zeros(ROBOTS, sim.model.joint_count, dtype=torch.int64),
                torch.zeros(sim.model.joint_count), np.zeros(sim.model.joint_count, np.int64)):
        with pytest.raises(ValueError) as err:
            env.step(bad)
        message = str(err.value)
        assert "\n" not in message and f"({sim.model.joint_count},)" in message and "action indices" in message
    assert env.step_index == 0  # a refused step changes nothing
    with pytest.raises(ValueError, match="at least one control step"):
        PopulationEnv(sim, sample, latent, 0)


def old_run_episode(sim, learner, sample, latent, steps, config, deterministic, storage):
    """The rollout loop before the environment (eco.run.generation.run_episode at 055a727): the
    trajectory stacked on the host, numpy rewards of the whole episode, stored afterwards."""
    sim.reset()
    obs, root = sim.obs, sim.layout.root_bone
    com, pose, low, actions, steps_data = [obs.robot_com.clone()], [obs.bone_pose[root]], [], [], []
    observe = ObservationBuilder(sim, sample, latent)
    batch = observe()
    for _ in range(steps):
        act = learner.act(batch, deterministic=deterministic)
        angles = action_angles(act.actions).to(sim.actions.device, torch.float32)
        sim.step(angles)
        com.append(obs.robot_com.clone())
        pose.append(obs.bone_pose[root])
        low.append(obs.robot_low_fraction.clone())
        actions.append(angles)
        steps_data.append((batch, act))
        batch = observe()
    trajectory = Trajectory(
        com=torch.stack(com, dim=1).double().cpu().numpy(),
        root_pose=torch.stack(pose, dim=1).double().cpu().numpy(),
        low_fraction=torch.stack(low, dim=1).double().cpu().numpy(),
        actions=torch.stack(actions).cpu().numpy(),
        frozen=obs.robot_frozen.cpu().numpy().astype(bool),
    )
    if storage is not None:
        store_rollout(storage, steps_data, step_rewards(trajectory.com, config.fitness, trajectory.low_fraction),
                      trajectory.frozen)
    return trajectory


@dataclasses.dataclass
class Config:
    fitness: FitnessConfig


def freeze_robot_after(sim, robot, step):
    """Wrap ``sim.step`` so that ``robot`` freezes after ``step`` steps (as a diverged one does)."""
    real, count = sim.step, [0]

    def stepped(actions=None):
        real(actions)
        count[0] += 1
        if count[0] == step:
            sim.obs.robot_frozen[robot] = 1

    sim.step = stepped
    return lambda: delattr(sim, "step")


@pytest.mark.parametrize("task", ["flat", "upright"])
def test_rollout_through_the_env_equals_the_old_loop(population, task):
    sim, sample, latent = population
    config = Config(FitnessConfig(task=task, voxel_size=0.04))
    results = []
    for loop in (old_run_episode, run_episode):
        ppo = learner(seed=4)
        storage = RolloutStorage()
        restore = freeze_robot_after(sim, robot=1, step=2)
        try:
            trajectory = loop(sim, ppo, sample, latent, STEPS, config, False, storage)
        finally:
            restore()
        results.append((trajectory, storage.finish(None, 0.9, 0.95), ppo.generator.get_state(), storage))
    (old, old_samples, old_state, _), (new, new_samples, new_state, storage) = results
    for name in ("com", "root_pose", "low_fraction", "actions", "frozen"):
        a, b = getattr(old, name), getattr(new, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name
    assert old.frozen.tolist() == [False, True, False]
    assert np.array_equal(new.rewards, step_rewards(old.com, config.fitness, old.low_fraction))
    for field in dataclasses.fields(old_samples):
        a, b = getattr(old_samples, field.name), getattr(new_samples, field.name)
        if field.name == "observations":
            for f in dataclasses.fields(a):
                x, y = getattr(a, f.name), getattr(b, f.name)
                assert x.dtype == y.dtype and torch.equal(x, y), f.name
        else:
            assert a.dtype == b.dtype and torch.equal(a, b), field.name
    assert new_samples.valid.tolist() == [True, False, True] * STEPS
    assert storage.rewards[:, 1].tolist() == [0.0] * STEPS  # the frozen robot's rewards were zeroed
    assert (storage.rewards[:, [0, 2]] != 0).all() and torch.equal(storage.dones[:, 0], torch.tensor([0.0] * (STEPS - 1) + [1.0]))
    assert torch.equal(old_state, new_state)
    # the evaluation rollout (modes, no storage) too
    old = old_run_episode(sim, learner(seed=5), sample, latent, STEPS, config, True, None)
    new = run_episode(sim, learner(seed=5), sample, latent, STEPS, config, True)
    assert all(np.array_equal(getattr(old, n), getattr(new, n)) for n in ("com", "root_pose", "low_fraction", "actions"))


def test_storage_is_preallocated_and_grows():
    g = torch.Generator().manual_seed(0)
    from eco.policy.synthetic import random_batch

    storage = RolloutStorage(capacity=2)
    batches = [random_batch(g, 3, LATENT) for _ in range(1)] * 3
    ppo = learner()
    for t in range(3):
        act = ppo.act(batches[t])
        storage.add(batches[t], act.actions, act.log_probs, act.values, torch.full((3,), float(t), dtype=torch.float64),
                    torch.full((3,), t == 2))
        if t == 0:
            buffer = storage._buffers["rewards"]
            assert buffer.shape == (2, 3) and buffer.dtype == torch.float32
    assert storage.rewards.tolist() == [[0.0] * 3, [1.0] * 3, [2.0] * 3]  # grown past its capacity
    assert storage.dones[:, 0].tolist() == [0.0, 0.0, 1.0] and storage.valid.all()
    storage.exclude(torch.tensor([False, True, False]))
    assert storage.rewards[:, 1].tolist() == [0.0] * 3 and storage.valid[:, 1].tolist() == [False] * 3
    with pytest.raises(ValueError, match=r"robots must be an \(R,\) = \(3,\)"):
        storage.exclude(torch.tensor([True]))


def test_one_env_for_every_episode_of_a_generation_gives_what_fresh_envs_give(population):
    """The generation's episodes share one environment (its graph structure built once): each
    episode is bit for bit the one a new environment gives, and a returned trajectory owns its
    arrays (the next episode, which rewrites the env's buffers, leaves it as it was)."""
    sim, sample, latent = population
    config = Config(FitnessConfig(task="flat", voxel_size=0.04))
    fresh_ppo, shared_ppo = learner(seed=6), learner(seed=6)
    env = population_env(sim, sample, latent, STEPS, config, phase="learn_rollout")
    fresh, shared = [], []
    for deterministic in (False, False, True):
        fresh.append(run_episode(sim, fresh_ppo, sample, latent, STEPS, config, deterministic))
        shared.append(run_episode(sim, shared_ppo, sample, latent, STEPS, config, deterministic, env=env,
                                  phase="evaluate" if deterministic else "learn_rollout", keep_frames=2 * deterministic))
    kept = [{n: getattr(t, n).copy() for n in ("com", "actions", "frozen", "rewards")} for t in shared]
    run_episode(sim, shared_ppo, sample, latent, STEPS, config, False, env=env)  # rewrites the env's buffers
    for a, b, before in zip(fresh, shared, kept):
        for name in ("com", "root_pose", "low_fraction", "actions", "frozen", "rewards"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        for name, value in before.items():
            assert np.array_equal(getattr(b, name), value), f"{name} changed under a finished trajectory"
    assert shared[0].voxel_frames is None and len(shared[2].voxel_frames) == STEPS // 2 + 1  # keep_frames per episode
    assert not np.array_equal(shared[0].actions, shared[1].actions)  # sampled episodes differ: a real comparison
    with pytest.raises(ValueError, match="another simulation or episode length"):
        run_episode(sim, shared_ppo, sample, latent, STEPS + 1, config, False, env=env)

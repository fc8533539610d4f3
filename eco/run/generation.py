"""One generation: latents in, fitness and records out (the function a cluster would shard).

ask -> decode (VAE) -> compile (invalid designs get no fitness, their reason is recorded) ->
build the population's simulation -> ``learning_epochs`` x (roll out every valid design, PPO
update) -> an evaluation rollout with the updated controller (Eq. 2: fitness under theta_{e+n})
-> fitness, routing weights, morphological metrics, and the best design's replay for the viewer.

Every rollout's task fitness is kept per design (``rollout_fitness``, the evaluation rollout
last), and with it each design's peak over the generation (``peak_fitness``, the paper's
metric), and the two parts a locomotion fitness is made of, d_T and f (``rollout_distance``,
``rollout_low_fraction``: ``rollout_parts``), recorded only. Divergence: a design that diverges
(freezes) in the evaluation rollout is invalid (reason "diverged") whatever its learning rollouts did; one that diverges only in
some learning rollouts stays valid, those rollouts' entries are NaN and its peak is the maximum
over the rollouts it survived. So the valid designs are the same under either fitness signal,
and every valid design has a finite evaluation fitness and a finite peak. CMA-ES is told the
signal ``evo.fitness_signal`` chooses (``told_fitness``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from eco import tasks
from eco.env import PopulationEnv, RewardFn, Trajectory
from eco.env.observe import VoxelSample, fixed_voxel_sample
from eco.evo import augmented_fitness, peak_fitness
from eco.morph import compile_robot, effective_limb_count, mass_bias_fraction, mass_bias_magnitude, mass_bias_metres
from eco.rl import PPO, RolloutStorage, gate_statistics
from eco.run.clock import PhaseClock
from eco.run.config import RunConfig
from eco.sim import build_simulation
from eco.tasks.locomotion import final_distance

DIVERGED = "diverged"


def rollout_fitness(trajectory: Trajectory, config: RunConfig) -> np.ndarray:
    """Task fitness (the task's ``episode_fitness``, ``eco.tasks``) of each robot of one rollout, shape (R,);
    NaN where the robot froze (its simulation diverged) or the fitness is not finite."""
    with np.errstate(all="ignore"):
        scores = np.asarray(tasks.get(config.fitness.task).episode_fitness(trajectory, config.fitness), dtype=np.float64)
    return np.where(np.asarray(trajectory.frozen, dtype=bool) | ~np.isfinite(scores), np.nan, scores)


def rollout_parts(trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """What a locomotion fitness is made of, per robot of one rollout, each shape (R,) float64: d_T,
    the COM's final horizontal distance from its start [m] (``final_distance``), and f, the
    episode's mean fraction of voxels below the low height [-] (NaN for every robot when the
    trajectory holds no ``low_fraction``); both NaN where the robot froze. Recorded for every task
    (``rollout_distance``, ``rollout_low_fraction``), so that an analysis can recompute a fitness
    F' = g(d_T, f) (``eco.analysis.claims``) without new trials. Only reads the trajectory: nothing
    that runs depends on it."""
    frozen = np.asarray(trajectory.frozen, dtype=bool)
    with np.errstate(all="ignore"):
        distance = np.asarray(final_distance(trajectory.com), dtype=np.float64)
        if trajectory.low_fraction is None:
            low = np.full(distance.shape, np.nan)
        else:
            low = np.asarray(trajectory.low_fraction, dtype=np.float64).mean(axis=-1)
    return np.where(frozen, np.nan, distance), np.where(frozen, np.nan, low)


def told_fitness(evaluation: np.ndarray, peak: np.ndarray, routing: np.ndarray, config: RunConfig) -> np.ndarray:
    """What CMA-ES is told, (n,): the signal ``config.evo.fitness_signal`` picks (``peak`` or the
    ``evaluation`` rollout's fitness, both (n,), NaN where invalid), times c^alpha under evo by
    demo (Eq. 9, c = the frozen expert's gate weight ``routing[:, 0]`` after learning)."""
    signal = config.evo.fitness_signal
    if signal == "peak":
        told = np.asarray(peak, dtype=np.float64).copy()
    elif signal == "evaluation":
        told = np.asarray(evaluation, dtype=np.float64).copy()
    else:
        raise ValueError(f"evo.fitness_signal must be peak or evaluation, got {signal!r}")
    if config.demo.pretrained_expert is not None:
        told = augmented_fitness(told, routing[:, 0], config.demo.alpha)
    return told


def voxel_sample_generator(rng: np.random.Generator) -> torch.Generator:
    """The torch generator of a generation's voxel sample, seeded from the loop's ``rng`` (one draw)."""
    return torch.Generator().manual_seed(int(rng.integers(2**62)))


@dataclasses.dataclass
class GenerationResult:
    """Per-design records of one generation (n designs = samples + elites)."""

    labels: np.ndarray
    """(n, G, G, G) uint8 decoded label grids."""
    valid: np.ndarray
    """(n,) bool: compiled to a robot and did not diverge."""
    reason: list[str]
    """Per design: "" when valid, else the compiler's rule or "diverged"."""
    fitness: np.ndarray
    """(n,) fitness told to evolution (NaN where invalid): the ``evo.fitness_signal`` (peak or
    evaluation), augmented under evo by demo (``told_fitness``)."""
    raw_fitness: np.ndarray
    """(n,) task fitness of the evaluation rollout, before any augmentation (NaN where invalid)."""
    rollout_fitness: np.ndarray
    """(n, learning_epochs + 1) task fitness of every rollout, the evaluation rollout last; NaN
    where the design did not compile or froze in that rollout."""
    peak_fitness: np.ndarray
    """(n,) max over the design's finite rollout fitnesses (NaN where invalid)."""
    routing: np.ndarray
    """(n, K) gate weights w(z) after the generation's learning."""
    effective_limb_count: np.ndarray
    """(n,) N_eff (NaN where the design did not compile)."""
    mass_bias: np.ndarray
    """(n,) mass-bias magnitude [voxels] (NaN where the design did not compile)."""
    joint_count: np.ndarray
    """(n,) joints (0 where invalid)."""
    ppo: list[dict[str, Any]]
    """PPO logs of each learning epoch (plus its mean episode reward)."""
    seconds: dict[str, float]
    """Wall time per phase [s]."""
    best: int
    """Index of the best valid design, -1 if none."""
    rollout: dict[str, np.ndarray] | None
    """Replay of the best design (see ``record_replay``), None if not recorded."""
    simulated_nodes: int = 0
    """Lattice nodes (voxels) of the population simulation (every compiled design), 0 if none."""
    substeps_per_period: int = 0
    """Physics substeps per control period of that simulation (0 if none)."""
    mass_bias_m: np.ndarray | None = None
    """(n,) mass-bias magnitude [m] (comparable across grids; NaN where the design did not compile)."""
    mass_bias_fraction: np.ndarray | None = None
    """(n,) mass-bias magnitude / the body's largest bounding-box edge [-] (NaN where it did not compile)."""
    rollout_distance: np.ndarray | None = None
    """(n, learning_epochs + 1) d_T of every rollout [m] (``rollout_parts``), NaN where the design
    did not compile or froze in that rollout."""
    rollout_low_fraction: np.ndarray | None = None
    """(n, learning_epochs + 1) f of every rollout, the episode's mean low-voxel fraction [-] (``rollout_parts``)."""


def decode_and_compile(latents: np.ndarray, vae, config: RunConfig, clock: PhaseClock | None = None):
    """Label grids (n, G, G, G) from ``vae.decode(latents)`` and their compiled specs (or
    ``Invalid``); ``clock`` gets the two phases "decode" and "compile"."""
    clock = clock or PhaseClock()
    with clock("decode"):
        labels = vae.decode(latents)
    with clock("compile"):
        specs = [compile_robot(l, voxel_size=config.voxel_size) for l in labels]
    return labels, specs


def run_episode(sim, learner: PPO, sample: VoxelSample, latent: torch.Tensor, steps: int, config: RunConfig,
                deterministic: bool, storage: RolloutStorage | None = None, reward_fn: RewardFn | None = None,
                clock: PhaseClock | None = None, phase: str = "rollout", keep_frames: int = 0,
                env: PopulationEnv | None = None) -> Trajectory:
    """Reset and roll out ``steps`` control steps through a ``PopulationEnv``; fill ``storage``
    with PPO samples if given.

    ``reward_fn`` the per-step reward (``eco.tasks.RewardFn``: ``StepView`` -> (R,) float64, in torch
    on the simulation's device); None: the task's (``eco.tasks``, ``Task.reward``). ``clock`` gets
    ``{phase}_physics`` (the simulator's steps) and ``{phase}_controller`` (observations and
    the controller's actions). ``keep_frames`` k > 0 keeps every robot's voxel positions at
    steps 0, k, 2k, ... (``Trajectory.voxel_frames``, on the device). The controller only acts
    here (``PPO.act`` runs under ``torch.inference_mode``). Nothing is copied to the host before the
    episode's end. ``env`` an environment of this ``sim``, ``sample`` and ``latent`` made before
    (``population_env``; its graph structure is reused) and its ``reward_fn``; None: a new one.
    """
    clock = clock or PhaseClock()
    controller = f"{phase}_controller"
    if env is None:
        env = population_env(sim, sample, latent, steps, config, reward_fn, clock, phase)
    elif env.sim is not sim or env.steps != steps:
        raise ValueError("env belongs to another simulation or episode length")
    env.configure(phase=phase, keep_frames=keep_frames)
    return roll_out(env, learner, deterministic, storage, clock, controller)


def population_env(sim, sample: VoxelSample, latent: torch.Tensor, steps: int, config: RunConfig,
                   reward_fn: RewardFn | None = None, clock: PhaseClock | None = None,
                   phase: str = "rollout") -> PopulationEnv:
    """The ``PopulationEnv`` of a generation's simulation; ``reward_fn`` None: the task's reward;
    ``phase`` the clock's phase of its making (the observation structure) and first episodes."""
    if reward_fn is None:
        reward_fn = tasks.get(config.fitness.task).reward(config.fitness, sim)
    return PopulationEnv(sim, sample, latent, steps, reward_fn, clock=clock, phase=phase)


def roll_out(env: PopulationEnv, learner: PPO, deterministic: bool, storage: RolloutStorage | None = None,
             clock: PhaseClock | None = None, controller: str = "rollout_controller") -> Trajectory:
    """One episode of ``env`` with ``learner``'s actions (sampled, or modes when ``deterministic``);
    each step's sample goes to ``storage`` as it comes (observation, actions, log-probabilities,
    values, reward, done), and after the last step the robots that froze are excluded from it
    (``RolloutStorage.exclude``; see ``store_rollout`` for why the whole episode). Returns the
    episode's ``Trajectory`` (one host copy per buffer, at the end)."""
    clock = clock or PhaseClock()
    batch = env.reset()
    for _ in range(env.steps):
        with clock(controller):
            act = learner.act(batch, deterministic=deterministic, values=storage is not None)
        next_batch, rewards, dones, _info = env.step(act.actions)
        if storage is not None:
            storage.add(batch, act.actions, act.log_probs, act.values, rewards, dones)
        batch = next_batch
    if storage is not None:
        storage.exclude(env.frozen)
    return env.trajectory()


def store_rollout(storage: RolloutStorage, steps_data, rewards: np.ndarray, frozen: np.ndarray) -> None:
    """Add a finished episode to ``storage``: ``steps_data`` T pairs (observation batch,
    ``ActStep``), ``rewards`` (R, T), ``frozen`` (R,) bool (the robot's simulation diverged).
    ``roll_out`` does the same step by step as the samples come.

    A frozen robot's whole episode is stored as invalid: PPO leaves it out of the policy and value
    losses, the advantage normalisation and the logs (``eco.rl.ppo``), as evolution gives it no
    fitness. The whole episode, not only the steps after the freeze: the rollout records only
    that a robot froze, not when, and the returns of its earlier steps would include the rewards
    lost to the divergence. Its rewards are also zeroed so that a non-finite reward cannot reach
    the returns of the storage (``RolloutStorage.exclude``).
    """
    device = steps_data[0][1].log_probs.device
    rewards = torch.as_tensor(np.array(rewards, dtype=np.float64).T.copy(), device=device)  # (T, R), a copy
    steps = len(steps_data)
    for t, (step_batch, act) in enumerate(steps_data):
        done = torch.full((rewards.shape[1],), t == steps - 1, dtype=torch.bool, device=device)
        storage.add(step_batch, act.actions, act.log_probs, act.values, rewards[t], done)
    storage.exclude(torch.as_tensor(np.asarray(frozen, dtype=bool), device=device))


#: the evaluation rollout keeps every robot's voxel frames for the best design's record when they
#: take at most this many bytes (float32 positions); above it the best design is replayed alone
EVALUATION_FRAMES_MAX_BYTES = 4 * 2**30


def replay_frames(spec, positions: np.ndarray, every: int, control_hz: float) -> dict[str, np.ndarray]:
    """The record of one design from its voxel positions ``positions`` (F, N, 3) [m] at every
    ``every``-th control step: the fields ``record_replay`` returns."""
    x = np.asarray(positions, dtype=np.float64)
    com = np.stack([frame.mean(axis=0) for frame in x])  # frame by frame, as the replay always did
    return {
        "com": com.astype(np.float32),
        "offset": (x - com[:, None, :]).astype(np.float16),
        "labels": spec.voxel_labels,
        "voxel_coords": spec.voxel_coords,
        "frame_dt": np.float64(every / control_hz),
    }


def record_from_frames(spec, frames: list, voxel_rows: slice, config: RunConfig) -> dict[str, np.ndarray]:
    """The best design's record cut from the evaluation rollout's ``frames`` (each (V, 3), every
    robot; ``Trajectory.voxel_frames``): its ``voxel_rows``. The population's robots are
    independent worlds, so this is what ``record_replay`` computes by replaying the design alone
    (bit for bit on the CPU: ``tests/test_run_record.py``), without building a second simulation."""
    positions = torch.stack([f[voxel_rows] for f in frames]).cpu().numpy()
    return replay_frames(spec, positions, max(1, config.record.frame_every), config.sim.control_hz)


def record_replay(spec, actions: np.ndarray, config: RunConfig, device: str) -> dict[str, np.ndarray]:
    """Replay one design alone with recorded target angles and keep its voxel frames.

    Returns ``com`` (F, 3) float32 [m], ``offset`` (F, N, 3) float16 voxel position minus the
    frame's COM [m], ``labels`` (N,) uint8, ``voxel_coords`` (N, 3) int32, ``frame_dt`` [s].
    """
    sim = build_simulation([spec], tasks.get(config.task).sim_config(config.sim), device=device)
    sim.reset()
    every = max(1, config.record.frame_every)
    frames = [sim.obs.voxel_position.cpu().numpy().copy()]
    for t in range(actions.shape[0]):
        sim.step(torch.as_tensor(actions[t], dtype=torch.float32, device=sim.actions.device))
        if (t + 1) % every == 0:
            frames.append(sim.obs.voxel_position.cpu().numpy().copy())
    return replay_frames(spec, np.stack(frames), every, config.sim.control_hz)


def evaluate_generation(latents: np.ndarray, vae, learner: PPO, config: RunConfig, rng: np.random.Generator,
                        progress=None, clock: PhaseClock | None = None) -> GenerationResult:
    """Evaluate (and learn on) one generation of designs; ``latents`` (n, d).

    ``clock`` (default: a fresh ``PhaseClock`` without synchronisation) accumulates the wall time
    of every phase; ``GenerationResult.seconds`` is its content: ``decode``, ``compile`` (and
    their sum ``decode_compile``), ``build``, ``learn`` = ``learn_rollout`` (its
    ``learn_rollout_physics`` and ``learn_rollout_controller`` parts, the rest is bookkeeping and
    returns) + ``learn_update`` (PPO), ``evaluate`` (``evaluate_physics``,
    ``evaluate_controller``), ``record`` [s].
    """
    clock = clock or PhaseClock()
    device = torch.device(config.device)

    def phase(name):
        if progress is not None:
            progress.phase(name)
        return clock(name)

    with phase("decode_compile"):
        labels, specs = decode_and_compile(latents, vae, config, clock)
    n = len(specs)
    valid_index = [i for i, s in enumerate(specs) if s]
    reason = ["" if s else s.reason.value for s in specs]
    fitness = np.full(n, np.nan)
    per_rollout = np.full((n, config.ppo.learning_epochs + 1), np.nan)
    distance, low = np.full_like(per_rollout, np.nan), np.full_like(per_rollout, np.nan)  # rollout_parts
    limbs = np.array([effective_limb_count(s) if s else np.nan for s in specs])
    bias = np.array([mass_bias_magnitude(s) if s else np.nan for s in specs])
    bias_m = np.array([mass_bias_metres(s) if s else np.nan for s in specs])
    bias_fraction = np.array([mass_bias_fraction(s) if s else np.nan for s in specs])
    joints = np.array([s.joint_count if s else 0 for s in specs])
    ppo_logs: list[dict[str, Any]] = []
    best, rollout = -1, None
    simulated_nodes = substeps = 0

    if valid_index:
        with phase("build"):
            valid_specs = [specs[i] for i in valid_index]
            sim = build_simulation(valid_specs, tasks.get(config.task).sim_config(config.sim), device=config.device)
            lay = sim.layout
            sim.reset()
            sample = fixed_voxel_sample(sim, config.voxel_samples, voxel_sample_generator(rng))
            latent = torch.as_tensor(latents[valid_index], dtype=torch.float32, device=device)
            simulated_nodes, substeps = sim.model.node_count, sim.model.substeps
            steps = config.control_steps
            env = population_env(sim, sample, latent, steps, config, clock=clock, phase="learn_rollout")  # every episode

        # the learning phase split into its two costs (both end in a host copy, so on CUDA the
        # clock reads after the device work is done)
        with phase("learn"):
            for epoch in range(config.ppo.learning_epochs):
                storage = RolloutStorage(capacity=steps)
                with clock("learn_rollout"):
                    trajectory = run_episode(sim, learner, sample, latent, steps, config, deterministic=False,
                                             storage=storage, clock=clock, phase="learn_rollout", env=env)
                    per_rollout[valid_index, epoch] = rollout_fitness(trajectory, config)
                    distance[valid_index, epoch], low[valid_index, epoch] = rollout_parts(trajectory)
                    samples = storage.finish(None, config.ppo.gamma, config.ppo.gae_lambda)
                with clock("learn_update"):
                    logs = learner.update(samples)
                alive = ~trajectory.frozen
                logs["episode_reward"] = float(trajectory.rewards[alive].sum(axis=1).mean()) if np.any(alive) else float("nan")
                ppo_logs.append(logs)
                if progress is not None:
                    progress.phase(f"learn {epoch + 1}/{config.ppo.learning_epochs}")

        every = max(1, config.record.frame_every)
        frame_bytes = 12 * sim.model.node_count * (steps // every + 1)
        keep = every if config.record.best_rollout and frame_bytes <= EVALUATION_FRAMES_MAX_BYTES else 0
        with phase("evaluate"):
            trajectory = run_episode(sim, learner, sample, latent, steps, config, deterministic=True,
                                     clock=clock, phase="evaluate", keep_frames=keep, env=env)
            scores = rollout_fitness(trajectory, config)
        per_rollout[valid_index, -1] = scores
        distance[valid_index, -1], low[valid_index, -1] = rollout_parts(trajectory)
        for k, i in enumerate(valid_index):
            if np.isfinite(scores[k]):
                fitness[i] = scores[k]
            else:  # diverged in the evaluation rollout: invalid, whatever the learning rollouts did
                reason[i] = DIVERGED

        finite = np.isfinite(fitness)
        if np.any(finite):
            best = int(np.nanargmax(fitness))
            if config.record.best_rollout:
                with phase("record"):
                    k = valid_index.index(best)
                    if trajectory.voxel_frames is not None:
                        voxel_rows = slice(int(lay.voxel_offset[k]), int(lay.voxel_offset[k + 1]))
                        rollout = record_from_frames(specs[best], trajectory.voxel_frames, voxel_rows, config)
                    else:
                        joint_rows = slice(int(lay.joint_offset[k]), int(lay.joint_offset[k + 1]))
                        rollout = record_replay(specs[best], trajectory.actions[:, joint_rows], config, config.device)

    with torch.no_grad():
        routing = learner.policy.gate_weights(torch.as_tensor(latents, dtype=torch.float32, device=device)).cpu().numpy()
    valid = np.isfinite(fitness)
    peak = peak_fitness(per_rollout, valid)
    return GenerationResult(
        labels=labels, valid=valid, reason=reason, fitness=told_fitness(fitness, peak, routing, config),
        raw_fitness=fitness, rollout_fitness=per_rollout, peak_fitness=peak, routing=routing,
        effective_limb_count=limbs, mass_bias=bias, joint_count=joints, ppo=ppo_logs, seconds=clock.as_dict(),
        best=best, rollout=rollout, simulated_nodes=int(simulated_nodes), substeps_per_period=int(substeps),
        mass_bias_m=bias_m, mass_bias_fraction=bias_fraction, rollout_distance=distance, rollout_low_fraction=low,
    )


def routing_summary(routing: np.ndarray) -> dict[str, Any]:
    """Gate entropy and per-expert usage over a generation, (n, K) input."""
    entropy, usage = gate_statistics(torch.as_tensor(routing))
    return {"gate_entropy": entropy, "expert_usage": usage}

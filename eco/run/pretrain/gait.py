"""Gait warm start of a pretraining run: search an open-loop gait, imitate it, then PPO (not in the paper).

The paper pretrains each expert by PPO alone (Appx. B), for as many updates as the base tasks'
(120 generations x 5 epochs) on a GPU. On a CPU budget of minutes that does not find a gait: on
Demo 1 at 16^3, 244 iterations of 8 copies (2026-12-17) and 35 of 32 copies left the expert's
most probable actions standing still (+0.002 m in 10 s), because the near-uniform categorical
policy of the first iterations tips the body over in most training steps (upright 30-40%) and
PPO learns from falls. This module gives PPO a walking start instead, in two steps, each logged
to ``RUN/warm_start.json``:

1. ``search_gait``: ``candidates`` random open-loop gaits (``OpenLoopGait``: per joint a target
   angle ``offset + amplitude sin(2 pi t / period + phase)``, t in control steps, rounded to the
   nearest of the controller's action angles) are rolled out on copies of the demo for
   ``search_seconds`` and scored by the pretraining reward (Eq. 10, the run's weights); the best
   return among the gaits upright for ``validation.min_upright_fraction`` of the steps wins (the
   best return of all if none is).
2. ``imitate``: the expert and the critic are fitted to one rollout of that gait on the training
   copies (``config.robots``): the expert by cross-entropy to the gait's action indices, the
   critic to the rollout's discounted returns of Eq. 10. Half the copies take a uniformly random
   action per joint with probability ``noise`` (their labels stay the gait's), so the expert also
   sees states off the gait's own path and how the gait's next action continues from them.

PPO then continues on Eq. 10 as without a warm start, and the validation of the imitating expert
competes for ``expert.pt`` as iteration 0. ``candidates: 0`` (the default) turns the warm start
off: the paper's pretraining. Every stream here is its own (``warm_start_seeds``), so a run's PPO
streams are the same with or without it.
"""

from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch

from eco.policy.config import ACTION_ANGLES
from eco.run.pretrain.config import GaitWarmStart
from eco.sim.config import control_steps
from eco.tasks.demo_reward import TERMS, DemoReward, weighted_terms


@dataclasses.dataclass(frozen=True)
class OpenLoopGait:
    """A periodic open-loop gait of one robot: joint j's target at control step t is
    ``offset[j] + amplitude[j] sin(2 pi t / period + phase[j])`` [rad], rounded to the nearest
    action angle (``ACTION_ANGLES``; ties to the lower index)."""

    period: int
    amplitude: tuple[float, ...]
    offset: tuple[float, ...]
    phase: tuple[float, ...]

    def targets(self, t: int) -> np.ndarray:
        """Continuous target angles (J_robot,) [rad] at step t."""
        a, o, p = (np.asarray(x, dtype=np.float64) for x in (self.amplitude, self.offset, self.phase))
        return o + a * np.sin(2.0 * np.pi * t / self.period + p)

    def indices(self, t: int) -> np.ndarray:
        """Action indices (J_robot,) int64 at step t."""
        return nearest_action(self.targets(t))

    def to_dict(self) -> dict[str, Any]:
        return {"period": self.period, "amplitude": list(self.amplitude), "offset": list(self.offset),
                "phase": list(self.phase)}


def nearest_action(angles: np.ndarray) -> np.ndarray:
    """Index of the nearest action angle for each target angle (...,) [rad] (argmin: ties to the lower)."""
    table = np.asarray(ACTION_ANGLES, dtype=np.float64)
    return np.abs(np.asarray(angles, dtype=np.float64)[..., None] - table).argmin(axis=-1).astype(np.int64)


def warm_start_seeds(seed: int) -> tuple[int, int, int]:
    """Seeds of the gait search (numpy), the imitation's noise (numpy) and its minibatches (torch):
    ``SeedSequence(seed, spawn_key=(2000 + i,))``, apart from every training and validation stream."""
    return tuple(int(np.random.SeedSequence(seed, spawn_key=(2000 + i,)).generate_state(2, np.uint64)[0] >> np.uint64(1))
                 for i in range(3))


def draw_gaits(settings: GaitWarmStart, joints: int, count: int, rng: np.random.Generator) -> list[OpenLoopGait]:
    """``count`` random gaits of a robot with ``joints`` joints."""
    gaits = []
    for _ in range(count):
        period = int(rng.choice(np.asarray(settings.periods)))
        amplitude = rng.uniform(*settings.amplitude, size=joints)
        offset = rng.uniform(*settings.offset, size=joints)
        phase = rng.uniform(0.0, 2.0 * np.pi, size=joints)
        gaits.append(OpenLoopGait(period, tuple(amplitude.tolist()), tuple(offset.tolist()), tuple(phase.tolist())))
    return gaits


def score_gaits(spec, gaits: list[OpenLoopGait], config, steps: int) -> list[dict[str, Any]]:
    """Roll out each gait on its own copy of ``spec`` (one simulation) for ``steps`` control steps;
    per gait its Eq. 10 return (``config.reward``), each weighted term's sum, the torso's and
    whole body's forward displacement [m], upright fraction and whether it froze."""
    from eco.sim import build_simulation

    sim = build_simulation([spec] * len(gaits), config.task.sim_config(config.sim), device=config.device)
    joint_robot = sim.layout.joint_robot.cpu().numpy()
    per = int(spec.joint_count)
    if np.any(np.diff(joint_robot) < 0) or len(joint_robot) != per * len(gaits):
        raise RuntimeError("the simulation's joints are not grouped robot by robot")
    table = torch.tensor(ACTION_ANGLES, dtype=torch.float32, device=sim.actions.device)
    sim.reset()
    obs, root = sim.obs, sim.layout.root_bone
    poses, com0, angles = [obs.bone_pose[root].double().cpu().numpy()], obs.robot_com.double().cpu().numpy(), []
    for t in range(steps):
        index = np.concatenate([g.indices(t) for g in gaits])
        target = table[torch.as_tensor(index, device=table.device)]
        sim.step(target)
        angles.append(target.double().cpu().numpy())
        poses.append(obs.bone_pose[root].double().cpu().numpy())
    com1 = obs.robot_com.double().cpu().numpy()
    frozen = obs.robot_frozen.cpu().numpy().astype(bool)
    trajectory = SimpleNamespace(root_pose=np.stack(poses, axis=1), actions=np.stack(angles))
    reward = DemoReward(config.reward, config.sim.control_period, joint_robot)
    components = reward.episode_components(trajectory.root_pose, trajectory.actions)
    terms = weighted_terms(components, config.reward)
    total = sum(terms[name] for name in TERMS)
    up = components["stand"].mean(axis=1)  # the paper's uprightness test, per gait
    return [{"episode_return": None if frozen[i] else float(total[i].sum()),
             "terms": {name: float(terms[name][i].sum()) for name in TERMS},
             "torso_forward": float(trajectory.root_pose[i, -1, 0] - trajectory.root_pose[i, 0, 0]),
             "com_forward": float(com1[i, 0] - com0[i, 0]), "upright_fraction": float(up[i]), "frozen": bool(frozen[i])}
            for i in range(len(gaits))]


def search_gait(spec, config) -> tuple[OpenLoopGait, dict[str, Any]]:
    """The best of ``config.warm_start.candidates`` random gaits (see the module docstring) and a
    summary of the search: the winner's score, the candidates' return quantiles, cost."""
    settings = config.warm_start
    rng = np.random.default_rng(warm_start_seeds(config.seed)[0])
    steps = control_steps(settings.search_seconds, config.sim.control_hz)
    wall, cpu = time.perf_counter(), time.process_time()
    gaits, scores = [], []
    remaining = settings.candidates
    while remaining > 0:
        batch = draw_gaits(settings, int(spec.joint_count), min(remaining, settings.search_copies), rng)
        gaits += batch
        scores += score_gaits(spec, batch, config, steps)
        remaining -= len(batch)
    need = config.validation.min_upright_fraction

    def rank(i):
        s = scores[i]
        return (s["episode_return"] is not None, s["upright_fraction"] >= need, s["episode_return"] or 0.0)

    best = max(range(len(gaits)), key=rank)  # first of equals: the earliest drawn
    returns = np.array([s["episode_return"] for s in scores if s["episode_return"] is not None], dtype=np.float64)
    summary = {"candidates": len(gaits), "steps": steps, "best_index": best, "gait": gaits[best].to_dict(),
               "score": scores[best], "upright_candidates": int(sum(s["upright_fraction"] >= need for s in scores)),
               "return_quantiles": {q: float(np.quantile(returns, float(q))) for q in ("0.1", "0.5", "0.9", "1.0")}
               if len(returns) else None,
               "frozen": int(sum(s["frozen"] for s in scores)),
               "cpu_seconds": time.process_time() - cpu, "wall_seconds": time.perf_counter() - wall}
    return gaits[best], summary


def imitation_rollout(run, gait: OpenLoopGait, steps: int, rng: np.random.Generator):
    """Roll out ``gait`` on the run's training copies (the second half noisy, see the module
    docstring); the samples (observation, the gait's action indices as labels, discounted Eq. 10
    returns) and the trajectory."""
    from eco.rl import RolloutStorage
    from eco.run.generation import population_env

    config, settings = run.config, run.config.warm_start
    env = population_env(run.sim, run.sample, run.latent, steps, config, run._train_reward, phase="warm_start")
    robots, per = config.robots, int(run.spec.joint_count)
    noisy = np.repeat(np.arange(robots) >= robots - robots // 2, per)  # (J,) joints of the noisy copies
    device = env.device
    zeros = torch.zeros(robots, device=device)
    storage = RolloutStorage(capacity=steps)
    batch = env.reset()
    for t in range(steps):
        label = np.tile(gait.indices(t), robots)
        taken = np.where(noisy & (rng.random(label.shape) < settings.noise), rng.integers(len(ACTION_ANGLES), size=label.shape),
                         label)
        next_batch, rewards, dones, _ = env.step(torch.as_tensor(taken, device=device))
        storage.add(batch, torch.as_tensor(label, device=device), zeros, zeros, rewards, dones)
        batch = next_batch
    storage.exclude(env.frozen)
    return storage.finish(None, config.ppo.gamma, None), env.trajectory()


@torch.no_grad()
def imitation_fit(policy, samples, pool: torch.Tensor, chunk: int = 256) -> dict[str, float]:
    """Over the samples ``pool``: the mean cross-entropy per robot-step to the labels and the
    fraction of joints whose most probable action is the label."""
    loss, hits, joints = 0.0, 0, 0
    for index in pool.split(chunk):
        batch = samples.select(index)
        distribution = policy(batch.observations)
        loss -= float(distribution.log_prob(batch.actions).sum())
        hits += int((distribution.mode() == batch.actions).sum())
        joints += int(batch.actions.numel())
    return {"cross_entropy": loss / len(pool), "accuracy": hits / joints}


def imitate(run) -> dict[str, Any]:
    """The whole warm start of ``run`` (a ``Pretraining`` at iteration 0): search, imitation
    rollout, ``steps`` Adam steps on the expert (cross-entropy) and the critic (squared error to
    the returns). Returns the record written to ``warm_start.json`` (without the validation)."""
    config, settings = run.config, run.config.warm_start
    wall, cpu = time.perf_counter(), time.process_time()
    gait, search = search_gait(run.spec, config)
    _, noise_seed, batch_seed = warm_start_seeds(config.seed)
    steps = control_steps(settings.imitation_seconds, config.sim.control_hz)
    samples, _trajectory = imitation_rollout(run, gait, steps, np.random.default_rng(noise_seed))
    pool = samples.valid_index
    if len(pool) == 0:
        raise RuntimeError("every copy froze in the gait's imitation rollout; the gait search's winner diverges")
    policy, critic = run.policy, run.critic
    actor_optimizer = torch.optim.Adam(policy.trainable_parameters(), lr=settings.lr)
    critic_optimizer = torch.optim.Adam(critic.parameters(), lr=settings.lr)
    generator = torch.Generator().manual_seed(batch_seed)
    curve = []
    policy.eval()
    before = imitation_fit(policy, samples, pool)
    policy.train()
    critic.train()
    for step in range(settings.steps):
        chosen = pool[torch.randint(len(pool), (settings.batch_size,), generator=generator).to(pool.device)]
        batch = samples.select(chosen)
        distribution = policy(batch.observations)
        # log_prob sums over a robot's joints: the mean cross-entropy per robot-step
        actor_loss = -distribution.log_prob(batch.actions).mean()
        critic_loss = (critic(batch.observations) - batch.returns).pow(2).mean()
        actor_optimizer.zero_grad(set_to_none=True)
        critic_optimizer.zero_grad(set_to_none=True)
        (actor_loss + critic_loss).backward()
        actor_optimizer.step()
        critic_optimizer.step()
        if step % 25 == 0 or step == settings.steps - 1:
            curve.append({"step": step + 1, "actor_loss": float(actor_loss.detach()),
                          "critic_loss": float(critic_loss.detach())})
    policy.eval()
    critic.eval()
    after = imitation_fit(policy, samples, pool)
    return {"search": search, "imitation": {"steps": settings.steps, "samples": int(len(pool)),
                                            "rollout_steps": steps, "before": before, "after": after, "curve": curve},
            "cpu_seconds": time.process_time() - cpu, "wall_seconds": time.perf_counter() - wall}

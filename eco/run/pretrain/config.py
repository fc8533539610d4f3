"""The pretraining config: one frozen dataclass tree, YAML files and ``key=value`` overrides on top.

Resolution order, as ``eco.run``'s: the dataclass defaults <- the YAML file (``--config``) <-
``key=value`` overrides <- ``--seed`` / ``--device``. Unknown keys and wrong types fail before any
work, naming the key; the resolved config (every field) is written to the run directory and is
all ``--resume`` needs. Nothing is changed behind the config's back: ``h_min`` is in metres as
given (it is not rescaled with the body), and the PPO settings are the ``ppo`` block's.

Defaults are the paper's selected values (Appx. B, Table 6): gamma 0.99, GAE lambda 0.95, entropy
bonus 0.01, actor and critic learning rates 6e-5, w_move 1, w_stand = w_height = 0.005,
w_act = 1e-4, h_min = 0.15 m; no routing diversity loss (one expert, no routing).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from eco.config import ConfigError, from_dict, load_yaml, merge, to_dict
from eco.rl import PPOConfig
from eco.sim import SimConfig
from eco.tasks.config import DemoRewardConfig
from eco.tasks.demo import Demo

#: The PPO settings of the paper's selected pretraining (Table 6); batch size, steps per epoch
#: and clipping as the base tasks' (``PPOConfig`` defaults).
PRETRAIN_PPO = PPOConfig(gamma=0.99, gae_lambda=0.95, entropy_weight=0.01, diversity_weight=0.0,
                         actor_lr=6e-5, critic_lr=6e-5, learning_epochs=1)


@dataclasses.dataclass(frozen=True)
class ValidationConfig:
    """Validation episodes: they pick the checkpoint that is kept (the paper's selection by
    validation return)."""

    every: int = 5
    """Validate after every this many iterations, and after the last one."""
    robots: int = 4
    """Copies of the demo in the validation rollout; copy i has held-out seed i (its voxel sample,
    and its action sampling when not ``deterministic``), disjoint from the training streams."""
    deterministic: bool = True
    """Take each joint's most probable action (the evaluation rollout of ``eco.run``); False:
    sample actions from the held-out seeds."""
    seconds: float | None = None
    """Validation episode length [s]; None: ``episode_seconds``."""
    min_upright_fraction: float = 0.0
    """The paper selects by validation return "and qualitative stability, i.e. sustained forward
    motion without frequent falls": a validation whose torso is upright (``reward.eta_cos``) for
    less than this fraction of its steps only counts if no validation so far reached it; among
    validations of the same standing the higher return wins (``better_validation``). 0: by return
    alone."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_upright_fraction <= 1.0:
            raise ValueError(f"validation.min_upright_fraction must be in [0, 1], got {self.min_upright_fraction}")
        if self.every < 1 or self.robots < 1:
            raise ValueError(f"validation.every and validation.robots must be >= 1, got {self.every} and {self.robots}")


@dataclasses.dataclass(frozen=True)
class GaitWarmStart:
    """Settings of the gait warm start (``eco.run.pretrain.gait``: not in the paper); ``candidates: 0`` is off."""

    candidates: int = 0
    """Random open-loop gaits tried; 0: no warm start (the paper's pretraining)."""
    periods: tuple[int, ...] = (4, 5, 6, 8, 10, 12)
    """Gait periods drawn from [control steps] (at 10 Hz: 0.4-1.2 s)."""
    amplitude: tuple[float, float] = (0.3, 1.6)
    """Range of each joint's amplitude [rad] (uniform)."""
    offset: tuple[float, float] = (-1.0, 1.0)
    """Range of each joint's mean target angle [rad] (uniform)."""
    search_seconds: float = 10.0
    """Length of each candidate's rollout [s]."""
    search_copies: int = 32
    """Candidates rolled out side by side (one simulation of this many copies per batch)."""
    noise: float = 0.2
    """Per joint and step, the probability that a noisy copy (the second half) takes a random action."""
    imitation_seconds: float = 10.0
    """Length of the imitation rollout on the training copies [s]."""
    steps: int = 300
    """Gradient steps of the imitation (actor and critic, Adam)."""
    batch_size: int = 128
    """Samples (robot-steps) per imitation step, drawn with replacement."""
    lr: float = 1e-3
    """Adam's learning rate for the imitation (its own optimisers: PPO's start fresh after it)."""

    def __post_init__(self) -> None:
        if self.candidates < 0 or self.search_copies < 1 or self.steps < 0 or self.batch_size < 1:
            raise ValueError("warm_start.candidates and .steps must be >= 0, .search_copies and .batch_size >= 1, got "
                             f"{self.candidates}, {self.steps}, {self.search_copies}, {self.batch_size}")
        if not self.periods or min(self.periods) < 2:
            raise ValueError(f"warm_start.periods must be a non-empty list of periods >= 2 control steps, got {self.periods}")
        if not 0.0 <= self.noise <= 1.0:
            raise ValueError(f"warm_start.noise must be a probability in [0, 1], got {self.noise}")
        if self.search_seconds <= 0 or self.imitation_seconds <= 0:
            raise ValueError("warm_start.search_seconds and .imitation_seconds must be positive")


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    """Pretraining one expert on copies of a demo body (Appx. B)."""

    seed: int = 0
    """Seed of everything (``eco.run.config.run_seeds``: PPO's generator, the training voxel
    sample, torch's global generator, ...); ``ppo.seed`` follows it. Validation seeds: see
    ``validation_seeds``."""
    device: str = "cpu"
    """cpu or cuda (or cuda:N)."""
    torch_threads: int = 1
    """CPU threads of torch; 0 keeps torch's default."""
    cuda_graphs: bool = True
    """CUDA: acting steps replay CUDA graphs (``eco.run.config.RunConfig.cuda_graphs``)."""
    demo: str = "quadruped-radial-8dof"
    """The demo body (``eco.morph.demo_names()``)."""
    grid: int = 16
    """Voxel grid the demo is drawn on (the evolution run's)."""
    voxel_size: float | None = None
    """Voxel edge [m]; None: 0.64 m / grid (the run config's)."""
    vae_checkpoint: str = "shipped"
    """The evolution run's VAE (read for its latent size only, so that the expert's mixture
    matches the run's); ``shipped``: the one that ships for ``grid``."""
    policy_preset: str = "reduced-4"
    """Controller preset whose expert architecture is trained (``eco.run.config.POLICY_PRESETS``):
    the saved expert plugs into a run with this preset as expert 0."""
    policy: dict = dataclasses.field(default_factory=dict)
    """Overrides of the controller config, as ``eco.run``'s ``policy``."""
    robots: int = 8
    """Copies of the demo rolled out in parallel per iteration."""
    iterations: int = 200
    """Rollout + PPO update rounds (the paper: as many as the base task's generations x learning
    epochs, 120 x 5)."""
    episode_seconds: float = 10.0
    """Training episode length [s]."""
    voxel_samples: int = 512
    """Voxels per robot fed to the controller (fixed sample, as ``eco.run``'s)."""
    reward: DemoRewardConfig = DemoRewardConfig()
    """Eq. 10's weights and thresholds."""
    ppo: PPOConfig = PRETRAIN_PPO
    """PPO (the paper's Table 6 values); ``learning_epochs`` is not used (one update per iteration)."""
    validation: ValidationConfig = ValidationConfig()
    """Validation episodes and checkpoint selection."""
    sim: SimConfig = SimConfig()
    """Physics; ``voxel_size`` follows the config's, ``terrain`` is flat."""
    warm_start: GaitWarmStart = GaitWarmStart()
    """Gait warm start before the first PPO iteration (``eco.run.pretrain.gait``; not in the
    paper); the default (``candidates: 0``) is off."""
    bootstrap_time_limit: bool = False
    """The episode's end is a time limit, not a terminal state: end the returns and advantages
    with gamma V(s_T) of the state after the last step instead of 0 (Pardo et al. 2018). False:
    every episode ends in a terminal state, as ``eco.run``'s PPO treats them (the paper's
    implementation). The critic does not see the time left, so without it V must guess a return
    that shrinks towards the episode's end."""
    checkpoint_every: int = 1
    """Write ``checkpoints/last.pt`` after every this many iterations (and after the last)."""
    time_limit_minutes: float | None = None
    """Wall-clock budget [min]: once an iteration ends past it, the run validates, checkpoints and
    stops (status ``finished``, ``stopped: time_limit`` in run.json) before ``iterations``; the
    iteration reached is in the history and the expert's sidecar. None: no limit. A run stopped
    so depends on the machine's speed; rerun it with ``iterations`` set to the iteration reached
    (and no limit) to repeat it."""

    @property
    def resolved_voxel_size(self) -> float:
        return self.voxel_size if self.voxel_size is not None else 0.64 / self.grid

    @property
    def task(self) -> Demo:
        """The demo task (``eco.tasks.demo``) under this config's ``reward`` weights: the
        pretraining's per-step reward, terrain and motors."""
        return Demo(self.reward)

    @property
    def generations(self) -> int:
        """``iterations``, under the name ``eco.sweep`` reads a trial's length by."""
        return self.iterations

    @property
    def control_steps(self) -> int:
        return max(1, round(self.episode_seconds * self.sim.control_hz))

    @property
    def validation_steps(self) -> int:
        seconds = self.validation.seconds if self.validation.seconds is not None else self.episode_seconds
        return max(1, round(seconds * self.sim.control_hz))


def validation_seeds(seed: int, count: int) -> list[int]:
    """The held-out seeds of the validation copies: ``SeedSequence(seed, spawn_key=(1000 + i,))``,
    i < count, 63 bits each. ``run_seeds`` uses spawn keys 0..6, so these never meet a training
    stream."""
    return [int(np.random.SeedSequence(seed, spawn_key=(1000 + i,)).generate_state(2, np.uint64)[0] >> np.uint64(1))
            for i in range(count)]


def finalize(config: PretrainConfig) -> PretrainConfig:
    """Check ranges and fill the derived fields (voxel size, ``ppo.seed`` from ``seed``)."""
    from eco.morph import demo_names
    from eco.run.checks import check_substep
    from eco.run.config import POLICY_PRESETS, run_seeds

    if config.demo not in demo_names():
        raise ConfigError(f"demo {config.demo!r} is not one of {', '.join(demo_names())}")
    if config.policy_preset not in POLICY_PRESETS:
        raise ConfigError(f"policy_preset {config.policy_preset!r} is not one of {', '.join(POLICY_PRESETS)}")
    for name in ("robots", "iterations", "voxel_samples", "checkpoint_every"):
        if getattr(config, name) < 1:
            raise ConfigError(f"{name} must be at least 1, got {getattr(config, name)}")
    if config.time_limit_minutes is not None and config.time_limit_minutes <= 0:
        raise ConfigError(f"time_limit_minutes must be positive or null, got {config.time_limit_minutes}")
    if config.episode_seconds <= 0:
        raise ConfigError(f"episode_seconds must be positive, got {config.episode_seconds}")
    if not config.device.startswith(("cpu", "cuda")):
        raise ConfigError(f"device must be cpu or cuda, got {config.device!r}")
    ppo_seed = run_seeds(config.seed).ppo
    if config.ppo.seed not in (PPOConfig().seed, ppo_seed):
        raise ConfigError(f"ppo.seed = {config.ppo.seed} is set, but seed decides it (seed = {config.seed} gives "
                          f"{ppo_seed}); drop ppo.seed and choose the trial with seed")
    a = config.resolved_voxel_size
    config = dataclasses.replace(config, voxel_size=a, ppo=dataclasses.replace(config.ppo, seed=ppo_seed),
                                 sim=dataclasses.replace(config.sim, terrain=Demo.terrain, voxel_size=a))
    check_substep(config)  # a stiffness whose stable substep is below the bound: refused with the estimate
    return config


def config_from_dict(data: dict[str, Any]) -> PretrainConfig:
    """A finalized ``PretrainConfig`` from a (resolved or partial) mapping; bad keys and values
    raise ``ConfigError`` naming them."""
    try:
        # onto the full default tree: a partial ``ppo`` block keeps ``PRETRAIN_PPO``'s values, not
        # ``PPOConfig``'s (from_dict alone would build the block from the class defaults)
        return finalize(from_dict(PretrainConfig, merge(to_dict(PretrainConfig()), data)))
    except ValueError as err:
        if isinstance(err, ConfigError):
            raise
        raise ConfigError(str(err)) from err


def load_pretrain_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> PretrainConfig:
    """Defaults <- YAML ``path`` <- ``overrides``; finalized."""
    data = load_yaml(path) if path is not None else {}
    if overrides:
        data = merge(data, overrides)
    return config_from_dict(data)

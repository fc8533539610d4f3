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

from eco.config import (
    AT_LEAST_1,
    DEVICE,
    FRACTION,
    NON_NEGATIVE,
    POSITIVE,
    ConfigError,
    at_least,
    check_config,
    check_fields,
    checked,
    each,
    from_dict,
    invariant,
    load_yaml,
    merge,
    one_of,
    rule,
    to_dict,
)
from eco.morph import demo_names
from eco.morph.spec import design_voxel_size
from eco.policy import POLICY_PRESETS
from eco.rl import PPOConfig
from eco.sim import SimConfig, control_steps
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

    every: int = invariant(5, AT_LEAST_1)
    """Validate after every this many iterations, and after the last one."""
    robots: int = invariant(4, AT_LEAST_1)
    """Copies of the demo in the validation rollout; copy i has held-out seed i (its voxel sample,
    and its action sampling when not ``deterministic``), disjoint from the training streams."""
    deterministic: bool = True
    """Take each joint's most probable action (the evaluation rollout of ``eco.run``); False:
    sample actions from the held-out seeds."""
    seconds: float | None = checked(None, POSITIVE)
    """Validation episode length [s]; None: ``episode_seconds``."""
    min_upright_fraction: float = invariant(0.0, FRACTION)
    """The paper selects by validation return "and qualitative stability, i.e. sustained forward
    motion without frequent falls": a validation whose torso is upright (``reward.eta_cos``) for
    less than this fraction of its steps only counts if no validation so far reached it; among
    validations of the same standing the higher return wins (``better_validation``). 0: by return
    alone."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class GaitWarmStart:
    """Settings of the gait warm start (``eco.run.pretrain.gait``: not in the paper); ``candidates: 0`` is off."""

    candidates: int = invariant(0, NON_NEGATIVE)
    """Random open-loop gaits tried; 0: no warm start (the paper's pretraining)."""
    periods: tuple[int, ...] = invariant((4, 5, 6, 8, 10, 12), rule(len, "needs at least one period"), each(at_least(2, " control steps")))
    """Gait periods drawn from [control steps] (at 10 Hz: 0.4-1.2 s)."""
    amplitude: tuple[float, float] = (0.3, 1.6)
    """Range of each joint's amplitude [rad] (uniform)."""
    offset: tuple[float, float] = (-1.0, 1.0)
    """Range of each joint's mean target angle [rad] (uniform)."""
    search_seconds: float = invariant(10.0, POSITIVE)
    """Length of each candidate's rollout [s]."""
    search_copies: int = invariant(32, AT_LEAST_1)
    """Candidates rolled out side by side (one simulation of this many copies per batch)."""
    noise: float = invariant(0.2, FRACTION)
    """Per joint and step, the probability that a noisy copy (the second half) takes a random action."""
    imitation_seconds: float = invariant(10.0, POSITIVE)
    """Length of the imitation rollout on the training copies [s]."""
    steps: int = invariant(300, NON_NEGATIVE)
    """Gradient steps of the imitation (actor and critic, Adam)."""
    batch_size: int = invariant(128, AT_LEAST_1)
    """Samples (robot-steps) per imitation step, drawn with replacement."""
    lr: float = 1e-3
    """Adam's learning rate for the imitation (its own optimisers: PPO's start fresh after it)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    """Pretraining one expert on copies of a demo body (Appx. B)."""

    seed: int = checked(0, NON_NEGATIVE)
    """Seed of everything (``eco.run.config.run_seeds``: PPO's generator, the training voxel
    sample, torch's global generator, ...); ``ppo.seed`` follows it. Validation seeds: see
    ``validation_seeds``."""
    device: str = checked("cpu", DEVICE)
    """cpu or cuda (or cuda:N)."""
    torch_threads: int = checked(1, NON_NEGATIVE)
    """CPU threads of torch; 0 keeps torch's default."""
    cuda_graphs: bool = True
    """CUDA: acting steps replay CUDA graphs (``eco.run.config.RunConfig.cuda_graphs``)."""
    demo: str = checked("quadruped-radial-8dof", one_of(demo_names))
    """The demo body (``eco.morph.demo_names()``)."""
    grid: int = 16
    """Voxel grid the demo is drawn on (the evolution run's)."""
    voxel_size: float | None = checked(None, POSITIVE)
    """Voxel edge [m]; None: 0.64 m / grid (``eco.morph.spec.design_voxel_size``, as the run
    config's). The resolved config holds the value."""
    vae_checkpoint: str = "shipped"
    """The evolution run's VAE (read for its latent size only, so that the expert's mixture
    matches the run's); ``shipped``: the one that ships for ``grid``."""
    policy_preset: str = checked("reduced-4", one_of(tuple(POLICY_PRESETS)))
    """Controller preset whose expert architecture is trained (``eco.policy.POLICY_PRESETS``):
    the saved expert plugs into a run with this preset as expert 0."""
    policy: dict = dataclasses.field(default_factory=dict)
    """Overrides of the controller config, as ``eco.run``'s ``policy``."""
    robots: int = checked(8, AT_LEAST_1)
    """Copies of the demo rolled out in parallel per iteration."""
    iterations: int = checked(200, AT_LEAST_1)
    """Rollout + PPO update rounds (the paper: as many as the base task's generations x learning
    epochs, 120 x 5)."""
    episode_seconds: float = checked(10.0, POSITIVE)
    """Training episode length [s]."""
    voxel_samples: int = checked(512, AT_LEAST_1)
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
    checkpoint_every: int = checked(1, AT_LEAST_1)
    """Write ``checkpoints/last.pt`` after every this many iterations (and after the last)."""
    time_limit_minutes: float | None = checked(None, POSITIVE)
    """Wall-clock budget [min]: once an iteration ends past it, the run validates, checkpoints and
    stops (status ``finished``, ``stopped: time_limit`` in run.json) before ``iterations``; the
    iteration reached is in the history and the expert's sidecar. None: no limit. A run stopped
    so depends on the machine's speed; rerun it with ``iterations`` set to the iteration reached
    (and no limit) to repeat it."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)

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
        """Control steps of a training episode [-] (``eco.sim.control_steps``)."""
        return control_steps(self.episode_seconds, self.sim.control_hz)

    @property
    def validation_steps(self) -> int:
        """Control steps of a validation episode [-]: ``validation.seconds``, else ``episode_seconds``."""
        seconds = self.validation.seconds if self.validation.seconds is not None else self.episode_seconds
        return control_steps(seconds, self.sim.control_hz)


def validation_seeds(seed: int, count: int) -> list[int]:
    """The held-out seeds of the validation copies: ``SeedSequence(seed, spawn_key=(1000 + i,))``,
    i < count, 63 bits each. ``run_seeds`` uses spawn keys 0..6, so these never meet a training
    stream."""
    return [int(np.random.SeedSequence(seed, spawn_key=(1000 + i,)).generate_state(2, np.uint64)[0] >> np.uint64(1))
            for i in range(count)]


def finalize(config: PretrainConfig) -> PretrainConfig:
    """Refuse a bad ``policy`` block, a ``ppo.seed`` that ``seed`` does not give and an impossible
    substep, and fill in the derived fields: the voxel size [m] (``voxel_size``, or
    ``design_voxel_size(grid)``) into the config and its ``sim``, ``sim.terrain`` the demo task's,
    ``ppo.seed`` from ``seed``. Every field's rule is checked first (``eco.config.check_config``)."""
    from eco.run.checks import check_substep
    from eco.run.config import resolved_policy, run_seeds

    check_config(config)
    resolved_policy(config)  # a bad policy block (key, type, width) is refused here, before any work
    ppo_seed = run_seeds(config.seed).ppo
    if config.ppo.seed not in (PPOConfig().seed, ppo_seed):
        raise ConfigError(f"ppo.seed = {config.ppo.seed} is set, but seed decides it (seed = {config.seed} gives "
                          f"{ppo_seed}); drop ppo.seed and choose the trial with seed")
    a = config.voxel_size if config.voxel_size is not None else design_voxel_size(config.grid)
    config = dataclasses.replace(config, voxel_size=a, ppo=dataclasses.replace(config.ppo, seed=ppo_seed),
                                 sim=dataclasses.replace(config.sim, terrain=Demo.terrain, voxel_size=a))
    check_substep(config)  # a stiffness whose stable substep is below the bound: refused with the estimate
    return config


def config_from_dict(data: dict[str, Any]) -> PretrainConfig:
    """A finalized ``PretrainConfig`` from a (resolved or partial) mapping; bad keys and values
    raise ``ConfigError`` naming them."""
    # onto the full default tree: a partial ``ppo`` block keeps ``PRETRAIN_PPO``'s values, not
    # ``PPOConfig``'s (from_dict alone would build the block from the class defaults)
    return finalize(from_dict(PretrainConfig, merge(to_dict(PretrainConfig()), data)))


def load_pretrain_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> PretrainConfig:
    """Defaults <- YAML ``path`` <- ``overrides``; finalized."""
    data = load_yaml(path) if path is not None else {}
    if overrides:
        data = merge(data, overrides)
    return config_from_dict(data)

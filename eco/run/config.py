"""The run's configuration: one frozen dataclass tree, YAML files and ``key=value`` overrides on top.

Resolution order: the dataclass defaults <- the YAML file (``--config``, else the embedded
``configs/default.yaml``) <- command-line ``key=value`` overrides <- ``--seed``/``--device``.
Unknown keys and wrong types fail before any work, naming the key. The resolved config is
written to the run directory and is all a resume needs.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

from eco.config import ConfigError, from_dict, load_yaml, merge, to_dict
from eco.evo import FitnessConfig, LatentSearchConfig
from eco.policy import PolicyConfig, paper_policy_config, tiny_policy_config
from eco.rl import PPOConfig
from eco.sim import SimConfig

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = REPO_ROOT / "configs" / "default.yaml"

POLICY_PRESETS = ("paper-1", "paper-2", "paper-4", "paper-8", "small-1", "small-4", "custom")


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """Evo by demo (Sect. 2.3): a predesigned body and/or a pretrained frozen expert."""

    name: str | None = None
    """Demo body plan (``eco.morph.demo_names()``) for the latent prior; None: no demo."""
    predesign: bool = False
    """Start CMA-ES at the demo's latent prior (Eq. 8) instead of the VAE's latent statistics."""
    prior_count: int = 128
    """Revoxelisations encoded for the prior (the paper: 128)."""
    pretrained_expert: str | None = None
    """Path of a pretrained expert (``GraphTransformerExpert.save``) frozen in as expert 0."""
    alpha: float = 2.0
    """Exponent of the compatibility score in the augmented fitness F * c^alpha (Eq. 9)."""


@dataclasses.dataclass(frozen=True)
class RecordConfig:
    """What the run records for the viewer."""

    best_rollout: bool = True
    """Replay each generation's best design alone and store its voxel frames."""
    frame_every: int = 1
    """Store one frame every this many control steps of the replay."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One co-optimisation run (Eqs. 1-2): CMA-ES over latents, PPO on the mixture."""

    seed: int = 0
    """Seed of everything (CMA-ES, voxel samples, PPO, torch)."""
    device: str = "cpu"
    """cpu or cuda (or cuda:N)."""
    task: Literal["flat", "upright", "potholes"] = "flat"
    """Flat Ground, Upright Locomotion or Potholes; ``sim.terrain`` and ``fitness.task`` follow it."""
    generations: int = 10
    """Generations to run (a resumed run continues up to this number)."""
    grid: int = 16
    """Voxel grid of the designs; must equal the VAE's."""
    voxel_size: float | None = None
    """Voxel edge [m]; None: 0.64 m / grid (a 64^3 body at 1 cm has the same size at any grid)."""
    vae_checkpoint: str = "shipped"
    """Path of the VAE checkpoint; ``shipped``: the one that ships for ``grid``."""
    episode_seconds: float = 10.0
    """Length of every rollout [s] (the reference: 10 s, 100 control steps at 10 Hz)."""
    voxel_samples: int = 5000
    """Voxels per robot fed to the controller (a fixed random sample, the reference: 5000)."""
    policy_preset: str = "small-4"
    """Controller preset: paper-1/2/4/8 (the paper's sizes, Table 3), small-1/small-4 (CPU sized),
    or custom (``policy`` as given). ``policy`` keys in the YAML override the preset."""
    policy: dict = dataclasses.field(default_factory=dict)
    """Overrides of the controller config (``eco.policy.PolicyConfig`` fields)."""
    ppo: PPOConfig = PPOConfig()
    """PPO (the paper: 5 learning epochs, batch 128, 40 steps per epoch)."""
    evo: LatentSearchConfig = LatentSearchConfig()
    """CMA-ES (the paper: population 64, 4 elites)."""
    fitness: FitnessConfig = FitnessConfig()
    """Rewards and fitness; ``task`` and ``voxel_size`` are set from the run's."""
    sim: SimConfig = SimConfig()
    """Physics; ``terrain`` and ``voxel_size`` are set from the run's."""
    demo: DemoConfig = DemoConfig()
    """Evo by demo."""
    record: RecordConfig = RecordConfig()
    """Recording for the viewer."""
    torch_threads: int = 1
    """CPU threads of torch; 0 keeps torch's default. One is fastest for this controller's many
    small segment operations (measured: 20x faster per scatter than two threads on a busy
    2-core machine), and it leaves the other cores to the simulation."""
    min_valid_fraction: float = 0.5
    """Below this fraction of valid designs the generation is recorded as degenerate (the
    reference refused such generations); it still runs on the valid designs it has."""

    @property
    def resolved_voxel_size(self) -> float:
        return self.voxel_size if self.voxel_size is not None else 0.64 / self.grid

    @property
    def control_steps(self) -> int:
        return max(1, round(self.episode_seconds * self.sim.control_hz))


def _preset_policy(preset: str, latent_dim: int) -> PolicyConfig:
    if preset.startswith("paper-"):
        return paper_policy_config(int(preset.split("-")[1]), latent_dim)
    if preset.startswith("small-"):
        return tiny_policy_config(expert_count=int(preset.split("-")[1]), latent_dim=latent_dim, voxel_pooling="sparse", width=32)
    return PolicyConfig(latent_dim=latent_dim)


def policy_config(config: RunConfig, latent_dim: int) -> PolicyConfig:
    """The controller config: the preset, the run's ``policy`` overrides, the VAE's latent size."""
    if config.policy_preset not in POLICY_PRESETS:
        raise ConfigError(f"policy_preset {config.policy_preset!r} is not one of {', '.join(POLICY_PRESETS)}")
    base = to_dict(_preset_policy(config.policy_preset, latent_dim))
    merged = merge(base, dict(config.policy))
    if merged.get("latent_dim", latent_dim) != latent_dim:
        raise ConfigError(f"policy.latent_dim = {merged['latent_dim']} but the VAE's latent size is {latent_dim}; drop the key")
    merged["latent_dim"] = latent_dim
    return from_dict(PolicyConfig, merged, "policy")


def finalize(config: RunConfig) -> RunConfig:
    """Make the derived fields consistent (terrain and fitness follow the task, voxel size) and check ranges."""
    if config.generations < 1:
        raise ConfigError(f"generations must be at least 1, got {config.generations}")
    if config.grid < 16:
        raise ConfigError(f"grid must be at least 16, got {config.grid}")
    if config.episode_seconds <= 0:
        raise ConfigError(f"episode_seconds must be positive, got {config.episode_seconds}")
    if config.voxel_samples < 1:
        raise ConfigError(f"voxel_samples must be at least 1, got {config.voxel_samples}")
    if not config.device.startswith(("cpu", "cuda")):
        raise ConfigError(f"device must be cpu or cuda, got {config.device!r}")
    if config.demo.predesign and config.demo.name is None:
        raise ConfigError("demo.predesign is true but demo.name is not set; name a demo (eco.morph.demo_names())")
    a = config.resolved_voxel_size
    terrain = "potholes" if config.task == "potholes" else "flat"
    return dataclasses.replace(
        config,
        voxel_size=a,
        sim=dataclasses.replace(config.sim, terrain=terrain, voxel_size=a),
        fitness=dataclasses.replace(config.fitness, task=config.task, voxel_size=a),
    )


def load_run_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> RunConfig:
    """Defaults <- YAML (``path`` or the embedded default) <- overrides; finalized."""
    data = load_yaml(path if path is not None else DEFAULT_CONFIG)
    if overrides:
        data = merge(data, overrides)
    return finalize(from_dict(RunConfig, data))


def config_from_dict(data: dict[str, Any]) -> RunConfig:
    """A RunConfig from a resolved dict (as written to a run directory)."""
    return finalize(from_dict(RunConfig, data))

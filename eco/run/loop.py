"""The co-optimisation loop (Sect. 2.1): CMA-ES on the slow timescale, PPO on the fast one.

``Run`` owns the VAE, the controller and its learner, the latent search and the run directory.
Each generation: ask -> ``evaluate_generation`` -> tell -> write arrays, rollout, history line,
TensorBoard scalars, then the checkpoint (atomically, last: a generation counts once its
checkpoint exists). ``Run.resume`` reloads everything, RNG states included, so that on CPU a
resumed run writes the same history as one that was never interrupted.

Every random stream is seeded from ``config.seed`` through ``eco.run.config.run_seeds`` (the
mapping is documented there), so that trials with different seeds are independent and the same
seed gives the same run, bit for bit on CPU.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eco import statefile, tasks
from eco.config import ConfigError, to_dict
from eco.evo import LatentSearch
from eco.genome import CheckpointError, demo_prior, load_vae, shipped_checkpoint
from eco.morph import demo_design
from eco.policy import Critic, MixturePolicy
from eco.rl import PPO
from eco.run.config import (RunConfig, check_resume_config, config_from_dict, policy_config,
                            pretrained_expert_path)
from eco.run.generation import GenerationResult, evaluate_generation, routing_summary
from eco.run.process import (check_device, create_run_directory, prepare_process, resume_run_directory,  # noqa: F401
                             start_run_directory,
                             rng_states as _rng_states, seed_global_streams, set_rng_states as _set_rng_states)
from eco.progress import Progress
from eco.rundir import tensorboard_writer
from eco.rundata import GenerationRecord, generation_arrays
from eco.run.rundir import RunDirectory

CHECKPOINT_VERSION = 2
CHECKPOINT_FORMAT = "eco.run.checkpoint/2"
"""``checkpoints/last.pt`` is an ``eco.statefile`` of this format (version 1 was a torch pickle)."""


def vae_path(config: RunConfig) -> Path:
    return shipped_checkpoint(config.grid) if config.vae_checkpoint == "shipped" else Path(config.vae_checkpoint)


def load_run_vae(config: RunConfig):
    """The run's VAE, refusing one whose grid differs from the config's."""
    path = vae_path(config)
    try:
        return load_vae(path, device=config.device, expect_grid=config.grid)
    except CheckpointError as err:
        raise ConfigError(str(err) if str(path) in str(err) else f"VAE checkpoint {path}: {err}") from err


def _nanmean(values: np.ndarray | None) -> float | None:
    """Mean over the finite entries; None when there are none (or no array)."""
    if values is None or not np.any(np.isfinite(values)):
        return None
    return float(np.nanmean(values))


def started_config(run_dir: RunDirectory, format: str = CHECKPOINT_FORMAT) -> dict[str, Any] | None:
    """The resolved config kept in the run's checkpoint (the one it was started with; ``format``:
    the checkpoint's, the pretraining's too); None when there is no checkpoint, it cannot be read
    (``_load_checkpoint`` then says why) or it has no copy (written by an older eco)."""
    if not run_dir.checkpoint_path.is_file():
        return None
    try:
        state = statefile.read(run_dir.checkpoint_path, format)
    except statefile.StateFileError:
        return None
    config = state.get("config") if isinstance(state, dict) else None
    return config if isinstance(config, dict) else None


class Run:
    """A run in a run directory; build with ``Run.start`` or ``Run.resume``."""

    def __init__(self, config: RunConfig, run_dir: RunDirectory):
        self.config = config
        self.dir = run_dir
        self.seeds = prepare_process(config)  # device check, torch threads, deterministic, seeds, global streams
        if config.ppo.seed != self.seeds.ppo:
            raise ConfigError(f"ppo.seed = {config.ppo.seed} but seed = {config.seed} gives {self.seeds.ppo}; "
                              "build the config with eco.run.config.load_run_config or finalize")
        self.vae = load_run_vae(config)
        self.latent_dim = int(self.vae.latent_mean.shape[0])
        self.policy_config = policy_config(config, self.latent_dim)
        device = torch.device(config.device)
        self.policy = MixturePolicy(self.policy_config).to(device)
        self.critic = Critic(self.policy_config.critic).to(device)
        expert = pretrained_expert_path(config)
        if expert is not None:
            self.policy.load_expert(0, expert, freeze=True)  # refuses a file of NaN or infinite weights
        self.learner = PPO(self.policy, self.critic, config.ppo, cuda_graphs=config.cuda_graphs)  # its generator: seeds.ppo
        mean, std = self.vae.latent_prior()
        if config.demo.predesign:
            labels = demo_design(config.demo.name, config.grid)
            mean, std = demo_prior(self.vae, labels, count=config.demo.prior_count, seed=self.seeds.demo_prior)
            std = np.maximum(std, 1e-6)
        self.search = LatentSearch(mean, std, config.evo, seed=self.seeds.cmaes)
        self.rng = np.random.default_rng(self.seeds.voxel_samples)
        self.generation = 0
        self._writer = None
        self.notes: list[str] = []

    # ---- construction ------------------------------------------------------------------------
    @classmethod
    def start(cls, config: RunConfig, out: str | Path) -> "Run":
        """A new run in ``out`` (refused if it exists and is not empty), created atomically and locked."""
        # everything that can refuse the config (device, VAE grid, controller) runs before the
        # directory is created
        return start_run_directory(out, lambda run_dir: cls(config, run_dir), lambda run: dict(
            latent_dim=run.latent_dim, expert_count=run.policy_config.expert_count, grid=config.grid,
            voxel_size=config.voxel_size, task=config.task))

    @classmethod
    def resume(cls, path: str | Path, device: str | None = None) -> "Run":
        """Continue the run in ``path`` from its last checkpoint (or from the start if it has none).

        Takes the run's writer lock first (a second writer is refused), then removes temporary
        files of killed writes, loads and checks the checkpoint (digest, generation), and keeps
        every intact history line of the generations it counts; what it repaired is printed."""
        def make(data, run_dir: RunDirectory) -> "Run":
            # an edited config.yaml may change only RESUME_MAY_CHANGE keys (generations, device, ...)
            check_resume_config(data, started_config(run_dir), run_dir.read_status(), run_dir.path)
            return cls(config_from_dict(data), run_dir)

        return resume_run_directory(path, device, make, lambda run: run.generation)

    # ---- checkpoints -----------------------------------------------------------------------------
    def _save_checkpoint(self) -> None:
        state = {
            "version": CHECKPOINT_VERSION,
            "generation": self.generation,
            "learner": self.learner.state_dict(),
            "search": self.search.state_dict(),
            "loop_rng": self.rng.bit_generator.state,
            "rng": _rng_states(),
            "vae_sha256": self.vae.digest,
            "config": to_dict(self.config),  # what the run was started with: a resume refuses edits to it
        }
        # plain values and tensors only, digest-checked (eco.statefile): a checkpoint cannot carry code
        statefile.write(self.dir.checkpoint_path, state, CHECKPOINT_FORMAT)

    def _load_checkpoint(self) -> None:
        path = self.dir.checkpoint_path
        try:
            state = statefile.read(path, CHECKPOINT_FORMAT)
        except statefile.StateFileError as err:
            if "pickle" in str(err):
                raise ConfigError(f"checkpoint: {err}. If this run directory is yours, convert it once: "
                                  f"eco upgrade {self.dir.path} --trust") from None
            raise ConfigError(f"checkpoint: {err}; nothing was loaded or changed. Restore the file from a copy, "
                              f"or start the run again (python -m eco.run --config {self.dir.config_path} --out NEW_DIR)") from None
        if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
            raise ConfigError(f"checkpoint {path} has version {state.get('version') if isinstance(state, dict) else '?'}, "
                              f"this eco reads {CHECKPOINT_VERSION}")
        generation = state.get("generation")
        if not isinstance(generation, int) or isinstance(generation, bool) or not 0 <= generation <= self.config.generations:
            raise ConfigError(f"checkpoint {path} counts generation {generation!r}, outside 0..{self.config.generations} "
                              f"(generations in {self.dir.config_path}); the file is not this run's")
        bad = statefile.first_non_finite(state.get("learner"))
        if bad is not None:  # NaN weights would only fail later, deep in action sampling
            raise ConfigError(f"checkpoint {path} holds NaN or infinite values in learner.{bad} (the controller's "
                              "weights or optimiser state): it is damaged, or the run diverged before it was written; "
                              "nothing was loaded or changed. Restore the file from a copy, or start the run again "
                              f"(python -m eco.run --config {self.dir.config_path} --out NEW_DIR)")
        started = state.get("vae_sha256")  # absent in checkpoints written before it was recorded
        if started is not None and started not in self.vae.digests:  # a converted file keeps its old digest
            raise ConfigError(
                f"run {self.dir.path} was started with a VAE checkpoint of SHA-256 {started[:16]}..., but "
                f"{vae_path(self.config)} now has SHA-256 {self.vae.digest[:16]}... (retrained, re-exported, or a "
                "newer shipped model): the run's CMA-ES state lives in the other model's latent space. Restore that "
                f"file and point vae_checkpoint in {self.dir.config_path} at it, or start a new run"
            )
        try:
            self.learner.load_state_dict(state["learner"])
            search = LatentSearch.from_state_dict(state["search"])
            self.rng.bit_generator.state = state["loop_rng"]
            _set_rng_states(state["rng"])
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as err:
            raise ConfigError(f"checkpoint {path} does not fit this run ({type(err).__name__}: {str(err)[:300]})") from None
        if search.generation != generation or search.dimension != self.latent_dim:
            raise ConfigError(f"checkpoint {path} counts generation {generation} but holds a CMA-ES state of "
                              f"{search.generation} generations in {search.dimension} dimensions (this run: {self.latent_dim})")
        self.search = search
        self.generation = generation

    # ---- one generation ---------------------------------------------------------------------------
    def _writer_(self):
        if self._writer is None:
            self._writer = tensorboard_writer(self.dir.tensorboard_path, self.generation)
        return self._writer or None

    def step(self, progress: Progress | None = None) -> GenerationRecord:
        """Run one generation; returns its history record."""
        g = self.generation
        start = time.perf_counter()
        samples, elites = self.search.ask()
        latents = np.concatenate([samples, elites]) if len(elites) else samples
        result = evaluate_generation(latents, self.vae, self.learner, self.config, self.rng, progress)
        population = samples.shape[0]
        self.search.tell(result.fitness[:population], result.fitness[population:])
        self.generation += 1
        record = self._record(g, latents, population, result, time.perf_counter() - start)
        self._write(g, latents, population, result, record)
        return record

    def _record(self, g: int, latents, population: int, result: GenerationResult, wall: float) -> GenerationRecord:
        """The generation's history record (``wall``: its wall time [s])."""
        fitness = result.raw_fitness
        finite = fitness[np.isfinite(fitness)]
        peak = result.peak_fitness[result.valid]
        record = {
            "generation": g,
            "fitness": fitness,
            "told_fitness": result.fitness,
            "peak_fitness": result.peak_fitness,
            "rollout_fitness": result.rollout_fitness,
            "rollout_distance": result.rollout_distance,
            "rollout_low_fraction": result.rollout_low_fraction,
            "valid": result.valid,
            "reason": result.reason,
            "is_elite": [i >= population for i in range(len(fitness))],
            "routing": result.routing,
            "best_fitness": float(finite.max()) if finite.size else None,
            "mean_fitness": float(finite.mean()) if finite.size else None,
            "mean_peak_fitness": float(peak.mean()) if peak.size else None,
            "best_index": result.best,
            "valid_fraction": float(np.mean(result.valid)),
            "degenerate": bool(np.mean(result.valid) < self.config.min_valid_fraction),
            "diverged": int(sum(r == "diverged" for r in result.reason)),
            "sigma": self.search.sigma,
            "effective_limb_count": float(np.nanmean(result.effective_limb_count)) if np.any(np.isfinite(result.effective_limb_count)) else None,
            "mass_bias": _nanmean(result.mass_bias),
            "mass_bias_m": _nanmean(result.mass_bias_m),
            "mass_bias_fraction": _nanmean(result.mass_bias_fraction),
            "ppo": result.ppo,
            "seconds": dict(result.seconds, total=wall),
        }
        record.update(routing_summary(result.routing))
        return GenerationRecord.new(**record)

    def _write(self, g: int, latents, population: int, result: GenerationResult, record: GenerationRecord) -> None:
        self.dir.save_generation(g, **generation_arrays(
            latents=latents, labels=result.labels, fitness=result.raw_fitness, told_fitness=result.fitness,
            rollout_fitness=result.rollout_fitness, peak_fitness=result.peak_fitness, valid=result.valid,
            reason=result.reason, is_elite=np.arange(len(latents)) >= population, routing=result.routing,
            effective_limb_count=result.effective_limb_count, mass_bias=result.mass_bias,
            mass_bias_m=result.mass_bias_m, mass_bias_fraction=result.mass_bias_fraction,
            rollout_distance=result.rollout_distance, rollout_low_fraction=result.rollout_low_fraction,
            joint_count=result.joint_count, record=record))
        if result.rollout is not None:
            self.dir.save_rollout(g, index=np.int64(result.best), **result.rollout)
        self.dir.append_history(record)
        writer = self._writer_()
        if writer is not None:
            for key in ("best_fitness", "mean_fitness", "mean_peak_fitness", "valid_fraction", "sigma", "gate_entropy", "effective_limb_count", "mass_bias", "mass_bias_m", "mass_bias_fraction"):
                if record.get(key) is not None:
                    writer.add_scalar(f"evo/{key}", record.get(key), g)
            for k, usage in enumerate(record.expert_usage):  # None: NaN in the record (JSON null)
                writer.add_scalar(f"routing/expert_{k}", float("nan") if usage is None else usage, g)
            if record.ppo:
                for key, value in record.ppo[-1].items():
                    if isinstance(value, (int, float)) and np.isfinite(value):
                        writer.add_scalar(f"ppo/{key}", value, g)
            for key, value in record.seconds.items():
                writer.add_scalar(f"seconds/{key}", value, g)
            writer.flush()
        self._save_checkpoint()

    def run(self, progress: Progress | None = None) -> list[dict[str, Any]]:
        """Generations up to ``config.generations``; returns the whole history.

        A full disk raises ``DiskFullError`` ("disk full at <path>") after marking the run
        ``stopped`` in run.json (what was written stays; resume once space is freed); an
        interruption (Ctrl-C) marks it ``stopped`` too."""
        own = progress is None
        progress = progress or Progress(self.config.generations, start=self.generation)
        try:
            while self.generation < self.config.generations:
                record = self.step(progress)
                best = record.best_fitness
                unit = tasks.get(self.config.task).fitness_unit
                head = f"best {best:.4f}{' ' + unit if unit else ''}" if best is not None else "no valid design"
                progress.generation_done(f"{head}, valid {record.valid_fraction:.2f}")
        except BaseException as err:
            full = self.dir.stop_for(err, resume=f"python -m eco.run --resume {self.dir.path}")
            if full is not None:
                raise full from err
            raise
        else:
            self.dir.write_status(status="finished", finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        finally:
            if own:
                progress.close()
            if self._writer:
                try:
                    self._writer.close()
                except OSError:
                    pass
            self.dir.release()
        return self.dir.read_history()


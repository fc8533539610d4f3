"""Pretraining one expert on copies of a demo body, in a run directory (``python -m eco.run.pretrain``).

Layout of the run directory::

    RUN/
      config.yaml          the resolved ``PretrainConfig`` (every field, defaults included)
      run.json             status, start/finish times, the command, the demo's joint count
      history.jsonl        one JSON object per iteration (``Pretraining.step``): ``iteration`` (from 1),
                           ``train`` and ``validation`` summaries (return, each weighted term's
                           episode sum, each component's mean, forward displacement, upright
                           fraction), ``ppo`` diagnostics, best validation so far, CPU and wall
                           seconds; ``generation`` (= iteration - 1) and ``best_fitness`` (= best
                           validation return) are what ``eco.sweep`` reads
      records/iteration_N.json  a copy of iteration N's history line, written before it: a resume
                           rebuilds a counted record whose line is damaged or lost from it
      checkpoints/last.pt  learner (actor, critic, both AdamW optimisers, PPO's generator), RNG
                           states, iteration, best validation so far, CPU seconds spent (atomic)
      expert.pt            the kept expert: best validation return so far (GraphTransformerExpert.save:
                           an ``eco.statefile``, no pickle; the file ``demo.pretrained_expert`` takes)
      expert.json          its sidecar: iteration, validation return and terms, cost, command
      tensorboard/         the history's scalars

Each iteration: one training rollout of ``robots`` copies (sampled actions, PPO's generator), one
PPO update (``ppo.steps_per_epoch`` minibatches of ``ppo.batch_size``), then, every
``validation.every`` iterations and after the last, a validation rollout on held-out seeds; a
better validation return than any before replaces ``expert.pt``. The order of writes is expert,
the record's copy, history line, TensorBoard, checkpoint: an iteration counts once its checkpoint exists. As with
``eco.run`` (``eco.run.process``), the directory is created atomically and has one writer (an OS
lock on ``.lock``; a second ``start`` or ``resume`` is refused naming the holder), and a resume
drops history lines written after the checkpoint and moves damaged ones, verbatim, to
``history.removed.jsonl``, keeping every intact record and rebuilding, from ``records/``, each
counted one whose line was damaged or lost. Every random stream is restored on resume, and
the simulation is reset before each rollout, so on the CPU a resumed run writes the same history
and the same expert as one never interrupted.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eco import statefile
from eco.config import ConfigError, to_dict
from eco.files import atomic_write_json, atomic_write_text, with_digest
from eco.run.pretrain.config import PretrainConfig, config_from_dict, validation_seeds
from eco.tasks.demo_reward import TERMS, DemoReward, weighted_terms
from eco.run.process import prepare_process, resume_run_directory, rng_states, set_rng_states, start_run_directory
from eco.run.rundir import RunDirectory
from eco.rundir import tensorboard_writer
from eco.rundata import HistoryLineError, IterationRecord, parse_history_line, well_typed

CHECKPOINT_VERSION = 2
CHECKPOINT_FORMAT = "eco.pretrain.checkpoint/2"
"""``checkpoints/last.pt`` is an ``eco.statefile`` of this format (version 1 was a torch pickle)."""
EXPERT_FILE = "expert.pt"
RECORDS_FOLDER = "records"
"""``RUN/records/iteration_N.json``: a copy of iteration N's history line (written before the line),
from which a resume rebuilds a counted record whose line is damaged or lost."""
SIDECAR_FILE = "expert.json"
WARM_START_FILE = "warm_start.json"
RESUME_MAY_CHANGE = ("iterations", "device", "torch_threads", "cuda_graphs", "time_limit_minutes", "checkpoint_every")
"""The config keys a resume may find edited in config.yaml (the run's length, where and how fast it
runs, how often it checkpoints); any other change is refused (``eco.run.config.check_resume_config``)."""
STATUS_KEYS = {"demo": "demo", "grid": "grid", "voxel_size": "voxel_size"}
"""run.json fields ``Pretraining.start`` records and the config keys they are (checked when the
checkpoint holds no copy of the config: written by an older eco, or none yet)."""


def better_validation(candidate: dict[str, Any], best: dict[str, Any] | None, min_upright_fraction: float) -> bool:
    """Whether validation summary ``candidate`` beats ``best`` (None: nothing kept yet): one that
    stays upright for ``min_upright_fraction`` of its steps beats one that does not; otherwise
    the higher ``episode_return`` wins (a tie keeps ``best``). A summary without a return (every
    copy froze) never wins."""
    if candidate.get("episode_return") is None:
        return False
    if best is None:
        return True

    def rank(summary):
        return (summary.get("upright_fraction", 0.0) >= min_upright_fraction, summary["episode_return"])

    return rank(candidate) > rank(best)


def warm_start_line(record: dict[str, Any]) -> str:
    """One line on a warm start's record (``Pretraining.warm_start``)."""
    score, fit, v = record["search"]["score"], record["imitation"]["after"], record["validation"]

    def number(x, form):
        return format(x, form) if x is not None else "n/a"

    return (f"[eco] warm start: gait of return {number(score['episode_return'], '.3f')} (COM {score['com_forward']:+.3f} m, "
            f"upright {score['upright_fraction']:.0%}); imitation accuracy {fit['accuracy']:.2f}; validation return "
            f"{number(v.get('episode_return'), '.3f')} (COM {number(v.get('com_forward'), '+.3f')} m, upright "
            f"{number(v.get('upright_fraction'), '.0%')})")


def _rollout_summary(trajectory, config: PretrainConfig, joint_robot: np.ndarray) -> dict[str, Any]:
    """Per-episode means over the robots that did not freeze: return, each weighted term's episode
    sum, each component's per-step mean, torso and whole-body forward displacement [m], upright
    fraction (the paper's test), torso height [m]."""
    period = config.sim.control_period
    components = DemoReward(config.reward, period, joint_robot).episode_components(trajectory.root_pose, trajectory.actions)
    terms = weighted_terms(components, config.reward)
    alive = ~np.asarray(trajectory.frozen, dtype=bool)
    out: dict[str, Any] = {"frozen": int((~alive).sum())}
    if not np.any(alive):
        return out | {"episode_return": None}
    total = sum(terms[name] for name in TERMS)
    out["episode_return"] = float(total[alive].sum(axis=1).mean())
    out["terms"] = {name: float(terms[name][alive].sum(axis=1).mean()) for name in TERMS}
    out["components"] = {name: float(components[name][alive].mean()) for name in TERMS}
    root, com = trajectory.root_pose[alive], trajectory.com[alive]
    out["torso_forward"] = float(np.mean(root[:, -1, 0] - root[:, 0, 0]))
    out["com_forward"] = float(np.mean(com[:, -1, 0] - com[:, 0, 0]))
    out["upright_fraction"] = float(components["stand"][alive].mean())  # the paper's uprightness test
    out["torso_height"] = float(root[:, 1:, 2].mean())
    return out


class Pretraining:
    """A pretraining run in a run directory; build with ``Pretraining.start`` or ``.resume``."""

    def __init__(self, config: PretrainConfig, run_dir: RunDirectory):
        from eco.morph import compile_robot, demo_design
        from eco.policy import Critic, MixturePolicy
        from eco.rl import PPO
        from eco.run.config import policy_config
        from eco.run.generation import voxel_sample_generator
        from eco.run.loop import load_run_vae
        from eco.env.observe import fixed_voxel_sample
        from eco.sim import build_simulation

        self.config = config
        self.dir = run_dir
        self.seeds = prepare_process(config)  # device check, torch threads, seeds, global streams
        self.latent_dim = int(load_run_vae(config).latent_mean.shape[0])
        self.spec = compile_robot(demo_design(config.demo, config.grid), voxel_size=config.voxel_size)
        if not self.spec:
            raise ConfigError(f"demo {config.demo} does not compile at grid {config.grid}: {self.spec.reason.value}")
        single = dataclasses.replace(policy_config(config, self.latent_dim), expert_count=1)
        device = torch.device(config.device)
        self.policy = MixturePolicy(single).to(device)
        self.critic = Critic(single.critic).to(device)
        self.learner = PPO(self.policy, self.critic, config.ppo, cuda_graphs=config.cuda_graphs)
        self.sim = build_simulation([self.spec] * config.robots, config.task.sim_config(config.sim), device=config.device)
        self.sim.reset()
        self.sample = fixed_voxel_sample(self.sim, config.voxel_samples,
                                         voxel_sample_generator(np.random.default_rng(self.seeds.voxel_samples)))
        self.latent = torch.zeros(config.robots, self.latent_dim, device=device)
        self.joint_robot = self.sim.layout.joint_robot.cpu().numpy()
        v = config.validation
        self.validation_sample_seed, self.validation_action_seed = validation_seeds(config.seed, 2)
        self.val_sim = build_simulation([self.spec] * v.robots, config.task.sim_config(config.sim), device=config.device)
        self.val_sim.reset()
        self.val_sample = fixed_voxel_sample(self.val_sim, config.voxel_samples,
                                             torch.Generator().manual_seed(self.validation_sample_seed))
        self.val_latent = torch.zeros(v.robots, self.latent_dim, device=device)
        self.val_joint_robot = self.val_sim.layout.joint_robot.cpu().numpy()
        # the per-step reward (Eq. 10) in torch: the demo task's under this config's weights
        self._train_reward = config.task.reward(None, self.sim)
        self._val_reward = config.task.reward(None, self.val_sim)
        self.iteration = 0
        self.warm_started = False
        """Whether the gait warm start (``config.warm_start``) has run (it runs once, before iteration 1)."""
        self.best_return: float | None = None
        self.best_iteration: int | None = None
        self.best_validation: dict[str, Any] | None = None
        self.cpu_seconds = 0.0
        self.wall_seconds = 0.0
        self._writer = None
        self.notes: list[str] = []
        """What ``resume`` repaired (also printed)."""
        self._started = time.perf_counter()
        self.stopping = False

    # ---- construction ------------------------------------------------------------------------
    @classmethod
    def start(cls, config: PretrainConfig, out: str | Path, command: str = "") -> "Pretraining":
        """A new run in ``out`` (refused if it exists and is not empty), created atomically and
        locked as ``eco.run``'s (``eco.run.process.start_run_directory``)."""
        # everything that can refuse the config (device, demo body, VAE) runs before the directory is created
        return start_run_directory(out, lambda run_dir: cls(config, run_dir), lambda run: dict(
            kind="pretrain", command=command, demo=config.demo, joint_count=int(run.spec.joint_count), grid=config.grid,
            voxel_size=config.voxel_size))

    @classmethod
    def resume(cls, path: str | Path, device: str | None = None) -> "Pretraining":
        """Continue the run in ``path`` from its last checkpoint (or from the start if it has none).

        As ``eco.run``'s resume (``eco.run.process.resume_run_directory``): the writer lock first (a
        second writer is refused, naming the holder), then the checkpoint; temporary files of
        killed writes are removed, and the history keeps every intact line of the iterations the
        checkpoint counts, damaged or repeated lines moved verbatim to ``history.removed.jsonl``
        (each repair printed), a counted record without an intact line rebuilt from
        ``records/``. An edited config.yaml may change only ``RESUME_MAY_CHANGE`` keys (any other
        edit is refused naming the key, as ``Run.resume`` does). The history's ``generation`` is
        ``iteration - 1``."""
        from eco.run.config import check_resume_config
        from eco.run.loop import started_config

        def make(data, run_dir: RunDirectory) -> "Pretraining":
            # as Run.resume: an edited config.yaml may change only RESUME_MAY_CHANGE keys
            check_resume_config(data, started_config(run_dir, CHECKPOINT_FORMAT), run_dir.read_status(), run_dir.path,
                                parse=config_from_dict, may_change=RESUME_MAY_CHANGE, status_keys=STATUS_KEYS,
                                derived={"ppo.seed": "seed", "sim.voxel_size": "voxel_size"},
                                command="eco pretrain")
            return cls(config_from_dict(data), run_dir)

        return resume_run_directory(path, device, make, lambda run: run.iteration)

    # ---- checkpoints ---------------------------------------------------------------------------
    def _save_checkpoint(self) -> None:
        state = {
            "version": CHECKPOINT_VERSION,
            "kind": "pretrain",
            "config": to_dict(self.config),  # what the run was started with: a resume refuses edits (check_resume_config)
            "iteration": self.iteration,
            "learner": self.learner.state_dict(),
            "rng": rng_states(),
            "warm_started": self.warm_started,
            "best_return": self.best_return,
            "best_iteration": self.best_iteration,
            "best_validation": self.best_validation,
            "cpu_seconds": self.cpu_seconds,
            "wall_seconds": self.wall_seconds,
        }
        # plain values and tensors only, digest-checked (eco.statefile), as eco.run's: resuming a
        # pretraining run received from someone else runs no code
        statefile.write(self.dir.checkpoint_path, state, CHECKPOINT_FORMAT)

    def _load_checkpoint(self) -> None:
        path = self.dir.checkpoint_path
        try:
            state = statefile.read(path, CHECKPOINT_FORMAT)
        except (statefile.StateFileError, OSError) as err:
            raise ConfigError(f"checkpoint {path} cannot be read ({err}); it is corrupt or truncated") from err
        if state.get("version") != CHECKPOINT_VERSION or state.get("kind") != "pretrain":
            raise ConfigError(f"checkpoint {path} is not a version-{CHECKPOINT_VERSION} pretraining checkpoint")
        self.learner.load_state_dict(state["learner"])
        set_rng_states(state["rng"])
        self.iteration = int(state["iteration"])
        self.warm_started = bool(state.get("warm_started", False))  # absent: a checkpoint from before warm starts
        self.best_return, self.best_iteration = state["best_return"], state["best_iteration"]
        self.best_validation = state["best_validation"]
        self.cpu_seconds = float(state["cpu_seconds"])
        self.wall_seconds = float(state["wall_seconds"])

    def _writer_(self):
        if self._writer is None:
            self._writer = tensorboard_writer(self.dir.tensorboard_path, self.iteration + 1)
        return self._writer or None

    # ---- history records' copies ---------------------------------------------------------------
    records_kept_in = f"{RECORDS_FOLDER}/iteration_N.json"
    """Where ``rebuild_record`` reads (named in the resume's note)."""

    def record_path(self, iteration: int) -> Path:
        return self.dir.path / RECORDS_FOLDER / f"iteration_{iteration:06d}.json"

    def rebuild_record(self, generation: int) -> tuple[dict[str, Any] | None, str]:
        """The history record of iteration ``generation + 1`` from its copy: ``(record, "exact")``,
        else ``(None, why)`` (``eco.run.process.resume_run_directory`` calls it for every counted
        record without an intact history line)."""
        path = self.record_path(generation + 1)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None, f"{path} is missing"
        except (OSError, UnicodeDecodeError) as err:
            return None, f"{path} cannot be read ({type(err).__name__})"
        try:
            record = parse_history_line(text)
        except HistoryLineError:
            record = None
        if not (record is not None and record["generation"] == generation and record.get("iteration") == generation + 1
                and well_typed(record)):
            return None, f"{path} is damaged (not the JSON record of iteration {generation + 1})"
        return record, "exact"

    # ---- rollouts ------------------------------------------------------------------------------
    def _bootstrap(self, storage, trajectory) -> torch.Tensor:
        """V(s_T) (R,) of the state the rollout ended in, with the last step's ``done`` cleared so
        that the returns use it (``bootstrap_time_limit``); 0 for robots that froze (their samples
        are invalid, and a diverged state's value may not be finite)."""
        from eco.env.observe import observation_batch

        values = self.learner.values(observation_batch(self.sim, self.sample, self.latent))
        frozen = torch.as_tensor(np.asarray(trajectory.frozen, dtype=bool), device=values.device)
        storage.dones[-1] = torch.zeros_like(storage.dones[-1])
        return torch.where(frozen, torch.zeros_like(values), values)

    def validate(self) -> dict[str, Any]:
        """One validation rollout of ``validation.robots`` copies on the held-out seeds (mode
        actions, or actions sampled from the held-out action seed); its summary. Leaves every
        training stream untouched."""
        from eco.run.generation import run_episode

        v = self.config.validation
        saved = self.learner.generator
        self.learner.generator = torch.Generator(device=saved.device).manual_seed(self.validation_action_seed)
        try:
            trajectory = run_episode(self.val_sim, self.learner, self.val_sample, self.val_latent,
                                     self.config.validation_steps, self.config, v.deterministic,
                                     reward_fn=self._val_reward)
        finally:
            self.learner.generator = saved
        return _rollout_summary(trajectory, self.config, self.val_joint_robot)

    def warm_start(self) -> dict[str, Any]:
        """The gait warm start (``eco.run.pretrain.gait.imitate``), then a validation of the
        imitating expert, which competes for ``expert.pt`` as iteration 0; writes
        ``warm_start.json`` and a checkpoint (so that a resume does not repeat it). Returns the record."""
        from eco.run.pretrain.gait import imitate

        wall, cpu = time.perf_counter(), time.process_time()
        record = imitate(self)
        validation = self.validate()
        if better_validation(validation, self.best_validation, self.config.validation.min_upright_fraction):
            self.best_return, self.best_iteration = validation["episode_return"], self.iteration
            self.best_validation = dict(validation)
            validation["kept"] = True
        record["validation"] = validation
        self.cpu_seconds += time.process_time() - cpu
        self.wall_seconds += time.perf_counter() - wall
        record["cpu_seconds_total"] = self.cpu_seconds
        if validation.get("kept"):
            self._write_expert(validation)
        atomic_write_json(self.dir.path / WARM_START_FILE, with_digest(record))  # its validation competes (eco.analysis.pretrain)
        self.warm_started = True
        self._save_checkpoint()
        return record

    def out_of_time(self) -> bool:
        """Whether ``time_limit_minutes`` (counted from this process's start) has run out."""
        limit = self.config.time_limit_minutes
        return limit is not None and time.perf_counter() - self._started >= 60.0 * limit

    def last_iteration(self) -> bool:
        """Whether the iteration about to end is the run's last (``iterations`` or the time limit)."""
        return self.iteration == self.config.iterations or self.out_of_time()

    def step(self) -> IterationRecord:
        """One iteration: rollout, PPO update, validation when due; returns its history record."""
        from eco.rl import RolloutStorage
        from eco.run.generation import run_episode

        config = self.config
        wall, cpu = time.perf_counter(), time.process_time()
        storage = RolloutStorage(capacity=config.control_steps)
        trajectory = run_episode(self.sim, self.learner, self.sample, self.latent, config.control_steps, config,
                                 False, storage, self._train_reward)
        last_values = self._bootstrap(storage, trajectory) if config.bootstrap_time_limit else None
        t_update = time.perf_counter()
        logs = self.learner.update(storage.finish(last_values, config.ppo.gamma, config.ppo.gae_lambda))
        t_validation = time.perf_counter()
        self.iteration += 1
        validation = None
        last = self.stopping = self.last_iteration()
        if self.iteration % config.validation.every == 0 or last:
            validation = self.validate()
            if better_validation(validation, self.best_validation, config.validation.min_upright_fraction):
                self.best_return, self.best_iteration = validation["episode_return"], self.iteration
                self.best_validation = dict(validation)
                validation["kept"] = True
        end = time.perf_counter()
        self.cpu_seconds += time.process_time() - cpu
        self.wall_seconds += end - wall
        record = IterationRecord.from_dict({  # every field
            "iteration": self.iteration,
            # the keys eco.sweep reads a trial's progress by: 0-based index, best score so far
            "generation": self.iteration - 1,
            "best_fitness": self.best_return,
            "train": _rollout_summary(trajectory, config, self.joint_robot),
            "ppo": {k: v for k, v in logs.items() if k not in ("expert_usage", "gate_entropy")},
            "validation": validation,
            "best_validation_return": self.best_return,
            "best_iteration": self.best_iteration,
            "cpu_seconds": self.cpu_seconds,
            "wall_seconds": self.wall_seconds,
            "seconds": {"rollout": t_update - wall, "update": t_validation - t_update,
                        "validation": end - t_validation, "total": end - wall},
        })
        self._write(record, last, validation)
        return record

    # ---- writing -------------------------------------------------------------------------------
    def _write_expert(self, validation: dict[str, Any]) -> None:
        self.policy.experts[0].save(self.dir.path / EXPERT_FILE)  # an eco.statefile, atomically: opening it runs no code
        status = self.dir.read_status()
        atomic_write_json(self.dir.path / SIDECAR_FILE, {
            "demo": self.config.demo, "grid": self.config.grid, "policy_preset": self.config.policy_preset,
            "iteration": self.iteration, "validation": validation,
            "validation_seeds": {"voxel_sample": self.validation_sample_seed, "actions": self.validation_action_seed},
            "cpu_seconds": self.cpu_seconds, "wall_seconds": self.wall_seconds, "device": self.config.device,
            "torch_threads": self.config.torch_threads, "command": status.get("command", ""), "config": to_dict(self.config),
        })

    def _write(self, record: IterationRecord, last: bool, validation: dict[str, Any] | None = None) -> None:
        """Write the iteration: expert (when kept), the record's copy, history line, TensorBoard,
        checkpoint. ``validation``: the validation summary as computed (the sidecar gets its
        values as they are, NaN included; the record holds them as JSON, NaN as null)."""
        validation = validation if validation is not None else record.validation
        if validation is not None and validation.get("kept"):
            self._write_expert(dict(validation))
        line = record.to_json_line()  # with its digest, as history.jsonl's
        atomic_write_text(self.record_path(self.iteration), line + "\n")  # the copy a resume rebuilds a lost line from
        self.dir.append_history(record)
        writer = self._writer_()
        if writer is not None:
            i = self.iteration
            for part in ("train", "validation"):
                summary = record.get(part) or {}
                for key, value in summary.items():
                    if isinstance(value, dict):
                        for name, x in value.items():
                            writer.add_scalar(f"{part}/{key}/{name}", x, i)
                    elif isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value):
                        writer.add_scalar(f"{part}/{key}", value, i)
            for key, value in record.ppo.items():
                if isinstance(value, (int, float)) and np.isfinite(value):
                    writer.add_scalar(f"ppo/{key}", value, i)
            for key, value in record.seconds.items():
                writer.add_scalar(f"seconds/{key}", value, i)
            writer.flush()
        if self.iteration % self.config.checkpoint_every == 0 or last:
            self._save_checkpoint()

    def run(self, progress=None) -> list[dict[str, Any]]:
        """Iterations up to ``config.iterations``; returns the whole history.

        A full disk raises ``DiskFullError`` ("disk full at <path>") after marking the run ``stopped``
        in run.json (what was written stays; resume once space is freed); an interruption (Ctrl-C)
        marks it ``stopped`` too."""
        from eco.progress import Progress

        own = progress is None
        progress = progress or Progress(self.config.iterations, start=self.iteration, unit="it", label="iteration", first=1)
        try:
            stopped = None
            if self.config.warm_start.candidates > 0 and not self.warm_started and self.iteration == 0:
                record = self.warm_start()
                print(warm_start_line(record), flush=True)
            while self.iteration < self.config.iterations:
                record = self.step()
                train = record.train or {}
                text = f"return {train['episode_return']:.3f}" if train.get("episode_return") is not None else "all frozen"
                if record.best_validation_return is not None:
                    text += f", best validation {record.best_validation_return:.3f}"
                progress.generation_done(text)
                if self.stopping and self.iteration < self.config.iterations:
                    stopped = "time_limit"
                    break
            self.dir.write_status(status="finished", finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"), stopped=stopped,
                                  iterations_done=self.iteration)
        except BaseException as err:
            full = self.dir.stop_for(err, resume=f"eco pretrain --resume {self.dir.path}")
            if full is not None:
                raise full from err
            raise
        finally:
            if own:
                progress.close()
            if self._writer:
                self._writer.close()
            self.dir.release()  # the writer lock (Pretraining.start / resume)
        return self.dir.read_history()

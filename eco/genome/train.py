"""Train the VAE on fresh synthetic body plans.

    eco genome train --config configs/vae/grid16.yaml --device cpu --out runs/vae16
    eco genome train --config configs/vae/grid16.yaml --out runs/vae16 --resume --max-minutes 9

The run folder ``--out`` is an ``eco.rundir`` run folder (``VAERunDirectory``), as ``eco run``'s and
``eco pretrain``'s: ``config.yaml`` (resolved), ``run.json`` (status, start time, the code that made
it: ``provenance``), ``history.jsonl`` (one ``eco.rundata.TrainingStepRecord`` line per logged step,
with its digest: the step's loss terms, lr and beta, throughput, and the held-out evaluation when
one was due), ``tensorboard/``, ``.lock`` (one writer: a second process on the folder is refused,
naming the holder) and ``checkpoint.pt`` (atomic; with the optimizer, so ``--resume`` continues
bit-identically on the same device). A resume drops the history lines written after the
checkpoint (the resumed run writes them again) and moves damaged ones, verbatim, to
``history.removed.jsonl``; a full disk or Ctrl-C marks run.json ``stopped``. A folder of an older
eco (``metrics.jsonl`` and ``tb/``, no run.json) resumes too: those files stay as they are and the
new files continue from the checkpoint's step. Without ``--resume`` an existing non-empty
``--out`` is refused. ``--max-minutes`` stops cleanly, with a checkpoint, before a wall-time limit. ``--init CHECKPOINT`` starts from the weights of
another checkpoint of the same model config (a training checkpoint or an fp16 export such as the
shipped one) with a fresh optimizer and schedule: a continuation that needs no optimizer state,
e.g. across GPU sessions. With ``--resume`` too, an existing run checkpoint wins (a killed
fine-tune resumes instead of starting over), provided the command repeats the run's own training
settings and starting weights: one that changes them (another seed, lr, loss weight, ``--init``
file) is refused, since its steps would never be taken (``RESUME_MAY_CHANGE`` lists what may
change). ``--fit-steps`` (with ``--max-minutes``) sets ``train.steps`` so that the cosine
schedule ends at the wall-time limit: it times the second half of the warm-up (whose learning
rate does not depend on ``steps``) and extrapolates; the fitted count is saved in the checkpoint
and a resumed run keeps it (re-run with ``--set train.steps=N`` from the checkpoint's config to
repeat the run exactly on other hardware).

    eco genome train --config configs/vae/grid16.yaml --device cuda --out runs/ft16 \
        --init eco/assets/vae/grid16.pt --resume --set train.seed=1 train.lr=5e-4

``--grow CHECKPOINT`` starts a model for twice the grid from a trained one (progressive growing,
``eco.genome.grow``: the smaller model becomes levels 1.. of the larger), with a fresh optimizer;
``--resume`` wins over it as over ``--init``. ``--export PATH`` also writes the fp16 weights (an
export without sidecar) at every checkpoint, so that a run cut off on a GPU machine leaves its
latest model in a folder that comes back. ``train.reuse`` / ``train.augment`` feed the step from
a pool of reused designs in random cube symmetries (``eco.genome.pool``); the pool is rebuilt on
``--resume``, which stays bit-identical.

    eco genome train --config configs/vae/grid32-grow.yaml --device cuda --out runs/g32 \
        --grow eco/assets/vae/grid16.pt --max-minutes 18 --fit-steps --export runs/g32.pt
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import torch

from eco.config import ConfigError, parse_overrides, to_dict
from eco.files import DiskFullError, atomic_write_text
from eco.genome.checkpoint import (
    CheckpointError,
    checkpoint_config,
    identities,
    load_weights,
    payload_config,
    read_checkpoint,
    save_checkpoint,
    stored_digest,
    training_payload,
)
from eco.genome.config import GenomeConfig, TrainConfig, load_genome_config
from eco.genome.data import batch_stream, heldout_designs, latent_stats_designs, step_seed
from eco.genome.grow import grow_into
from eco.genome.loss import vae_loss
from eco.genome.metrics import evaluate_vae, latent_stats
from eco.genome.model import VAE, training_forward
from eco.genome.pool import ReusePool, fresh_per_step, pool_capacity
from eco.progress import Progress
from eco.rundata import TrainingStepRecord
from eco.rundir import STATUS_FILE, RunDirectory, RunDirectoryError, resume_run_directory, start_run_directory, tensorboard_writer

CHECKPOINT_NAME = "checkpoint.pt"
OLDER_LOG = "metrics.jsonl"
"""The log of a run folder an older eco wrote (one JSON line per log row or evaluation; no run.json):
such a folder resumes, and this file and ``tb/`` stay as they were."""


class VAERunDirectory(RunDirectory):
    """A VAE training's run folder (``eco.rundir``): ``checkpoint.pt`` (``eco.genome.checkpoint``) at
    its top, no subfolders but ``tensorboard/``, a history record per logged step only (a resume
    drops and moves lines but rebuilds none)."""

    CHECKPOINT_FILE = CHECKPOINT_NAME
    WRITER = "eco genome train"
    DENSE_HISTORY = False


def learning_rate(config: GenomeConfig, step: int) -> float:
    """Linear warm-up, then cosine decay to lr * lr_final_fraction at ``steps``."""
    t = config.train
    if step < t.warmup_steps:
        return t.lr * (step + 1) / t.warmup_steps
    progress = min(1.0, (step - t.warmup_steps) / max(1, t.steps - t.warmup_steps))
    floor = t.lr * t.lr_final_fraction
    return floor + (t.lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def kl_weight(config: GenomeConfig, step: int) -> float:
    """beta, ramped linearly from 0 over beta_warmup_steps."""
    t = config.train
    return t.beta if t.beta_warmup_steps <= 0 else t.beta * min(1.0, step / t.beta_warmup_steps)


def check_fit_steps(config: GenomeConfig, max_minutes: float | None) -> None:
    """Raise ConfigError unless ``--fit-steps`` can work: it needs a wall-time limit and a warm-up to time."""
    if max_minutes is None:
        raise ConfigError("--fit-steps needs --max-minutes: it fits train.steps to that wall time")
    if config.train.warmup_steps < 20:
        raise ConfigError(
            f"--fit-steps times the second half of the warm-up: set train.warmup_steps >= 20 (it is {config.train.warmup_steps})"
        )


class Trainer:
    """The training state of one run folder; ``run`` trains until ``steps`` or the wall-time limit.

    Construction takes the folder as its one writer (``VAERunDirectory``, ``eco.rundir``): a new one
    is created atomically once the starting weights are read and accepted (a refused ``--init``,
    ``--grow`` or ``--resume`` writes nothing); with ``resume`` an existing one is reopened, its
    checkpoint loaded and its history repaired (``eco.rundir.resume_run_directory``). ``run`` (or
    ``close``) gives the folder back."""

    def __init__(
        self,
        config: GenomeConfig,
        out: str | Path,
        device: str = "cpu",
        resume: bool = False,
        init: str | Path | None = None,
        log=print,
        grow: str | Path | None = None,
        export: str | Path | None = None,
        command: str = "",
    ):
        self.config, self.out, self.device, self.log = config, Path(out), torch.device(device), log
        torch.manual_seed(config.train.seed)
        if self.device.type == "cuda":
            torch.backends.cudnn.benchmark = True
        self.vae = VAE(config.model).to(self.device)
        if config.train.channels_last:
            self.vae = self.vae.to(memory_format=torch.channels_last_3d)
        self.export_path = None if export is None else Path(export)
        self.optimizer = torch.optim.AdamW(self.vae.parameters(), lr=config.train.lr, weight_decay=config.train.weight_decay)
        self.step = 0
        self.metrics: dict = {}
        self.steps_fitted = False  # train.steps was chosen by --fit-steps (kept on resume)
        # what the run started from (a digest of the --init / --grow file), kept in every checkpoint
        self.start = _start_of(init if init is not None else grow, "init" if init is not None else "grow")
        self.dir: VAERunDirectory
        self.notes: list[str] = []
        """What a resume repaired (also printed)."""
        self._writer = None
        if resume and self.out.is_dir() and any(self.out.iterdir()):
            status = VAERunDirectory(self.out).read_status()  # {}: none (an older eco's folder) or damaged (refused below)
            if status and (kind := status.get("kind")) != "vae":  # an eco run's (no kind) or an eco pretrain's
                raise RunDirectoryError(
                    f"{self.out} is not a VAE training's run folder (its {STATUS_FILE} says kind {kind!r}: written by "
                    f"{'eco pretrain' if kind == 'pretrain' else 'eco run'}); give another --out to train a VAE"
                )
            older = not (self.out / STATUS_FILE).exists() and (self.out / OLDER_LOG).is_file()
            # the lock first, then the checkpoint (_load_checkpoint), then the history's repairs
            resume_run_directory(self.out, None, lambda _, run_dir: self._prepare(run_dir, init, grow, resume),
                                 lambda trainer: trainer.step, VAERunDirectory)
            atomic_write_text(self.dir.config_path, _yaml(to_dict(self.config)))  # e.g. a longer train.steps
            if older:
                self.dir.write_status(kind="vae", command=command, adopted=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
                self.log(f"{self.out}: a run folder of an older eco; its {OLDER_LOG} and tb/ (the log up to step {self.step}) "
                         f"stay as they are, history.jsonl and tensorboard/ go on from step {self.step}")
        else:
            # everything that can refuse the starting weights runs before the folder is created
            start_run_directory(self.out, lambda run_dir: self._prepare(run_dir, init, grow, resume),
                                lambda trainer: dict(kind="vae", command=command, device=str(self.device),
                                                     **({"start": self.start} if self.start else {})),
                                VAERunDirectory)

    def _prepare(self, run_dir: VAERunDirectory, init, grow, resume: bool) -> "Trainer":
        """What ``start_run_directory`` / ``resume_run_directory`` make: the starting weights (unless a
        checkpoint is to be resumed: ``_load_checkpoint`` then follows) and the fixed design sets."""
        self.dir = run_dir
        if not run_dir.checkpoint_path.is_file():
            self._starting_weights(init, grow, resume)
        t = self.config.train
        self.heldout = heldout_designs(self.config.model.grid, t.eval_count, t.heldout_seed)
        self.stats_designs = latent_stats_designs(self.config, workers=t.data_workers)
        return self

    def _starting_weights(self, init, grow, resume: bool) -> None:
        """The weights of ``--grow`` or ``--init`` (else the random initial ones)."""
        config = self.config
        if grow is not None:
            payload = read_checkpoint(grow)
            small = payload_config(grow, payload)
            copied = grow_into(self.vae, payload["state_dict"], small.model)
            total = sum(v.numel() for v in self.vae.state_dict().values())
            self.log(
                f"grown from {grow} (grid {small.model.grid}, its step {int(payload['step'])}): {copied} of {total} values copied, "
                "the new full-resolution layers random; fresh optimizer and schedule"
            )
        elif init is not None:
            payload = self._load_weights(Path(init), "start from", same_network=True)
            if payload_config(init, payload).train.seed == config.train.seed:
                # the data stream is a function of (seed, step): the same seed replays the designs the
                # initial run was trained on, in the same order
                self.log(f"--init: {init} was trained with train.seed {config.train.seed} too; set another train.seed to see new designs")
            self.log(f"initialised from {init} (its step {int(payload['step'])}); fresh optimizer and schedule")
        elif resume:
            self.log(f"--resume: no checkpoint in {self.out}, starting fresh")

    def _load_checkpoint(self) -> None:
        """Resume the folder's checkpoint: weights, optimizer, step, metrics, a fitted schedule
        (refused under other training settings or other starting weights: ``_check_resumable``)."""
        path = self.dir.checkpoint_path
        payload = self._load_weights(path, "resume")
        _check_resumable(path, payload, self.config.train, self.start)
        self.start = payload.get("start", self.start)
        if "optimizer" in payload:
            self.optimizer.load_state_dict(payload["optimizer"])
        self.step, self.metrics = int(payload["step"]), dict(payload.get("metrics", {}))
        self.steps_fitted = bool(payload.get("steps_fitted", False))
        if self.steps_fitted:  # keep the schedule that --fit-steps chose for this run
            self._set_steps(checkpoint_config(payload).train.steps)
        self.log(f"resumed {path} at step {self.step}")

    def _load_weights(self, path: Path, verb: str, same_network: bool = False) -> dict:
        """Read ``path``, check that its model config is the run's, load its weights; returns its payload.

        ``same_network``: its network need only be the run's (``VAEConfig.network``), e.g. a
        trained 32³ model starting a coarse 64³ one (``model.grid: 64, resample: 2``)."""
        payload = read_checkpoint(path)
        stored = payload_config(path, payload)
        fits = stored.model.network() == self.config.model.network() if same_network else stored.model == self.config.model
        if not fits:
            what = "network (model config but grid and resample)" if same_network else "model config"
            raise ConfigError(
                f"cannot {verb} {path}: its {what} {to_dict(stored.model)} differs from the run's "
                f"{to_dict(self.config.model)}; use the same model.* values as that checkpoint"
            )
        if stored.model != self.config.model:
            self.log(f"{path} is a grid-{stored.model.grid} model; its network runs this grid-{self.config.model.grid} "
                     f"model at resample {self.config.model.resample}")
        # an fp16 export loads into the float32 parameters (load_state_dict copies with a cast)
        load_weights(self.vae, payload["state_dict"])
        return payload

    def _set_steps(self, steps: int) -> None:
        self.config = dataclasses.replace(self.config, train=dataclasses.replace(self.config.train, steps=int(steps)))

    def _fit_steps(self, rate: float, remaining_s: float) -> None:
        """Choose ``train.steps`` from the measured ``rate`` [steps/s] and the ``remaining_s`` [s] to the deadline.

        3% of the remaining time is kept for the held-out evaluations and checkpoints inside the loop,
        which the warm-up timing does not include.
        """
        t = self.config.train
        steps = max(self.step + 1, self.step + int(rate * remaining_s * 0.97))
        self._set_steps(steps)
        self.steps_fitted = True
        atomic_write_text(self.dir.config_path, _yaml(to_dict(self.config)))
        self.log(
            f"--fit-steps: {rate:.2f} steps/s ({rate * t.batch_size:.0f} designs/s) over the second half of the warm-up, "
            f"{remaining_s:.0f} s left: train.steps {t.steps} -> {steps}"
        )

    def record(self, record: TrainingStepRecord) -> None:
        """Append ``record``'s history line (with its digest, fsynced) and its scalars to TensorBoard
        (``train/NAME``, ``evaluation/NAME``; events after the resumed checkpoint's step are purged)."""
        self.dir.append_history(record)
        if self._writer:
            values = [(f"train/{k}", v) for k, v in record.to_dict().items() if k not in ("step", "generation", "evaluation")]
            values += [(f"evaluation/{k}", v) for k, v in (record.evaluation or {}).items()]
            for tag, value in values:
                if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
                    self._writer.add_scalar(tag, value, record.step)
            self._writer.flush()

    def close(self) -> None:
        """Close the TensorBoard writer and give the run folder back (its writer lock)."""
        if self._writer:
            self._writer.close()
        self._writer = None
        self.dir.release()

    def evaluate(self) -> dict:
        t = self.config.train
        metrics = evaluate_vae(self.vae, self.heldout, random_count=t.eval_count, seed=t.seed, beta=t.beta, weighted=t.weighted_ce)
        self.vae.train()
        return metrics

    def save(self) -> None:
        self.vae.set_latent_stats(*latent_stats(self.vae, self.stats_designs, self.config.train.latent_basis))
        self.vae.train()
        payload = training_payload(self.vae, self.config, self.step, self.metrics, self.optimizer)
        payload["steps_fitted"] = self.steps_fitted
        payload["start"] = self.start
        save_checkpoint(self.dir.checkpoint_path, payload)
        if self.export_path is not None:  # the weights as they ship (fp16, no optimizer), e.g. for a cut-off GPU call
            save_checkpoint(self.export_path, training_payload(self.vae, self.config, self.step, self.metrics, half=True))

    def _pool(self) -> ReusePool | None:
        """The reuse pool of ``train.reuse`` / ``train.augment`` (None without either), rebuilt to the
        state it had after step ``self.step - 1`` by regenerating the fresh batches it holds."""
        t = self.config.train
        if t.reuse == 1 and not t.augment:
            return None
        n = fresh_per_step(t.batch_size, t.reuse)
        pool = ReusePool(self.config.model.grid, t.batch_size, pool_capacity(t.pool_size, t.batch_size, t.reuse), t.seed, t.augment, self.device)
        if self.step > 0 and t.reuse > 1:
            first = max(0, self.step - -(-pool.capacity // n))
            pool.added = first * n
            start = time.monotonic()
            for fresh in batch_stream(self.config.model.grid, n, t.seed, first, self.step, t.data_workers, t.permute_bones, t.valid_only):
                pool.add(fresh)
            self.log(f"reuse pool rebuilt from steps {first}..{self.step - 1} ({pool.filled} designs, {time.monotonic() - start:.0f} s)")
        return pool

    def run(self, max_minutes: float | None = None, log_every: int = 50, fit_steps: bool = False) -> dict:
        """Train to ``train.steps`` (or until ``max_minutes`` of wall time); returns the last metrics.

        ``fit_steps`` (needs ``max_minutes``) first re-chooses ``train.steps`` at the end of the
        warm-up so that the schedule ends at the deadline (see the module docstring). A history
        record is written at every ``log_every``-th step, every evaluation and the last step. The
        run folder is given back at the end (``close``): run.json says ``finished`` (``stopped``:
        ``time_limit`` when the wall time ran out first); a full disk raises ``DiskFullError``
        ("disk full at <path>") and an interruption (Ctrl-C) propagates, both after marking the
        run ``stopped`` in run.json (what was written stays; resume with the same command and
        ``--resume``).
        """
        if fit_steps:
            check_fit_steps(self.config, max_minutes)
        bar = Progress(self.config.train.steps, start=self.step, unit="step", label="step", line_every_s=30.0)
        try:
            if self._writer is None:  # events of steps after the checkpoint (an interrupted process's) are dropped
                self._writer = tensorboard_writer(self.dir.tensorboard_path, purge_step=self.step + 1) or False
            stopped_early = self._train(max_minutes, log_every, fit_steps, bar)
            self.dir.write_status(status="finished", finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                  stopped="time_limit" if stopped_early else None, steps_done=self.step)
        except BaseException as err:
            full = self.dir.stop_for(err, resume=f"the run's training command with --resume {self.dir.path} (its settings: "
                                                 "config.yaml)")
            if full is not None:
                raise full from err
            raise
        finally:
            bar.close()
            self.close()
        self.log(f"{'stopped at the wall-time limit' if stopped_early else 'finished'} at step {self.step}; "
                 f"checkpoint {self.dir.checkpoint_path}")
        return self.metrics

    def _train(self, max_minutes: float | None, log_every: int, fit_steps: bool, bar: Progress) -> bool:
        """``run``'s loop; returns whether the wall-time limit stopped it before ``train.steps``."""
        t, start_time = self.config.train, time.monotonic()
        deadline = None if max_minutes is None else start_time + 60.0 * max_minutes
        fitting = fit_steps and not self.steps_fitted and self.step < t.warmup_steps // 2
        if fit_steps and not fitting and not self.steps_fitted:
            self.log(f"--fit-steps: resumed past the warm-up at step {self.step}; keeping train.steps {t.steps}")
        use_amp = self.device.type == "cuda"
        # while fitting, the stream runs past train.steps (it is not known yet); the loop stops at it
        stop = self.step + 10**9 if fitting else t.steps
        pool = self._pool()
        fresh_n = fresh_per_step(t.batch_size, t.reuse)
        stream = batch_stream(self.config.model.grid, fresh_n, t.seed, self.step, stop, t.data_workers, t.permute_bones, t.valid_only)
        fit_start = (t.warmup_steps // 2, None)  # (step, wall time) where the warm-up timing starts
        window_start, window_designs, last_save = time.monotonic(), 0, self.step
        # host time blocked on the data stream: with the device queue it tells a data-bound run from a
        # step-bound one (2026-12-24: a compiled run drew far fewer fresh designs than either bound said)
        window_wait, wait_start = 0.0, time.monotonic()
        self.vae.train()
        noise = torch.Generator(device=self.device)
        forward = training_forward(self.vae, t.compile)
        stopped_early = False
        for labels in stream:
            window_wait += time.monotonic() - wait_start
            lr, beta = learning_rate(self.config, self.step), kl_weight(self.config, self.step)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            labels = labels.to(self.device, non_blocking=True)
            if pool is not None:
                labels = pool.batch(labels, self.step)
            noise.manual_seed(step_seed(t.seed + 1, self.step))  # eps of step t depends on (seed, t) only
            with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=use_amp):
                logits, mean, logvar = forward(labels, generator=noise)
            terms = vae_loss(logits.float(), labels, mean.float(), logvar.float(), beta, t.class_weight_floor, t.weighted_ce)
            self.optimizer.zero_grad(set_to_none=True)
            terms["loss"].backward()
            if t.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(self.vae.parameters(), t.grad_clip)
            self.optimizer.step()
            self.step += 1
            window_designs += len(labels)
            bar.advance(1)
            if fitting and self.step == fit_start[0]:
                _sync(self.device)  # time what the device did, not how far the host queued ahead
                fit_start = (self.step, time.monotonic())
            elif fitting and self.step == t.warmup_steps:
                _sync(self.device)
                now = time.monotonic()
                self._fit_steps((self.step - fit_start[0]) / max(now - fit_start[1], 1e-9), deadline - now)
                t, fitting = self.config.train, False
                bar.set_total(t.steps)
            at_end = self.step == t.steps and not fitting
            log_due, eval_due = self.step % log_every == 0 or at_end, self.step % t.eval_every == 0 or at_end
            if log_due or eval_due:
                now = time.monotonic()
                row: dict[str, Any] = {"step": self.step, "generation": self.step - 1, "lr": lr, "beta": beta,
                                       **{k: float(v.detach()) for k, v in terms.items()}}
                row["designs_per_s"] = window_designs / max(now - window_start, 1e-9)
                row["fresh_designs_per_s"] = row["designs_per_s"] / t.reuse
                row["data_wait_fraction"] = window_wait / max(now - window_start, 1e-9)
                window_start, window_designs, window_wait = now, 0, 0.0
                if log_due:
                    bar.status(
                        f"loss {row['loss']:.4f} ce {row['ce']:.4f} wce {row['wce']:.4f} kl {row['kl']:.4f} "
                        f"{row['designs_per_s']:.0f} designs/s, {100 * row['data_wait_fraction']:.0f}% waiting for data"
                    )
                if eval_due:
                    self.metrics = {"step": self.step, **self.evaluate()}
                    m = self.metrics
                    self.log(
                        f"step {self.step}: held-out loss {m['heldout_loss']:.4f}, occupied IoU {m['occupied_iou']:.3f}, "
                        f"bone IoU {m['bone_iou']:.3f}, valid recon {m['valid_fraction_reconstructed']:.2f} "
                        f"random {m['valid_fraction_random']:.2f} (data {m['valid_fraction_data']:.2f})"
                    )
                    row["evaluation"] = {k: v for k, v in m.items() if k != "step"}
                self.record(TrainingStepRecord.new(**row))  # before the checkpoint that counts it
            if self.step - last_save >= t.checkpoint_every or at_end:
                self.save()
                last_save = self.step
            if deadline is not None and time.monotonic() > deadline:
                stopped_early = self.step < t.steps
                break
            if self.step >= t.steps and not fitting:
                break
            wait_start = time.monotonic()
        if self.step != last_save or not self.dir.checkpoint_path.is_file():  # train.steps 0: the --init weights
            self.save()
        return stopped_early


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _yaml(data: dict) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False)


# Settings a resumed run may change: the schedule's length (extending a run) and what only changes
# speed or bookkeeping. Any other train.* value changes the steps themselves.
RESUME_MAY_CHANGE = frozenset({"steps", "data_workers", "compile", "channels_last", "eval_every", "eval_count", "checkpoint_every"})


def _start_of(path: str | Path | None, how: str) -> dict | None:
    """``{"how": "init"|"grow", "name": file name, "sha256": the checkpoint's stored digest}`` of the
    starting weights, or None for a run from random weights. The digest, not the path, identifies
    them: a run folder may be resumed from another checkout or machine. A file converted from
    version 1 adds ``aliases``: the old file's digest, which a run started from it recorded."""
    digest = None if path is None else stored_digest(path)  # a missing or foreign file is reported where it is loaded
    if digest is None:
        return None
    start = {"how": how, "name": Path(path).name, "sha256": digest}
    try:  # a file converted from version 1 (eco.run.upgrade) is still the weights a run recorded by the old digest
        aliases = sorted(identities(read_checkpoint(path), digest) - {digest})
    except CheckpointError:
        aliases = []
    return start | ({"aliases": aliases} if aliases else {})


def _check_resumable(path: Path, payload: dict, train: TrainConfig, start: dict | None) -> None:
    """Refuse to ``--resume`` a run checkpoint under other training settings or other starting weights.

    Resuming continues the run's own steps; a command that asks for another seed, learning rate,
    loss weight, ... or another ``--init`` would otherwise be silently ignored (its steps never taken:
    a finished run then just re-exports its old model)."""
    stored = checkpoint_config(payload).train
    changed = [
        f"train.{f.name} {getattr(stored, f.name)!r} -> {getattr(train, f.name)!r}"
        for f in dataclasses.fields(stored)
        if f.name not in RESUME_MAY_CHANGE and getattr(stored, f.name) != getattr(train, f.name)
    ]
    before = payload.get("start")
    if start is not None and before is not None and before["sha256"] not in {start["sha256"], *start.get("aliases", ())}:
        changed.append(f"--{start['how']} {start['name']} (the run started from {before['name']}, other weights)")
    if changed:
        raise ConfigError(
            f"cannot --resume {path}: this command changes {'; '.join(changed)}; repeat the run's own settings "
            f"(its config.yaml) to continue it, or give another --out to start a new run"
        )


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("genome train", (__doc__ or "").split("\n\n")[0])
    parser.add_argument("--config", help="YAML overrides of GenomeConfig (configs/vae/*.yaml)")
    cli.add_device(parser)
    parser.add_argument("--out", default=None, help="run folder (checkpoint.pt, history.jsonl, run.json, config.yaml, tensorboard/)")
    parser.add_argument("--resume", nargs="?", const=True, default=None, metavar="DIR",
                        help="continue from DIR/checkpoint.pt if it exists (DIR: the run folder, else --out)")
    parser.add_argument("--init", default=None, metavar="CHECKPOINT", help="start from these weights (same model config), fresh optimizer")
    parser.add_argument(
        "--grow", default=None, metavar="CHECKPOINT",
        help="start from a VAE of half the grid (progressive growing, eco.genome.grow), fresh optimizer",
    )
    parser.add_argument("--export", default=None, metavar="PATH", help="also write the fp16 weights (an export, no sidecar) at every checkpoint")
    parser.add_argument("--max-minutes", type=float, default=None, help="stop cleanly (with a checkpoint) after this wall time")
    parser.add_argument(
        "--fit-steps", action="store_true", help="set train.steps from the warm-up's throughput so the schedule ends at --max-minutes"
    )
    cli.add_threads(parser)
    cli.add_show_config(parser)
    cli.add_overrides(parser, "train.steps=100")
    args = parser.parse_args(argv)
    if args.show_config:
        from eco.config import describe

        try:
            config = load_genome_config(args.config, parse_overrides(cli.overrides(args)))
        except ConfigError as err:
            return cli.fail("genome train", err)
        print(cli.config_listing(describe(GenomeConfig), config))
        return 0
    if isinstance(args.resume, str):
        if args.out is not None and Path(args.out).resolve() != Path(args.resume).resolve():
            parser.error(f"--resume {args.resume} and --out {args.out} name different folders; give one")
        args.out = args.resume
    if args.out is None:
        parser.error("--out DIR (or --resume DIR) is required")
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: CUDA is not available on this machine")
    try:
        config = load_genome_config(args.config, parse_overrides(cli.overrides(args)))
        if args.fit_steps:  # before the run folder is touched
            check_fit_steps(config, args.max_minutes)
    except ConfigError as err:
        parser.error(str(err))
    try:
        if args.init and args.grow:
            raise ConfigError("--init and --grow both choose the starting weights: pass one of them")
        command = " ".join(["eco genome train", *(sys.argv[1:] if argv is None else argv)])
        trainer = Trainer(config, args.out, args.device, bool(args.resume), args.init, grow=args.grow, export=args.export,
                          command=command)
    except (ConfigError, CheckpointError, RunDirectoryError) as err:  # a refused starting file or run folder (another
        return cli.fail("genome train", err)  # writer holds it, or --out is not empty): one line, exit 2, nothing written
    except DiskFullError as err:  # as eco run: one line, exit 3
        print(f"eco genome train: error: {err}; free some space and run the same command again", file=sys.stderr)
        return 3
    try:
        metrics = trainer.run(args.max_minutes, fit_steps=args.fit_steps)
    except DiskFullError as err:  # run.json says "stopped"; what was written stays
        print(f"eco genome train: error: {err}; the run is stopped: free some space, then run the same command with "
              f"--resume {trainer.dir.path}", file=sys.stderr)
        return 3
    print(json.dumps({k: v for k, v in metrics.items() if isinstance(v, (int, float))}, indent=1))
    return 0

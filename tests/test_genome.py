"""eco.genome: shapes, training lowers the loss, checkpoints round-trip and refuse bad files, priors."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from eco.config import ConfigError
from eco.genome import VAE, CheckpointError, VAEConfig, demo_prior, load_genome_config, load_vae
from eco.genome.checkpoint import MAGIC, save_checkpoint, training_payload
from eco.genome.config import GenomeConfig, TrainConfig
from eco.genome.data import SyntheticBatches, heldout_designs, step_seed
from eco.genome.loss import class_weights, kl_per_dim, vae_loss
from eco.genome.metrics import reconstruction_metrics
from eco.genome.train import Trainer
from eco.morph import demo_design, generate_body_plans

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]

TINY = VAEConfig(grid=8, latent_size=8, width=4, levels=1, groups=2)


def tiny_vae(grid: int = 8, levels: int = 1, seed: int = 0) -> VAE:
    torch.manual_seed(seed)
    return VAE(VAEConfig(grid=grid, latent_size=8, width=4, levels=levels, groups=2))


@pytest.mark.parametrize("grid,levels", [(8, 1), (16, 2), (32, 3), (64, 3)])
def test_encode_decode_shapes_and_label_range(grid, levels):
    vae = tiny_vae(grid, levels)
    labels = np.random.default_rng(0).integers(0, 10, size=(2, grid, grid, grid)).astype(np.uint8)
    mean, logvar = vae.encode(labels)
    assert mean.shape == (2, 8) and logvar.shape == (2, 8) and mean.dtype == np.float32
    assert np.isfinite(mean).all() and np.isfinite(logvar).all()
    decoded = vae.decode(np.random.default_rng(1).standard_normal((3, 8)))
    assert decoded.shape == (3, grid, grid, grid) and decoded.dtype == np.uint8
    assert decoded.max() <= 9
    single = vae.decode(np.zeros(8, np.float32))
    assert single.shape == (1, grid, grid, grid)


def test_encode_refuses_wrong_shapes_and_labels():
    vae = tiny_vae()
    with pytest.raises(ValueError, match=r"\(B, 8, 8, 8\)"):
        vae.encode(np.zeros((2, 16, 16, 16), np.uint8))
    with pytest.raises(ValueError, match="0..9"):
        vae.encode(np.full((8, 8, 8), 10, np.uint8))
    with pytest.raises(ValueError, match="integers"):
        vae.encode(np.zeros((8, 8, 8), np.float32))
    with pytest.raises(ValueError, match=r"\(B, 8\)"):
        vae.decode(np.zeros((2, 5), np.float32))


def test_config_unknown_key_and_bad_grid_are_errors(tmp_path):
    path = tmp_path / "vae.yaml"
    path.write_text("model:\n  grid: 16\n  widht: 8\n")
    with pytest.raises(ConfigError, match="widht"):
        load_genome_config(path)
    with pytest.raises(ConfigError, match="divisible"):
        VAEConfig(grid=20, levels=3)
    assert load_genome_config(ROOT / "configs/vae/grid16.yaml").model.grid == 16
    assert load_genome_config(ROOT / "configs/vae/grid32.yaml").model.grid == 32
    assert load_genome_config(ROOT / "configs/vae/grid64.yaml").model.width == 32


def test_loss_terms_closed_forms():
    # KL of N(0, 1) against N(0, 1) is zero; of N(1, 1) is 0.5 per dim
    zeros = torch.zeros(4, 3)
    assert float(kl_per_dim(zeros, zeros)) == pytest.approx(0.0)
    assert float(kl_per_dim(torch.ones(4, 3), zeros)) == pytest.approx(0.5)
    # inverse-frequency weights: a class at 3/4 gets 1/3 of the weight of a class at 1/4
    labels = torch.tensor([0, 0, 0, 1])
    w = class_weights(labels, 3)
    assert float(w[1] / w[0]) == pytest.approx(3.0)
    assert float((torch.tensor([0.75, 0.25, 0.0]) * w).sum()) == pytest.approx(1.0)
    # with uniform logits, CE is log(K) whatever the targets
    logits = torch.zeros(2, 10, 4, 4, 4)
    target = torch.randint(0, 10, (2, 4, 4, 4))
    terms = vae_loss(logits, target, zeros[:2], zeros[:2], beta=1.0)
    assert float(terms["ce"]) == pytest.approx(np.log(10), rel=1e-5)
    assert float(terms["wce"]) == pytest.approx(np.log(10), rel=1e-5)


def test_training_stream_is_deterministic_and_fresh():
    data = SyntheticBatches(grid=8, batch_size=2, seed=3)
    assert torch.equal(data[5], data[5])
    assert not torch.equal(data[5], data[6])
    assert step_seed(3, 5) != step_seed(4, 5)
    held = heldout_designs(8, 4, TrainConfig().heldout_seed)
    assert not any(torch.equal(torch.from_numpy(held[:2]), data[t]) for t in range(5))


def test_reconstruction_metrics_hand_computed():
    a = np.zeros((1, 4, 4, 4), np.uint8)
    a[0, 0, 0, :4] = [1, 1, 2, 2]
    b = a.copy()
    b[0, 0, 0, 3] = 1  # one bone voxel decoded as soft
    b[0, 1, 0, 0] = 1  # one extra soft voxel
    m = reconstruction_metrics(a, b)
    assert m["occupied_iou"] == pytest.approx(4 / 5)
    assert m["bone_iou"] == pytest.approx(1 / 2)
    assert m["voxel_accuracy"] == pytest.approx(62 / 64)


def test_compile_outcomes_name_the_rule_and_the_fractions_sum_to_one():
    from eco.genome.metrics import compile_outcomes, outcome_fractions, valid_fraction
    from eco.morph.spec import InvalidReason

    empty = np.zeros((16, 16, 16), np.uint8)
    soft = empty.copy()
    soft[4:12, 4:12, 4:12] = 1  # a soft cube without bone: (0 + 1) / (512 + 1) < 0.2
    demo = demo_design("quadruped-radial-8dof", 16)
    designs = np.stack([empty, soft, demo, demo])
    outcomes = compile_outcomes(designs)
    assert outcomes == [InvalidReason.EMPTY, InvalidReason.RIGID_RATIO, None, None]
    fractions = outcome_fractions(outcomes, "x_")
    assert fractions["x_valid"] == 0.5 == valid_fraction(designs)
    assert fractions["x_invalid_empty"] == 0.25 and fractions["x_invalid_rigid_ratio"] == 0.25
    assert fractions["x_invalid_no_bones"] == 0.0
    assert len(fractions) == 1 + len(InvalidReason) and sum(fractions.values()) == pytest.approx(1.0)


def _tiny_genome_config(steps: int) -> GenomeConfig:
    return GenomeConfig(
        model=VAEConfig(grid=8, latent_size=16, width=8, levels=1, groups=4),
        train=TrainConfig(
            steps=steps, batch_size=8, lr=3e-3, warmup_steps=10, beta_warmup_steps=0, beta=0.1,
            eval_every=10**9, checkpoint_every=10**9, eval_count=32, stats_count=32,
        ),
    )


@pytest.mark.slow
def test_training_lowers_heldout_loss(tmp_path):
    from eco.genome.metrics import heldout_loss

    config = _tiny_genome_config(steps=200)
    trainer = Trainer(config, tmp_path / "run", log=lambda *_: None)
    before = heldout_loss(trainer.vae, trainer.heldout, beta=0.1)["heldout_loss"]
    trainer.run()
    after = heldout_loss(trainer.vae, trainer.heldout, beta=0.1)["heldout_loss"]
    assert after < 0.6 * before, (before, after)
    vae = load_vae(tmp_path / "run" / "checkpoint.pt")
    assert vae.step == 200
    # the latent stats were measured: not the initial zeros / ones
    assert vae.latent_std.min() > 0 and not torch.allclose(vae.latent_std, torch.ones(16))
    # every logged step's record says how fast designs were presented and what share of the wall time
    # the loop spent blocked on the data stream (in-process generation here: all of it between steps)
    from eco.genome.train import VAERunDirectory
    from eco.rundata import TrainingStepRecord

    logged = VAERunDirectory(tmp_path / "run").read_records(TrainingStepRecord)
    assert [r.step for r in logged] == [50, 100, 150, 200]
    for r in logged:
        assert r.designs_per_s > 0 and r.fresh_designs_per_s == r.designs_per_s  # reuse 1
        assert 0.0 < r.data_wait_fraction < 1.0
    assert logged[-1].evaluation["heldout_loss"] == trainer.metrics["heldout_loss"]  # the last step's evaluation


def test_resume_continues_identically(tmp_path):
    config = _tiny_genome_config(steps=12)
    Trainer(config, tmp_path / "straight", log=lambda *_: None).run()
    short = GenomeConfig(model=config.model, train=config.train)
    first = Trainer(short, tmp_path / "resumed", log=lambda *_: None)
    first.run(max_minutes=0.0)  # stops after one step, with a checkpoint
    assert first.step == 1
    second = Trainer(config, tmp_path / "resumed", resume=True, log=lambda *_: None)
    assert second.step == 1
    second.run()
    a = load_vae(tmp_path / "straight" / "checkpoint.pt")
    b = load_vae(tmp_path / "resumed" / "checkpoint.pt")
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(x, y), name


@pytest.mark.slow
def test_compiled_training_takes_the_eager_steps(tmp_path):
    """train.compile runs the encoder and decoder torch.compile'd, the eps draw eager: the same
    seeded steps, so the same weights up to floating-point rounding, in the same checkpoint keys."""
    config = _tiny_genome_config(steps=3)
    compiled = GenomeConfig(model=config.model, train=dataclasses.replace(config.train, compile=True))
    eager = Trainer(config, tmp_path / "eager", log=lambda *_: None)
    initial = {k: v.clone() for k, v in eager.vae.state_dict().items()}
    eager.run()
    Trainer(compiled, tmp_path / "compiled", log=lambda *_: None).run()
    a = load_vae(tmp_path / "eager" / "checkpoint.pt").state_dict()
    b = load_vae(tmp_path / "compiled" / "checkpoint.pt").state_dict()
    assert a.keys() == b.keys()
    # the trained parameters (the latent stats measured after training are eigenvectors, which
    # amplify rounding; they are measured by the same eager code in both runs)
    for name, _ in eager.vae.named_parameters():
        assert torch.allclose(a[name], b[name], rtol=1e-4, atol=1e-5), name
    # the steps moved the weights well past that tolerance: the two runs are not two untouched models
    assert max(float((a[k] - initial[k]).abs().max()) for k in ("stem.weight", "expand.weight")) > 1e-3


def test_init_starts_from_an_exported_checkpoint_with_a_fresh_schedule(tmp_path):
    config = _tiny_genome_config(steps=12)
    Trainer(config, tmp_path / "first", log=lambda *_: None).run()
    source = load_vae(tmp_path / "first" / "checkpoint.pt")
    export = tmp_path / "export.pt"  # fp16 weights, no optimizer: what ships and what a GPU call brings back
    save_checkpoint(export, training_payload(source, config, step=12, metrics={}, half=True))
    tuned = GenomeConfig(model=config.model, train=TrainConfig(**{**vars(config.train), "seed": 1}))
    trainer = Trainer(tuned, tmp_path / "tuned", init=export, log=lambda *_: None)
    assert trainer.step == 0  # a new schedule
    weights = {k: v.float() for k, v in load_vae(export).state_dict().items()}
    for name, value in trainer.vae.state_dict().items():
        assert torch.equal(value.cpu(), weights[name]), name
    trainer.run(max_minutes=0.0)  # one step, then a checkpoint in the new run folder
    # a killed fine-tune given --init and --resume again resumes its own checkpoint
    again = Trainer(tuned, tmp_path / "tuned", resume=True, init=export, log=lambda *_: None)
    assert again.step == 1
    other = GenomeConfig(model=VAEConfig(grid=8, latent_size=16, width=4, levels=1, groups=4), train=config.train)
    with pytest.raises(ConfigError, match="cannot start from .*width"):
        Trainer(other, tmp_path / "other", init=export, log=lambda *_: None)


def test_resume_refuses_other_training_settings_or_other_starting_weights(tmp_path):
    """A resumed run takes its own steps: a command asking for another seed, loss weight or --init
    file would have its settings silently ignored (on a GPU machine a finished run then re-exported
    its old model as the new one), so it is refused; the schedule's length may change."""
    config = _tiny_genome_config(steps=4)
    Trainer(config, tmp_path / "first", log=lambda *_: None).run()
    export = tmp_path / "export.pt"
    save_checkpoint(export, training_payload(load_vae(tmp_path / "first" / "checkpoint.pt"), config, step=4, metrics={}, half=True))
    other_export = tmp_path / "other.pt"
    save_checkpoint(other_export, training_payload(load_vae(tmp_path / "first" / "checkpoint.pt"), config, step=3, metrics={}, half=True))
    tuned = GenomeConfig(model=config.model, train=dataclasses.replace(config.train, seed=1))
    Trainer(tuned, tmp_path / "tuned", init=export, log=lambda *_: None).run(max_minutes=0.0)
    for train, match in (
        (dataclasses.replace(tuned.train, seed=2), r"train.seed 1 -> 2"),
        (dataclasses.replace(tuned.train, weighted_ce=0.3), r"train.weighted_ce 1.0 -> 0.3"),
    ):
        with pytest.raises(ConfigError, match=f"cannot --resume .*{match}.*another --out"):
            Trainer(GenomeConfig(model=config.model, train=train), tmp_path / "tuned", resume=True, init=export, log=lambda *_: None)
    with pytest.raises(ConfigError, match=r"--init other.pt \(the run started from export.pt, other weights\)"):
        Trainer(tuned, tmp_path / "tuned", resume=True, init=other_export, log=lambda *_: None)
    # what only changes the schedule's length, speed or bookkeeping may change
    longer = GenomeConfig(model=config.model, train=dataclasses.replace(tuned.train, steps=9, data_workers=1, eval_every=7))
    resumed = Trainer(longer, tmp_path / "tuned", resume=True, init=export, log=lambda *_: None)
    assert resumed.step == 1 and resumed.start["name"] == "export.pt"
    assert resumed.start["sha256"] == load_vae(export).digest  # the file's stored digest, as eco.run records it
    resumed.run(max_minutes=0.0)  # its next checkpoint keeps the start
    assert Trainer(tuned, tmp_path / "tuned", resume=True, log=lambda *_: None).step == 2


class _FakeTime:
    """``time`` as eco.genome.train sees it, with a clock that advances 50 ms at every reading: the
    wall-time logic then sees the same times however loaded the machine is."""

    def __init__(self):
        import time

        self._time, self.now = time, 0.0

    def monotonic(self) -> float:
        self.now += 0.05
        return self.now

    def __getattr__(self, name):
        return getattr(self._time, name)


def test_fit_steps_ends_the_schedule_at_the_wall_time_limit_and_resume_keeps_it(tmp_path, monkeypatch):
    import dataclasses

    from eco.genome import train as train_module
    from eco.genome.checkpoint import checkpoint_config, read_checkpoint

    monkeypatch.setattr(train_module, "time", _FakeTime())
    base = _tiny_genome_config(steps=10**6)
    config = dataclasses.replace(base, train=dataclasses.replace(base.train, warmup_steps=40))
    trainer = Trainer(config, tmp_path / "fit", log=lambda *_: None)
    with pytest.raises(ConfigError, match="needs --max-minutes"):
        trainer.run(fit_steps=True)
    trainer.run(max_minutes=0.1, fit_steps=True)
    fitted = trainer.config.train.steps
    assert trainer.steps_fitted and 40 < fitted < 10**6
    # the count came from the measured rate: the run reaches most of it before the 6 s limit
    # (all of it unless the steps slowed down after the warm-up) and never runs past it
    assert 0.25 * fitted <= trainer.step <= fitted, (trainer.step, fitted)
    payload = read_checkpoint(tmp_path / "fit" / "checkpoint.pt")
    assert payload["steps_fitted"] and checkpoint_config(payload).train.steps == fitted
    assert payload["step"] == trainer.step
    # resumed with the original config (train.steps 1e6), the run keeps the fitted schedule
    again = Trainer(config, tmp_path / "fit", resume=True, log=lambda *_: None)
    assert again.config.train.steps == fitted and again.step == trainer.step
    short = dataclasses.replace(base, train=dataclasses.replace(base.train, warmup_steps=10))
    with pytest.raises(ConfigError, match="warmup_steps >= 20"):
        Trainer(short, tmp_path / "short", log=lambda *_: None).run(max_minutes=0.1, fit_steps=True)


def test_save_load_round_trip_identical_outputs(tmp_path):
    vae = tiny_vae(16, 2, seed=1)
    vae.latent_mean.copy_(torch.arange(8.0))
    config = GenomeConfig(model=vae.config)
    path = tmp_path / "vae.pt"
    save_checkpoint(path, training_payload(vae, config, step=7, metrics={"x": 1.0}))
    loaded = load_vae(path, expect_grid=16, expect_label_count=10, expect_latent_size=8)
    labels = generate_body_plans(3, 16, seed=0)
    for got, want in zip(loaded.encode(labels), vae.encode(labels)):
        np.testing.assert_array_equal(got, want)
    z = np.random.default_rng(0).standard_normal((3, 8)).astype(np.float32)
    np.testing.assert_array_equal(loaded.decode(z), vae.decode(z))
    assert loaded.step == 7 and loaded.metrics == {"x": 1.0}
    assert torch.equal(loaded.latent_mean, torch.arange(8.0))


def test_mismatched_checkpoint_is_refused_naming_both_values(tmp_path):
    vae = tiny_vae(16, 2)
    path = tmp_path / "vae.pt"
    save_checkpoint(path, training_payload(vae, GenomeConfig(model=vae.config), 0, {}))
    with pytest.raises(CheckpointError, match=r"grid 16.*expects grid 32"):
        load_vae(path, expect_grid=32)
    with pytest.raises(CheckpointError, match=r"label count 10.*expects label count 12"):
        load_vae(path, expect_label_count=12)
    with pytest.raises(CheckpointError, match=r"latent size 8.*expects latent size 512"):
        load_vae(path, expect_latent_size=512)


def test_truncated_or_corrupted_checkpoint_is_refused(tmp_path):
    vae = tiny_vae()
    path = tmp_path / "vae.pt"
    save_checkpoint(path, training_payload(vae, GenomeConfig(model=vae.config), 0, {}))
    raw = path.read_bytes()
    assert raw.startswith(MAGIC)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="corrupted or truncated"):
        load_vae(truncated)
    flipped = bytearray(raw)
    flipped[len(raw) // 2] ^= 0xFF
    corrupted = tmp_path / "corrupted.pt"
    corrupted.write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match="corrupted or truncated"):
        load_vae(corrupted)
    stub = tmp_path / "stub.pt"
    stub.write_bytes(raw[:10])
    with pytest.raises(CheckpointError, match="not an eco VAE checkpoint"):
        load_vae(stub)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_vae(tmp_path / "missing.pt")
    # no temporary file is left behind by the atomic write
    assert sorted(p.name for p in tmp_path.iterdir()) == ["corrupted.pt", "stub.pt", "truncated.pt", "vae.pt"]


def test_demo_prior_is_finite_of_latent_size():
    vae = tiny_vae(16, 2)
    demo = demo_design("quadruped-radial-8dof", 16)
    mean, std = demo_prior(vae, demo, count=16, seed=0)
    assert mean.shape == (8,) and std.shape == (8,)
    assert np.isfinite(mean).all() and np.isfinite(std).all()
    # bone re-indexing changes the encodings, so the spread is not zero
    assert std.max() > 0
    again = demo_prior(vae, demo, count=16, seed=0)
    np.testing.assert_array_equal(again[0], mean)
    with pytest.raises(ValueError, match=r"\(16, 16, 16\)"):
        demo_prior(vae, demo_design("biped", 32))


def test_genome_imports_no_higher_layer():
    """Nothing of eco.sim, eco.policy, eco.rl, eco.evo, eco.run, the kernels, Warp or Newton (whole
    module names: eco.rundir and eco.rundata sit below eco.genome, eco.run above it)."""
    code = (
        "import sys, eco.genome, eco.genome.train, eco.genome.evaluate, eco.genome.export;"
        "higher = ('eco.sim', 'eco.policy', 'eco.rl', 'eco.evo', 'eco.run', 'eco.kernels', 'warp', 'newton');"
        "bad = [m for m in sys.modules if any(m == h or m.startswith(h + '.') for h in higher)];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.slow
def test_train_cli_smoke(tmp_path):
    out = tmp_path / "cli"
    cmd = [
        sys.executable, "-m", "eco.genome", "train", "--out", str(out), "--threads", "1", "--set",
        "model.grid=8", "model.levels=1", "model.width=4", "model.latent_size=8", "model.groups=2",
        "train.steps=3", "train.batch_size=2", "train.eval_count=4", "train.stats_count=4", "train.eval_every=3",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert (out / "checkpoint.pt").is_file() and (out / "config.yaml").is_file()
    assert '"occupied_iou"' in result.stdout
    bad = subprocess.run(cmd[:6] + ["--set", "model.gird=8"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode != 0 and "gird" in bad.stderr


def test_weights_of_another_architecture_are_refused_with_a_checkpoint_error(tmp_path):
    vae = tiny_vae()
    payload = training_payload(vae, GenomeConfig(model=vae.config), 0, {})
    payload["state_dict"].pop(next(iter(payload["state_dict"])))  # as if written before a layer was added
    path = tmp_path / "old.pt"
    save_checkpoint(path, payload)
    with pytest.raises(CheckpointError, match="does not fit"):
        load_vae(path)


@pytest.mark.slow
def test_probe_fits_a_fixed_set():
    from eco.genome.probe import probe

    config = GenomeConfig(model=VAEConfig(grid=8, latent_size=64, width=8, levels=1, groups=4),
                          train=TrainConfig(steps=1, batch_size=8, lr=3e-3, beta=0.01, weighted_ce=0.1))
    rows = probe(config, designs=4, steps=250, report_every=125, log=lambda *_: None)
    assert [r["step"] for r in rows] == [0, 125, 250]
    # an untrained decoder reconstructs almost nothing; 250 steps on 4 fixed designs fit them
    assert rows[0]["occupied_iou"] < 0.2 and rows[-1]["occupied_iou"] > 0.9, rows
    # ... and four memorised designs do not generalise to four others
    assert rows[-1]["heldout_occupied_iou"] < rows[-1]["occupied_iou"] - 0.1, rows[-1]


def test_probe_init_starts_from_the_checkpoints_weights(tmp_path):
    from eco.genome.metrics import reconstruction_metrics
    from eco.genome.probe import probe

    config = GenomeConfig(model=VAEConfig(grid=8, latent_size=16, width=4, levels=1, groups=2),
                          train=TrainConfig(steps=1, batch_size=4, lr=1e-3))
    torch.manual_seed(3)
    path = tmp_path / "vae.pt"
    save_checkpoint(path, training_payload(VAE(config.model), config, step=7, metrics={}))
    rows = probe(config, designs=4, steps=0, init=path, log=lambda *_: None)
    vae = load_vae(path)
    designs = heldout_designs(8, 4, 5)  # the probe's fixed set: seed 5, every design
    expected = reconstruction_metrics(designs, vae.decode(vae.encode(designs)[0]))
    assert rows[0]["occupied_iou"] == pytest.approx(expected["occupied_iou"])
    assert rows[0]["bone_iou"] == pytest.approx(expected["bone_iou"], nan_ok=True)
    other = GenomeConfig(model=dataclasses.replace(config.model, width=8), train=config.train)
    with pytest.raises(ConfigError, match="--init"):
        probe(other, designs=4, steps=0, init=path, log=lambda *_: None)


def test_valid_body_plans_all_compile_and_extend_deterministically():
    from eco.genome.data import valid_body_plans
    from eco.morph import compile_robot

    a = valid_body_plans(12, 16, seed=5)
    assert a.shape == (12, 16, 16, 16) and a.dtype == np.uint8
    assert all(bool(compile_robot(d)) for d in a)
    assert np.array_equal(valid_body_plans(5, 16, seed=5), a[:5])  # a larger count extends a smaller one
    assert not np.array_equal(valid_body_plans(5, 16, seed=6), a[:5])
    # the unfiltered stream of the first chunk holds designs that fail (the base rate is ~0.54)
    assert not all(bool(compile_robot(d)) for d in generate_body_plans(32, 16, step_seed(5, 0)))
    assert valid_body_plans(0, 16, seed=5).shape == (0, 16, 16, 16)
    with pytest.raises(RuntimeError, match="designs compile; 1000 were asked for"):
        valid_body_plans(1000, 16, seed=5, max_draws=1)


def test_valid_only_training_filters_batches_and_latent_stats_not_the_heldout_set(tmp_path):
    from eco.morph import compile_robot

    batches = SyntheticBatches(grid=16, batch_size=3, seed=2, valid_only=True)
    assert torch.equal(batches[4], batches[4])
    assert all(bool(compile_robot(d)) for d in batches[4].numpy())
    base = _tiny_genome_config(steps=2)
    config = GenomeConfig(
        model=VAEConfig(grid=16, latent_size=16, width=4, levels=2, groups=4),
        train=dataclasses.replace(base.train, batch_size=2, eval_count=8, stats_count=6, valid_only=True),
    )
    trainer = Trainer(config, tmp_path / "run", log=lambda *_: None)
    assert all(bool(compile_robot(d)) for d in trainer.stats_designs)
    # held-out metrics stay on the unfiltered designs, comparable with runs without the filter
    assert np.array_equal(trainer.heldout, heldout_designs(16, 8, config.train.heldout_seed))
    trainer.run()
    assert load_vae(tmp_path / "run" / "checkpoint.pt").genome_config.train.valid_only


def test_export_keeps_the_lineage_of_staged_training(tmp_path, capsys):
    import json

    from eco.genome.export import main as export_main

    config = _tiny_genome_config(steps=5)
    source = tmp_path / "run.pt"
    save_checkpoint(source, training_payload(VAE(config.model), config, step=5, metrics={}))

    def export(name: str, *extra: str) -> dict:
        export_main([str(source), str(tmp_path / f"{name}.pt"), "--count", "4", "--train-command", f"train {name}",
                     "--note", f"stage {name}", *extra])
        return json.loads((tmp_path / f"{name}.json").read_text())

    assert "lineage" not in export("a")
    b = export("b", "--lineage", str(tmp_path / "a.json"))
    assert [s["run"] for s in b["lineage"]] == ["a", "b"]
    assert b["lineage"][0]["designs"] is None and b["lineage"][1]["designs"] == 5 * config.train.batch_size
    assert b["lineage"][1]["train_command"] == "train b" == b["train_command"]
    assert b["lineage"][1]["metrics"]["occupied_iou"] == b["metrics"]["occupied_iou"]
    c = export("c", "--lineage", str(tmp_path / "b.json"))
    assert [s["run"] for s in c["lineage"]] == ["a", "b", "c"] and c["lineage"][:2] == b["lineage"]
    (tmp_path / "list.json").write_text("[1, 2]\n")
    for bad, message in (("missing.json", "does not exist"), ("list.json", "holds a JSON list")):
        capsys.readouterr()
        assert export_main([str(source), str(tmp_path / "d.pt"), "--lineage", str(tmp_path / bad)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("eco genome export: error: --lineage: ") and message in err, err
        assert not (tmp_path / "d.pt").exists()  # refused before anything was written


def _random_orthonormal(d: int, seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((d, d)))
    return q.astype(np.float32)


def test_principal_latent_basis_decorrelates_the_encoded_designs_and_changes_no_decode():
    from eco.genome.metrics import latent_stats

    vae = tiny_vae(8, 1, seed=3)
    designs = generate_body_plans(64, 8, seed=4)
    raw_mean, raw_logvar = vae.encode(designs, raw=True)
    raw_decoded = vae.decode(raw_mean)  # identity basis: genome and network coordinates coincide
    mean, std, basis = latent_stats(vae, designs, "principal")
    np.testing.assert_allclose(basis.T.astype(np.float64) @ basis, np.eye(8), atol=1e-5)
    assert np.all(np.diff(std) <= 0), "axes are ordered by variance, largest first"
    np.testing.assert_array_equal(latent_stats(vae, designs, "principal")[2], basis)  # deterministic
    vae.set_latent_stats(mean, std, basis)
    z, logvar = vae.encode(designs)
    np.testing.assert_allclose(z, raw_mean @ basis, atol=1e-5)
    cov = np.cov(z.T.astype(np.float64), bias=True)
    assert np.abs(cov - np.diag(np.diag(cov))).max() < 1e-6 * np.diag(cov).max()  # uncorrelated
    np.testing.assert_allclose(z.mean(0), mean, atol=1e-5)
    np.testing.assert_allclose(z.std(0), std, rtol=1e-4)
    # exact per-dimension posterior variances in the new basis: exp(logvar) @ basis**2
    np.testing.assert_allclose(np.exp(logvar), np.exp(raw_logvar) @ basis.astype(np.float64) ** 2, rtol=1e-4)
    np.testing.assert_array_equal(vae.decode(z), raw_decoded)  # a change of coordinates, not of model
    identity_mean, identity_std, identity = latent_stats(vae, designs, "identity")
    np.testing.assert_array_equal(identity, np.eye(8, dtype=np.float32))
    np.testing.assert_allclose(identity_std, raw_mean.std(0), rtol=1e-5)


def test_permutation_basis_permutes_encode_and_decode_exactly():
    vae = tiny_vae(8, 1, seed=5)
    designs = generate_body_plans(4, 8, seed=6)
    raw_mean, raw_logvar = vae.encode(designs, raw=True)
    order = np.array([3, 0, 7, 1, 6, 2, 5, 4])
    basis = np.eye(8, dtype=np.float32)[:, order]  # genome axis j is network axis order[j]
    vae.set_latent_stats(np.zeros(8), np.ones(8), basis)
    mean, logvar = vae.encode(designs)
    np.testing.assert_array_equal(mean, raw_mean[:, order])
    np.testing.assert_allclose(logvar, raw_logvar[:, order], rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="orthonormal"):
        vae.set_latent_stats(np.zeros(8), np.ones(8), 2 * basis)


def test_non_identity_basis_round_trips_and_an_old_checkpoint_loads_with_the_identity(tmp_path):
    vae = tiny_vae(8, 1, seed=7)
    vae.set_latent_stats(np.arange(8.0), np.full(8, 0.5), _random_orthonormal(8, 0))
    config = GenomeConfig(model=vae.config)
    payload = training_payload(vae, config, step=3, metrics={})
    save_checkpoint(tmp_path / "new.pt", payload)
    loaded = load_vae(tmp_path / "new.pt")
    assert torch.equal(loaded.latent_basis, vae.latent_basis) and not loaded.identity_basis
    designs = generate_body_plans(3, 8, seed=0)
    for got, want in zip(loaded.encode(designs), vae.encode(designs)):
        np.testing.assert_array_equal(got, want)
    # a checkpoint written before the basis existed: its stats are in the network's coordinates
    del payload["state_dict"]["latent_basis"]
    save_checkpoint(tmp_path / "old.pt", payload)
    old = load_vae(tmp_path / "old.pt")
    assert old.identity_basis
    np.testing.assert_array_equal(old.encode(designs)[0], vae.encode(designs, raw=True)[0])


def test_latent_basis_config_value_is_checked():
    with pytest.raises(ConfigError, match="latent_basis.*not one of"):
        load_genome_config(None, {"train": {"latent_basis": "pca"}})


def test_export_remeasure_latent_measures_the_configs_basis_as_the_trainer_does(tmp_path):
    from eco.genome.data import latent_stats_designs
    from eco.genome.export import main as export_main
    from eco.genome.metrics import latent_stats

    config = _tiny_genome_config(steps=5)
    torch.manual_seed(0)
    vae = VAE(config.model)
    source = tmp_path / "run.pt"
    save_checkpoint(source, training_payload(vae, config, step=5, metrics={}))  # identity, mean 0, std 1
    export_main([str(source), str(tmp_path / "a.pt"), "--count", "4", "--remeasure-latent"])
    exported = load_vae(tmp_path / "a.pt")
    assert config.train.latent_basis == "principal" and not exported.identity_basis
    # measured with the exported (fp16-rounded) weights: equal to measuring on the export itself
    np.testing.assert_array_equal(
        exported.latent_basis.numpy(), latent_stats(exported, latent_stats_designs(config), "principal")[2])
    # so measuring again from the export changes nothing: the shipped model can be re-made from itself
    export_main([str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--count", "4", "--remeasure-latent"])
    again = load_vae(tmp_path / "b.pt")
    for name in ("latent_mean", "latent_std", "latent_basis"):
        assert torch.equal(getattr(again, name), getattr(exported, name)), name


def test_export_measures_on_the_device_it_is_given(tmp_path, monkeypatch):
    """``--device`` is where the latent stats are measured, not only the evaluation: a 32³ export
    on a GPU machine otherwise encoded its 20000 stats designs on the CPU (most of 127 s)."""
    import eco.genome.export as export

    config = _tiny_genome_config(steps=5)
    torch.manual_seed(0)
    source = tmp_path / "run.pt"
    save_checkpoint(source, training_payload(VAE(config.model), config, step=5, metrics={}))
    asked = {}
    real_load, real_evaluate = export.load_vae, export.evaluate_checkpoint

    def load(path, device="cpu", **kwargs):  # no GPU here: record where it was asked to run, run on the CPU
        asked["measure"] = device
        return real_load(path, **kwargs)

    def evaluate(path, device="cpu", **kwargs):
        asked["evaluate"] = device
        return real_evaluate(path, **kwargs)

    monkeypatch.setattr(export, "load_vae", load)
    monkeypatch.setattr(export, "evaluate_checkpoint", evaluate)
    export.main([str(source), str(tmp_path / "a.pt"), "--count", "4", "--remeasure-latent", "--device", "cuda:1"])
    assert asked == {"measure": "cuda:1", "evaluate": "cuda:1"}
    export.main([str(source), str(tmp_path / "b.pt"), "--count", "4", "--remeasure-latent"])
    assert asked == {"measure": "cpu", "evaluate": "cpu"}


def test_valid_body_plans_in_worker_processes_are_the_same_designs():
    from eco.genome.data import valid_body_plans

    serial = valid_body_plans(40, 8, seed=3)
    assert np.array_equal(valid_body_plans(40, 8, seed=3, workers=2), serial)
    assert np.array_equal(valid_body_plans(7, 8, seed=3, workers=2), serial[:7])
    with pytest.raises(RuntimeError, match="only .* of 32 generated 8\\^3 designs compile; 1000 were asked for"):
        valid_body_plans(1000, 8, seed=3, max_draws=1, workers=2)


@pytest.mark.slow
def test_export_stats_count_measures_on_that_many_designs_and_records_it(tmp_path, capsys):
    from eco.genome.data import latent_stats_designs
    from eco.genome.export import main as export_main
    from eco.genome.metrics import latent_stats

    tiny = _tiny_genome_config(steps=5)
    # valid designs only: the export's workers generate them
    config = GenomeConfig(model=tiny.model, train=dataclasses.replace(tiny.train, valid_only=True))
    torch.manual_seed(0)
    vae = VAE(config.model)
    source = tmp_path / "run.pt"
    save_checkpoint(source, training_payload(vae, config, step=5, metrics={}))
    count = 2 * config.train.stats_count + 3
    export_main([str(source), str(tmp_path / "a.pt"), "--count", "4", "--remeasure-latent",
                 "--stats-count", str(count), "--workers", "2"])
    exported = load_vae(tmp_path / "a.pt")
    assert exported.genome_config.train.stats_count == count
    # its progress goes to stderr (stdout is the sidecar), saying what it measured on
    progress = capsys.readouterr().err
    assert f"latent stats measured on {count} designs" in progress and "evaluated on 4 held-out designs" in progress
    designs = latent_stats_designs(exported.genome_config)
    assert len(designs) == count and np.array_equal(designs[: config.train.stats_count], latent_stats_designs(config))
    expected = latent_stats(exported, designs, config.train.latent_basis)
    for name, value in zip(("latent_mean", "latent_std", "latent_basis"), expected):
        np.testing.assert_array_equal(getattr(exported, name).numpy(), value, err_msg=name)
    # the default count measures something else: the option is not ignored
    assert not np.array_equal(latent_stats(exported, latent_stats_designs(config), "principal")[1], expected[1])
    # and re-exporting the export (its config now says the count) reproduces it
    export_main([str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--count", "4", "--remeasure-latent"])
    again = load_vae(tmp_path / "b.pt")
    for name in ("latent_mean", "latent_std", "latent_basis"):
        assert torch.equal(getattr(again, name), getattr(exported, name)), name


@pytest.mark.parametrize("args, message", [
    (["--stats-count", "100"], "--stats-count needs --remeasure-latent"),
    (["--remeasure-latent", "--stats-count", "1"], "at least 2 designs"),
    (["--workers", "-1"], "--workers must be >= 0"),
    (["--calibrate-bone", "-1"], "--calibrate-bone must be >= 0"),
    (["--calibrate-bone", "3", "--bone-random", "0"], "--bone-random >= 1"),
    (["--calibrate-bone", "3", "--bone-min-valid", "1.5"], "--bone-min-valid is a fraction in [0, 1], got 1.5"),
    (["--calibrate-bone", "3", "--bone-min-occupied", "-0.1"], "--bone-min-occupied is a fraction in [0, 1], got -0.1"),
    (["--calibrate-bone", "3", "--bone-empty", "0,x"], "expected comma-separated numbers like 0,0.2,0.4, got '0,x'"),
    (["--calibrate-bone", "3", "--bone-empty", "nan"], "expected one or more offsets in [-5, 5] logit units"),
])
def test_export_refuses_bad_stats_options_in_one_line(tmp_path, capsys, args, message):
    from eco.genome.export import main as export_main

    with pytest.raises(SystemExit):
        export_main([str(tmp_path / "missing.pt"), str(tmp_path / "a.pt")] + args)
    err = capsys.readouterr().err
    assert message in err and not (tmp_path / "a.pt").exists()


def test_export_calibrate_bone_sets_the_bone_bias_and_records_the_trade(tmp_path):
    from eco.genome.export import main as export_main
    from eco.morph.spec import FIRST_BONE

    config = _tiny_genome_config(steps=5)
    torch.manual_seed(0)
    source = tmp_path / "run.pt"
    save_checkpoint(source, training_payload(VAE(config.model), config, step=5, metrics={}))
    export_main([str(source), str(tmp_path / "a.pt"), "--count", "3", "--calibrate-bone", "3", "--bone-random", "4",
                 "--bone-min-valid", "0", "--bone-min-occupied", "0"])
    sidecar = json.loads((tmp_path / "a.json").read_text())
    record = sidecar["bone_calibration"]
    assert record["count"] == 3 and record["random_count"] == 4 and record["min_random_valid"] == 0.0
    assert record["empty_offset"] == 0.0 and {r["empty"] for r in record["grid"]} == {0.0}
    by_offset = {r["bone"]: r for r in record["grid"]}
    # with no floor on the valid fraction, the offset of the best bone IoU (nearest 0 on a tie)
    assert record["bone_offset"] == max(by_offset, key=lambda b: (round(by_offset[b]["bone_iou"], 12), -abs(b)))
    assert record["bone_offset"] != 0.0 and 0.0 in by_offset  # this untrained model's best is below 0
    bias = load_vae(tmp_path / "a.pt").logit_bias
    assert torch.allclose(bias[FIRST_BONE:], torch.full_like(bias[FIRST_BONE:], record["bone_offset"]))
    assert not bias[:FIRST_BONE].any()
    # the joint search: the chosen empty offset lands in the empty class's bias
    export_main([str(source), str(tmp_path / "b.pt"), "--count", "3", "--calibrate-bone", "3", "--bone-random", "4",
                 "--bone-min-valid", "0", "--bone-min-occupied", "0", "--bone-empty", "0,0.5"])
    record = json.loads((tmp_path / "b.json").read_text())["bone_calibration"]
    assert {(r["empty"], r["bone"]) for r in record["grid"]} == {(e, b) for e in (0.0, 0.5) for b in by_offset}
    bias = load_vae(tmp_path / "b.pt").logit_bias
    assert bias[0].item() == pytest.approx(record["empty_offset"]) and bias[1].item() == 0.0
    assert torch.allclose(bias[FIRST_BONE:], torch.full_like(bias[FIRST_BONE:], record["bone_offset"]))


def test_evaluate_design_seed_measures_another_set_of_designs(tmp_path):
    """``eco genome evaluate --design-seed S``: the reconstruction figures of the designs of seed S
    instead of the held-out seed's (the random-latent ones are left to ``--seed``)."""
    from eco.genome.evaluate import evaluate_checkpoint

    config = _tiny_genome_config(steps=5)
    torch.manual_seed(0)
    path = tmp_path / "tiny.pt"
    save_checkpoint(path, training_payload(VAE(config.model), config, step=5, metrics={}))
    vae = load_vae(path)
    default = evaluate_checkpoint(str(path), count=6, random_count=4)
    other_seed = config.train.heldout_seed + 3
    other = evaluate_checkpoint(str(path), count=6, random_count=4, design_seed=other_seed)
    for name, seed, metrics in (("default", config.train.heldout_seed, default), ("other", other_seed, other)):
        designs = heldout_designs(8, 6, seed)
        expected = reconstruction_metrics(designs, vae.decode(vae.encode(designs)[0]))
        assert metrics["occupied_iou"] == pytest.approx(expected["occupied_iou"], abs=1e-12), name
    assert other["occupied_iou"] != default["occupied_iou"]
    assert other["valid_fraction_random"] == default["valid_fraction_random"]  # same latents (seed 0)

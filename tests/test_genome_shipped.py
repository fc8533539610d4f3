"""The VAE checkpoint shipped in eco/assets/vae/: loads, is small, and decodes designs that compile."""

from __future__ import annotations

import dataclasses
import itertools
import json
import shlex
from pathlib import Path

import numpy as np
import pytest
import torch

from eco.config import parse_overrides
from eco.genome import SHIPPED_GRID, demo_prior, load_vae, shipped_checkpoint
from eco.genome.config import load_genome_config
from eco.morph import compile_robot, demo_design, generate_body_plans

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]

#: The bar a shipped model of each grid must meet on held-out designs (issue 19: occupied IoU, bone
#: IoU, valid fraction of random latents; 64^3 at least 0.85 / 0.65 / 0.4). Written here, not read
#: from eco.genome.evaluate (whose QUALITY_BARS a test checks against it).
BARS = {
    16: {"occupied_iou": 0.90, "bone_iou": 0.75, "valid_fraction_random": 0.5},
    32: {"occupied_iou": 0.90, "bone_iou": 0.75, "valid_fraction_random": 0.5},
    64: {"occupied_iou": 0.85, "bone_iou": 0.65, "valid_fraction_random": 0.4},
}


def test_shipped_checkpoint_is_small_and_has_its_sidecar():
    path = shipped_checkpoint()
    assert path.stat().st_size < 20 * 2**20
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["bytes"] == path.stat().st_size
    assert "eco.genome.train" in sidecar["train_command"]
    assert sidecar["metrics"]["heldout_count"] == 1000


def _set_overrides(command: str) -> list[str]:
    """The KEY=VALUE items after ``--set`` in a training command line."""
    words = shlex.split(command)
    items = words[words.index("--set") + 1 :] if "--set" in words else []
    return list(itertools.takewhile(lambda w: not w.startswith("--"), items))


def test_shipped_checkpoint_config_is_configs_vae_grid16_yaml_with_its_commands_overrides():
    # the YAML and the sidecar's command document how the shipped model was trained: they must not
    # drift apart. The model was trained in stages (sidecar "lineage"), each continuing the last one's
    # export from configs/vae/grid16.yaml with --set overrides; the checkpoint holds the last stage's.
    vae = load_vae(shipped_checkpoint())
    sidecar = json.loads(shipped_checkpoint().with_suffix(".json").read_text())
    lineage = sidecar["lineage"]
    assert lineage[-1]["train_command"] == sidecar["train_command"]
    assert all("--config configs/vae/grid16.yaml" in stage["train_command"] for stage in lineage)
    assert all(stage["metrics"]["occupied_iou"] > 0 for stage in lineage)
    documented = load_genome_config(ROOT / "configs/vae/grid16.yaml", parse_overrides(_set_overrides(sidecar["train_command"])))
    shipped = dataclasses.asdict(vae.genome_config)
    expected = dataclasses.asdict(documented)
    if "--fit-steps" in sidecar["train_command"]:  # train.steps was fitted to the wall time
        shipped["train"].pop("steps"), expected["train"].pop("steps")
    assert shipped == expected
    assert sidecar["metrics"]["step"] == vae.step


def test_shipped_random_latent_decodes_to_a_valid_robot():
    vae = load_vae(shipped_checkpoint(), expect_grid=SHIPPED_GRID, expect_label_count=10, expect_latent_size=512)
    rng = np.random.default_rng(0)
    mean, std = vae.latent_mean.numpy(), vae.latent_std.numpy()
    z = (mean + std * rng.standard_normal((16, mean.shape[0]))).astype(np.float32)
    designs = vae.decode(z)
    assert designs.shape == (16, SHIPPED_GRID, SHIPPED_GRID, SHIPPED_GRID)
    valid = [bool(compile_robot(d)) for d in designs]
    # the sidecar's valid fraction of random latents is >= 0.5; 16 draws hold at least one valid one
    assert sum(valid) >= 1, valid


def test_shipped_reconstructs_synthetic_designs():
    vae = load_vae(shipped_checkpoint())
    designs = generate_body_plans(16, SHIPPED_GRID, seed=123)
    decoded = vae.decode(vae.encode(designs)[0])
    occupied = np.logical_and(designs > 0, decoded > 0).sum() / np.logical_or(designs > 0, decoded > 0).sum()
    assert occupied > 0.8, occupied  # the shipped model: 0.90 on 1000 held-out (sidecar)


def test_shipped_demo_prior_decodes_to_the_demo_shape():
    vae = load_vae(shipped_checkpoint())
    demo = demo_design("quadruped-bilateral-4dof", SHIPPED_GRID)
    mean, std = demo_prior(vae, demo, count=32, seed=0)
    assert mean.shape == (512,) and np.isfinite(mean).all() and np.isfinite(std).all()
    decoded = vae.decode(mean)[0]
    iou = np.logical_and(demo > 0, decoded > 0).sum() / np.logical_or(demo > 0, decoded > 0).sum()
    assert iou > 0.5, iou  # measured 0.67 (radial quadruped: 0.48, biped: 0.76)


@pytest.mark.slow
def test_shipped_checkpoint_meets_the_quality_bar_on_a_subsample():
    # the bar, re-measured (not read from the sidecar) on the first 300 held-out designs and
    # the first 400 of the sidecar's 1000 random latents: catches a regression in encode/decode or
    # in the genome basis that the sidecar, written once, would not
    from eco.genome.data import heldout_designs
    from eco.genome.metrics import evaluate_vae

    vae = load_vae(shipped_checkpoint())
    metrics = evaluate_vae(vae, heldout_designs(SHIPPED_GRID, 300, vae.genome_config.train.heldout_seed), random_count=400, seed=0)
    for key, bar in BARS[SHIPPED_GRID].items():
        assert metrics[key] >= bar, (key, metrics[key], bar)


def test_the_evaluator_judges_by_the_same_bars():
    """``eco genome evaluate`` and the sidecars' verdicts use eco.genome.evaluate's bars: the ones above."""
    from eco.genome.evaluate import quality_bar

    assert {grid: quality_bar(grid) for grid in BARS} == BARS


# ---------------------------------------------------------------- every shipped grid (16, 32, 64)
# grid16.pt, grid32.pt and grid64.pt are committed: their tests always run (a missing file fails).

from eco.genome import shipped_grids  # noqa: E402
from eco.genome.checkpoint import CheckpointError  # noqa: E402


def _shipped(grid: int):
    assert grid in shipped_grids(), f"eco/assets/vae/grid{grid}.pt is committed and must be there"
    return shipped_checkpoint(grid)


GRIDS = [16, 32, 64]


@pytest.mark.parametrize("grid", GRIDS)
def test_every_shipped_model_is_small_with_a_sidecar_that_gives_its_stages(grid):
    path = _shipped(grid)
    assert path.stat().st_size <= 20 * 10**6
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["bytes"] == path.stat().st_size and sidecar["metrics"]["heldout_count"] == 1000
    assert sidecar["metrics"]["grid"] == grid and sidecar["metrics"]["meets_quality_bar"] is True
    assert all("eco.genome.train" in stage["train_command"] for stage in sidecar["lineage"])
    # the checkpoint's config is its last stage's --config file with that command's --set overrides
    vae = load_vae(path, expect_grid=grid, expect_label_count=10, expect_latent_size=512)
    words = shlex.split(sidecar["train_command"])
    documented = load_genome_config(words[words.index("--config") + 1], parse_overrides(_set_overrides(sidecar["train_command"])))
    shipped, expected = dataclasses.asdict(vae.genome_config), dataclasses.asdict(documented)
    if "--fit-steps" in sidecar["train_command"]:
        shipped["train"].pop("steps"), expected["train"].pop("steps")
    # the latent stats are measured at export (`--stats-count N`, weights unchanged), possibly on more
    # designs than training took; the sidecar must say how many
    stats_count, trained_with = shipped["train"].pop("stats_count"), expected["train"].pop("stats_count")
    assert stats_count == trained_with or (stats_count > trained_with and str(stats_count) in sidecar["export_command"] + sidecar["note"])
    assert shipped == expected


@pytest.mark.slow
@pytest.mark.parametrize("grid", GRIDS)
def test_every_shipped_model_decodes_valid_designs_and_meets_its_bar_on_a_subsample(grid):
    # re-measured, not read from the sidecar: the first held-out designs and random latents of the
    # sidecar's seed (fewer at 64^3, where each costs 8x); the pooled figures of a few hundred designs
    # scatter by about 0.01 around the 1000-design ones
    from eco.genome.data import heldout_designs
    from eco.genome.metrics import evaluate_vae

    vae = load_vae(_shipped(grid))
    held, random_count = {16: (300, 400), 32: (200, 300), 64: (100, 200)}[grid]
    metrics = evaluate_vae(vae, heldout_designs(grid, held, vae.genome_config.train.heldout_seed), random_count=random_count, seed=0)
    margin = ({"occupied_iou": 0.0, "bone_iou": 0.0, "valid_fraction_random": 0.0} if grid == 16
              else {"occupied_iou": 0.01, "bone_iou": 0.015, "valid_fraction_random": 0.04})
    for key, bar in BARS[grid].items():
        assert metrics[key] >= bar - margin[key], (key, metrics[key], bar)
    assert metrics["valid_fraction_random"] * random_count >= 1  # some random latents decode to robots


def test_a_paper_config_resolves_its_shipped_vae_by_grid():
    from eco.run.config import load_run_config
    from eco.run.loop import vae_path

    config = load_run_config(ROOT / "configs/paper/upright-moe.yaml")
    assert config.grid == 64 and config.vae_checkpoint == "shipped"
    vae = load_vae(vae_path(config), expect_grid=64)  # grid64.pt is committed
    assert vae.config.grid == 64 and vae.config.latent_size == 512


def test_a_grid_without_a_shipped_vae_is_refused_in_one_line_naming_only_jobs_that_exist():
    from eco.genome import GPU_JOB_GRIDS

    root = ROOT
    with pytest.raises(CheckpointError) as err:
        shipped_checkpoint(48)
    message = str(err.value)
    assert "\n" not in message and "grid48.pt is missing" in message and "eco genome train" in message
    assert f"shipped grids: {', '.join(map(str, shipped_grids()))}" in message
    assert "vae48.sh" not in message  # no such GPU job
    for grid in GPU_JOB_GRIDS:  # the grids that have one: the scripts the message would name exist
        assert (root / f"scripts/gpu/vae{grid}.sh").is_file()

"""eco.analysis on synthetic run directories with known answers (eco.analysis.synthetic writes them)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import orthogonal_procrustes

from eco.analysis.load import load_sweeps
from eco.analysis.stats import BootstrapSettings, ScatterAccumulator, compare, cumulative_max, holm, mean_ci, rank_sorted
from eco.analysis.synthetic import planar_path, write_sweep, write_trial

ROOT = Path(__file__).resolve().parents[1]
FAST = BootstrapSettings(n_resamples=999, seed=0)


# ---- statistics ------------------------------------------------------------------------------------------
def test_bootstrap_ci_covers_the_mean_at_about_the_stated_rate():
    """200 samples of 30 from N(1, 2^2): the 95% BCa CI of the mean covers 1 in 90-99% of them."""
    rng = np.random.default_rng(3)
    data = rng.normal(1.0, 2.0, size=(30, 200))  # trials x repetitions: one CI per column
    mean, low, high = mean_ci(data, BootstrapSettings(n_resamples=4999, seed=0))
    coverage = np.mean((low <= 1.0) & (1.0 <= high))
    assert 0.90 <= coverage <= 0.99, coverage
    assert np.all(low <= mean) and np.all(mean <= high)
    np.testing.assert_allclose(mean, data.mean(axis=0))


def test_mean_ci_edge_cases():
    assert np.isnan(mean_ci(np.array([0.3]), FAST)[1])  # one trial: no CI
    m, lo, hi = mean_ci(np.array([0.5, 0.5, 0.5]), FAST)  # no spread: a point
    assert m == lo == hi == 0.5
    values = np.array([[1.0, 2.0], [2.0, np.nan], [3.0, 4.0]])  # a trial missing a column
    mean, low, high = mean_ci(values, FAST)
    np.testing.assert_allclose(mean, [2.0, 3.0])
    assert np.all(np.isfinite(low)) and np.all(low <= mean)


def test_the_resampled_mean_is_the_same_float_for_every_order_of_the_same_trials():
    """Bootstrap ties: a resample that reorders the observed trials must equal the observed mean
    exactly, or BCa's bias correction depends on summation order (and so on the CPU)."""
    import itertools

    from eco.analysis.stats import _mean

    x = np.random.default_rng(1).random(5) * 3.0
    orders = np.array(list(itertools.permutations(x)))  # (120, 5)
    along_last = _mean(orders, axis=-1)
    assert along_last.shape == (120,) and np.all(along_last == _mean(x))  # bitwise, not approx
    assert np.all(_mean(orders.T, axis=0) == _mean(x))
    assert _mean(x) == pytest.approx(np.mean(x), rel=1e-15)
    assert _mean(np.array([[1.0, 2.0], [3.0, 5.0]]), axis=0).tolist() == [2.0, 3.5]


def test_cumulative_max_is_monotone_and_skips_missing():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 50))
    x[rng.random(x.shape) < 0.2] = np.nan
    x[:, 0] = np.nan
    x[:, 1] = rng.normal(size=4)
    c = cumulative_max(x)
    assert np.all(np.isnan(c[:, 0])) and np.all(np.isfinite(c[:, 1:]))
    assert np.all(np.diff(c[:, 1:], axis=1) >= 0)
    for row, raw in zip(c, x):
        for g in range(1, x.shape[1]):
            assert row[g] == np.nanmax(raw[: g + 1])


def test_rank_sorting_of_routing_weights():
    routing = np.array([[0.1, 0.7, 0.2], [0.5, 0.2, 0.3]])
    np.testing.assert_allclose(rank_sorted(routing), [0.6, 0.25, 0.15])
    perm = routing[:, [2, 0, 1]]  # which index an expert has does not matter
    np.testing.assert_allclose(rank_sorted(perm), rank_sorted(routing))
    collapsed = np.tile([0.0, 1.0, 0.0, 0.0], (5, 1))
    np.testing.assert_allclose(rank_sorted(collapsed), [1, 0, 0, 0])


def test_permutation_p_small_for_different_conditions_large_for_identical():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.0, 1.0, 8), rng.normal(4.0, 1.0, 8)
    d = compare(b, a, FAST, ("b", "a"))
    assert d.p_value < 0.01 and d.low > 0 and d.difference == pytest.approx(b.mean() - a.mean())
    same = compare(a, a[::-1].copy(), FAST)
    assert same.p_value == pytest.approx(1.0) and same.difference == pytest.approx(0.0)
    c, e = rng.normal(0.0, 1.0, 8), rng.normal(0.0, 1.0, 8)
    assert compare(c, e, FAST).p_value > 0.05
    assert np.isnan(compare(a[:1], b, FAST).p_value)  # one trial a side: no test


def test_holm_adjustment():
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    assert np.isnan(holm([np.nan, 0.2])[0])


def test_pca_recovers_a_known_planar_path(tmp_path):
    """Latent means on a known 2D plane of R^40: their PC1/PC2 projection is the path up to rotation/sign."""
    from eco.analysis.figures.latent import latent_panel

    generations, d = 8, 40
    rng = np.random.default_rng(5)
    plane = np.linalg.qr(rng.normal(size=(d, 2)))[0].T  # orthonormal rows
    for k in range(2):
        write_trial(tmp_path / "moe" / f"seed-{k}", seed=k, generations=generations, latent_dim=d, plane=plane,
                    latent_noise=0.02, population=6)
    sweep = load_sweeps([tmp_path])
    notes = []
    panel = latent_panel(sweep, "flat", notes)
    assert panel is not None and not notes
    path = planar_path(generations)
    path = path - path.mean(axis=0)
    for trace in panel.traces["moe"]:
        projected = trace.mean - trace.mean.mean(axis=0)
        rotation, _ = orthogonal_procrustes(projected, path)
        assert np.abs(projected @ rotation - path).max() < 0.05
    assert panel.explained.sum() > 0.99


def test_scatter_pca_matches_numpy():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(300, 6)) @ rng.normal(size=(6, 6))
    acc = ScatterAccumulator()
    for chunk in np.array_split(x, 7):
        acc.add(chunk)
    mean, axes, ratio = acc.components(2)
    np.testing.assert_allclose(mean, x.mean(axis=0))
    _, s, vt = np.linalg.svd(x - x.mean(axis=0), full_matrices=False)
    for axis, ref in zip(axes, vt[:2]):
        assert abs(abs(axis @ ref) - 1.0) < 1e-8
    np.testing.assert_allclose(ratio, (s**2 / (s**2).sum())[:2])


def test_exposed_faces_and_coarsening():
    from eco.analysis.figures.designs import coarsen, exposed_faces

    grid = np.full((3, 3, 3), -2, dtype=np.int32)
    grid[1, 1, 1] = 0
    assert exposed_faces(grid)[0].shape == (6, 4, 3)
    grid[1, 1, 2] = 0  # same bone: the shared face is hidden
    assert len(exposed_faces(grid)[1]) == 10
    grid[1, 1, 2] = -1  # soft next to bone: both faces drawn, so the bone shows through the tissue
    quads, owner, normals = exposed_faces(grid)
    assert len(owner) == 12 and sorted(set(owner.tolist())) == [-1, 0]
    assert np.all(np.abs(normals).sum(axis=1) == 1)
    big = np.full((4, 4, 4), -2, dtype=np.int32)
    big[0, 0, 0] = -1
    big[3, 3, 3] = 2
    big[2, 3, 3] = 1
    big[2, 2, 3] = 2
    small = coarsen(big, 2)
    assert small.shape == (2, 2, 2) and small[0, 0, 0] == -1 and small[1, 1, 1] == 2 and small[0, 1, 0] == -2


def test_same_condition_in_two_sweeps_is_qualified(tmp_path):
    for sweep in ("a", "b"):
        write_trial(tmp_path / sweep / "moe" / "seed-0", generations=2, population=3)
    sweep = load_sweeps([tmp_path / "a", tmp_path / "b"])
    assert sorted(c.name for c in sweep.conditions) == ["a/moe", "b/moe"]
    single = load_sweeps([tmp_path / "a" / "moe" / "seed-0"])  # a run directory alone is a condition of one trial
    assert [c.name for c in single.conditions] == ["seed-0"] and single.trials[0].length == 2


def test_one_condition_in_two_sweeps_with_other_seeds_is_pooled(tmp_path):
    """More seeds of a condition run as a second sweep (repro-16 seeds 0-4, repro-16-seeds 5-14): the same
    condition.yaml and no seed in both, so one condition with every trial, in seed order; a condition whose
    config differs, or whose seed repeats, stays apart under each root's name."""
    import yaml

    config = {"task": "upright", "policy_preset": "reduced-4", "ppo": {"diversity_weight": 0.01}}
    for sweep, seeds in (("first", (0, 1)), ("more", (2, 3, 4))):
        for seed in seeds:
            write_trial(tmp_path / sweep / "moe" / f"seed-{seed}", seed=seed, generations=2, population=3)
            write_trial(tmp_path / sweep / "other" / f"seed-{seed}", seed=seed, generations=2, population=3)
        write_trial(tmp_path / sweep / "twice" / "seed-9", seed=9, generations=2, population=3)
        for name, data in (("moe", config), ("other", {**config, "grid": 16 if sweep == "first" else 32}), ("twice", config)):
            (tmp_path / sweep / name / "condition.yaml").write_text(f"# condition {name} of sweep {sweep}\n" + yaml.safe_dump(data))
    loaded = load_sweeps([tmp_path / "first", tmp_path / "more"])
    by_name = {c.name: c for c in loaded.conditions}
    assert set(by_name) == {"first/other", "first/twice", "more/other", "more/twice", "moe"}
    assert [t.seed for t in by_name["moe"].trials] == [f"seed-{k}" for k in range(5)]
    assert any("twice" in note and "seed repeats" in note for note in loaded.notes)


# ---- loading and the report -----------------------------------------------------------------------------
CONDITIONS = {
    "moe": dict(expert_count=4, fitness_mean=lambda g: 0.30 + 0.05 * g),
    "baseline": dict(expert_count=1, fitness_mean=lambda g: 0.10 + 0.01 * g),
    "moe2-nodiv": dict(expert_count=2, diversity_weight=0.0, routing_concentration=0.3,
                       fitness_mean=lambda g: 0.10 + 0.01 * g),
    "costeering": dict(expert_count=4, demo=dict(name="quadruped-radial-8dof", predesign=True, pretrained_expert="e.pt")),
}


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    return write_sweep(root, {k: dict(v, generations=5, population=6) for k, v in CONDITIONS.items()}, seeds=4)


@pytest.fixture(scope="module")
def report(sweep_dir, tmp_path_factory):
    from eco.analysis.report import write_report

    return write_report([sweep_dir], tmp_path_factory.mktemp("report"), settings=FAST)


def _distinct_colours(png: Path) -> tuple[int, float]:
    from PIL import Image

    image = np.asarray(Image.open(png).convert("RGB"))
    return len(np.unique(image.reshape(-1, 3), axis=0)), float(image.std())


@pytest.mark.slow
def test_sweep_layout_is_read(sweep_dir):
    sweep = load_sweeps([sweep_dir])
    assert [c.name for c in sweep.conditions] == list(CONDITIONS)  # sweep.yaml's order
    assert all(len(c.trials) == 4 for c in sweep.conditions)
    moe = sweep.conditions[0]
    assert moe.expert_count == 4 and moe.task == "flat" and moe.fitness_fields() == {"peak_fitness"}
    assert sweep.conditions[1].expert_count == 1 and sweep.conditions[3].demo_variant == "CoSteering"
    trial = moe.trials[0]
    assert trial.length == 5 and not trial.notes
    gen = trial.generations[0]
    # the synthetic peak fitness is the evaluation fitness + 0.05: the loader prefers peak_fitness
    data = np.load(trial.dir.generation_path(0))
    np.testing.assert_allclose(gen.fitness, np.where(data["valid"], data["fitness"] + 0.05, np.nan))


@pytest.mark.slow
def test_every_figure_is_written_and_not_blank(report):
    names = {f.name for f in report.figures}
    expected = {"fitness", "latent_paths_flat", "latent_spread", "routing_bars", "expert_usage",
                "evo_by_demo_flat_quadruped-radial-8dof", "top_designs_flat", "best_rollout_flat"}
    assert expected <= names, (expected - names, report.skipped)
    assert not report.skipped and not report.notes
    for fig in report.figures:
        for file in fig.files:
            path = report.out / file
            assert path.is_file() and path.stat().st_size > 1000, file
            if file.endswith(".png"):
                colours, spread = _distinct_colours(path)
                assert colours > 50 and spread > 10, (file, colours, spread)
    svgs = [f for fig in report.figures for f in fig.files if f.endswith(".svg")]
    assert len(svgs) == len(names) - 1  # every figure but the GIF
    from PIL import Image

    gif = Image.open(report.out / "best_rollout_flat.gif")
    assert gif.n_frames == 12


@pytest.mark.slow
def test_report_has_the_tables_and_states_methods(report):
    text = report.markdown.read_text()
    assert ("| task | A - B | trials | generation | difference of means | 95% CI (test inversion) | p (permutation) | "
            "p (Holm) |") in text
    pairs = [line for line in text.splitlines() if line.startswith("| Flat Ground |") and " - " in line.split("|")[2]]
    assert len(pairs) == 6  # every pair of the four conditions
    moe_vs_base = next(line for line in pairs if "moe - baseline" in line)
    p = float(moe_vs_base.split("|")[7].split()[0])
    assert p < 0.05  # 4 vs 4 trials, clearly apart: the exact test's smallest p is 2/70
    same = next(line for line in pairs if "baseline - moe2-nodiv" in line)
    assert float(same.split("|")[7].split()[0]) > 0.05  # same fitness distribution
    assert "BCa, 999 resamples, seed 0" in text
    for fig in report.figures:
        for file in fig.files:
            assert f"({file})" in text
        assert "n=" in fig.caption or "trial" in fig.caption
    assert "generations 0-4" in text


@pytest.mark.slow
def test_damaged_and_incomplete_trials_give_notes_not_tracebacks(sweep_dir, tmp_path, capsys):
    from eco.analysis.__main__ import main

    root = tmp_path / "sweep"
    shutil.copytree(sweep_dir, root)
    for name in ("moe2-nodiv", "costeering"):  # fewer trials to draw: this test is about the notes
        shutil.rmtree(root / name)
    moe = root / "moe"
    (moe / "seed-0" / "generations" / "gen_00002.npz").write_bytes(b"PK\x03\x04 truncated")
    lines = (moe / "seed-1" / "history.jsonl").read_text().splitlines()
    lines[1] = lines[1][:40]
    (moe / "seed-1" / "history.jsonl").write_text("\n".join(lines) + "\n")
    (moe / "seed-2" / "rollouts" / "gen_00004.npz").write_bytes(b"not a zip")
    (moe / "seed-3" / "config.yaml").write_text("task: [unclosed")
    # a trial still being written: three generations so far, status running
    running = root / "baseline" / "seed-3"
    for g in (3, 4):
        (running / "generations" / f"gen_{g:05d}.npz").unlink()
    status = json.loads((running / "run.json").read_text())
    (running / "run.json").write_text(json.dumps(dict(status, status="running")))
    (running / "history.jsonl").write_text("".join((running / "history.jsonl").read_text().splitlines(True)[:3]) + '{"gener')
    # a trial with nothing in it yet
    (root / "baseline" / "seed-4" / "generations").mkdir(parents=True)
    (root / "baseline" / "seed-4" / "config.yaml").write_text("task: flat\n")
    # a condition without peak_fitness
    write_trial(root / "nopeak" / "seed-0", peak=False, generations=5, population=6)
    out = tmp_path / "report"
    assert main([str(root), "--out", str(out), "--resamples", "199", "--no-gif"]) == 0
    text = (out / "report.md").read_text()
    notes = text.split("## Notes")[1]
    assert "gen_00002.npz: cannot be read" in notes and "using its history record" in notes
    assert "history.jsonl: line(s) 2 are not JSON" in notes
    assert "seed-3/config.yaml: config cannot be read" in notes
    assert "baseline/seed-3: run in progress (3 of 5 generations so far)" in notes
    assert "seed-4: no readable generation yet" in notes
    assert "latents cannot be read" in notes  # the truncated generation file has no latents either
    assert "common range 0-2" in text
    assert "evaluation fitness (these runs wrote no peak_fitness)" in text
    for name in ("fitness", "latent_paths_flat", "routing_bars", "expert_usage", "top_designs_flat"):
        assert (out / f"{name}.png").is_file(), name
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.slow
def test_figures_that_do_not_apply_are_skipped_with_a_reason(tmp_path):
    from eco.analysis.report import write_report

    for k in range(2):
        write_trial(tmp_path / "sweep" / "baseline" / f"seed-{k}", seed=k, expert_count=1, generations=3, population=4)
    report = write_report([tmp_path / "sweep"], tmp_path / "report", settings=FAST, gif=False)
    text = report.markdown.read_text()
    assert "routing figures: no condition has a mixture" in text
    assert "evo-by-demo figure: no condition's config sets demo.name" in text
    assert "one condition only; no difference to test" in text
    assert (report.out / "fitness.png").is_file()
    empty = write_report([tmp_path / "nothing"], tmp_path / "report2", settings=FAST)
    assert "not a directory" in empty.markdown.read_text()


def test_analysis_imports_no_learning_or_evolution_layer():
    code = ("import json, sys; import eco.analysis, eco.analysis.report, eco.analysis.__main__; "
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    loaded = set(json.loads(out.stdout))
    for name in ("eco.rl", "eco.evo", "eco.policy", "eco.sim", "torch", "warp", "newton", "matplotlib.pyplot"):
        assert not any(m == name or m.startswith(name + ".") for m in loaded), name


def test_cli_help():
    out = subprocess.run([sys.executable, "-m", "eco.analysis", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and "SWEEP_DIR" in out.stdout and "--out" in out.stdout

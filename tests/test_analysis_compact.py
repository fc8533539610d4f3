"""eco.analysis.compact: the compact copy of a sweep gives the same report tables, at a fraction of the size."""

from __future__ import annotations

import gzip
import json
import re
import shutil

import numpy as np
import pytest

from eco.analysis.compact import compact_sweep, main
from eco.analysis.load import load_sweeps
from eco.analysis.stats import BootstrapSettings
from eco.analysis.synthetic import write_sweep

# every test reads the module's sweep and its compact copy (about a minute to write and report on)
pytestmark = pytest.mark.slow

FAST = BootstrapSettings(n_resamples=199, seed=0)
CONDITIONS = {
    "moe": dict(expert_count=4, fitness_mean=lambda g: 0.30 + 0.05 * g),
    "baseline": dict(expert_count=1, fitness_mean=lambda g: 0.10 + 0.01 * g),
    "upright-moe": dict(task="upright", expert_count=4, fitness_mean=lambda g: 0.2 + 0.02 * g),
    "upright-baseline": dict(task="upright", expert_count=1),
    "predesign": dict(expert_count=4, demo=dict(name="quadruped-radial-8dof", predesign=True)),
}


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    full = write_sweep(tmp_path_factory.mktemp("full"), {k: dict(v, generations=7, population=8, latent_dim=64)
                                                         for k, v in CONDITIONS.items()}, seeds=3)
    compact = tmp_path_factory.mktemp("compact")
    assert main([str(full), "--out", str(compact)]) == 0
    return full, compact


def _size(path):
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def test_compact_report_tables_equal_the_full_reports(dirs, tmp_path):
    from eco.analysis.report import write_report

    full, compact = dirs
    a = write_report([full], tmp_path / "full", settings=FAST)
    b = write_report([compact], tmp_path / "compact", settings=FAST)
    tables = [[line for line in r.markdown.read_text().splitlines() if line.startswith("|")] for r in (a, b)]
    assert tables[0] and tables[0] == tables[1]
    # every figure of the full report is drawn from the compact copy too, and the top designs and GIF are the same
    assert sorted(f.name for f in a.figures) == sorted(f.name for f in b.figures)
    for name in [p.name for p in (tmp_path / "full").iterdir() if re.match(r"(top_designs|best_rollout|fitness).*\.(png|gif)$", p.name)]:
        assert (tmp_path / "full" / name).read_bytes() == (tmp_path / "compact" / name).read_bytes(), name


def test_compact_copy_is_small_and_keeps_what_the_loader_reads(dirs):
    full, compact = dirs
    a, b = load_sweeps([full]), load_sweeps([compact])
    assert [c.name for c in a.conditions] == [c.name for c in b.conditions]
    for ta, tb in zip(a.trials, b.trials):
        assert ta.length == tb.length and not tb.notes
        for g in ta.generations:
            ga, gb = ta.generations[g], tb.generations[g]
            np.testing.assert_array_equal(ga.fitness, gb.fitness)
            np.testing.assert_array_equal(ga.valid, gb.valid)
            for key in ("routing", "effective_limb_count", "mass_bias"):
                x, y = getattr(ga, key), getattr(gb, key)
                assert (x is None) == (y is None) and (x is None or np.array_equal(x, y, equal_nan=True))
            np.testing.assert_allclose(ta.latents(g).mean(axis=0), tb.latents(g).mean(axis=0), rtol=1e-5, atol=1e-6)
        assert not (tb.path / "history.jsonl").exists()
        assert gzip.decompress((tb.path / "history.jsonl.gz").read_bytes()) == (ta.path / "history.jsonl").read_bytes()
        assert (tb.path / "config.yaml").is_file() and not (tb.path / "checkpoints").exists()
    assert (compact / "sweep.yaml").is_file()
    # synthetic trials have no checkpoints and 64-d latents; real ones shrink ~90x (the smoke sweep: 40 MB -> 0.43 MB)
    assert _size(compact) < _size(full) / 3
    assert max(_size(t.path) for t in b.trials) < 60_000
    assert len(list(compact.rglob("rollouts/*.npz"))) == len(load_sweeps([full]).tasks())  # one rollout per task


def test_compact_refuses_to_overwrite_the_sweep(dirs):
    full, _ = dirs
    with pytest.raises(ValueError):
        compact_sweep(full, full)


def test_compact_copies_of_two_parts_of_a_sweep_merge_into_one(dirs, tmp_path):
    """A sweep run in two places (each part compacted where it ran) accumulates in one copy that
    reads as the copy of the whole sweep, and the status rows of both parts are kept."""
    full, whole = dirs
    parts = [tmp_path / "part-a", tmp_path / "part-b"]
    conditions = sorted(p.name for p in full.iterdir() if p.is_dir())
    for i, part in enumerate(parts):
        part.mkdir()
        shutil.copy2(full / "sweep.yaml", part / "sweep.yaml")
        mine = conditions[i::2]
        for name in mine:
            shutil.copytree(full / name, part / name)
        rows = [{"condition": c, "seed": s, "state": "finished"} for c in mine for s in range(3)]
        (part / "status.json").write_text(json.dumps({"trials": rows}))
    merged = tmp_path / "merged"
    for part in parts:
        assert main([str(part), "--out", str(merged)]) == 0
    a, b = load_sweeps([whole]), load_sweeps([merged])
    assert [c.name for c in a.conditions] == [c.name for c in b.conditions]
    assert [(t.name, t.seed, t.length) for t in a.trials] == [(t.name, t.seed, t.length) for t in b.trials]
    rows = json.loads((merged / "status.json").read_text())["trials"]
    assert sorted((r["condition"], r["seed"]) for r in rows) == sorted((c, s) for c in conditions for s in range(3))


def test_compact_refuses_an_out_holding_another_sweeps_copy(dirs, tmp_path, capsys):
    full, _ = dirs
    other = tmp_path / "other"
    other.mkdir()
    (other / "sweep.yaml").write_text("description: another sweep\n")
    assert main([str(full), "--out", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another sweep" in err
    assert sorted(p.name for p in other.iterdir()) == ["sweep.yaml"]


def test_every_trial_keeps_its_top_designs_and_a_running_trial_does_not_shift_the_pick(dirs, tmp_path):
    """The top-designs figure can show any trial a later report picks (trials accumulate): every
    trial keeps the grids of its top designs at the figure's generations; with --finished-only the
    pick is made among the finished trials, and the figure draws from the copy without failing."""
    from eco.analysis.figures.common import generation_points
    from eco.analysis.report import write_report

    full, _ = dirs
    sweep = tmp_path / "sweep"
    shutil.copytree(full, sweep)
    running = sweep / "moe" / "seed-2"  # cut short and marked running: it must not decide the pick
    run = json.loads((running / "run.json").read_text())
    run["status"] = "running"
    (running / "run.json").write_text(json.dumps(run))
    for g in range(3, 7):
        (running / "generations" / f"gen_{g:05d}.npz").unlink()
    copy = tmp_path / "copy"
    assert main([str(sweep), "--out", str(copy), "--finished-only"]) == 0
    loaded = load_sweeps([copy])
    assert "seed-2" not in {t.seed for t in loaded.conditions[0].trials if t.name.startswith("moe/")}
    for trial in loaded.trials:
        for g in generation_points(trial.length):
            labels, ranking = trial.labels(g), trial.generations[g].ranking()[:5]
            assert all(labels[i].any() for i in ranking), (trial.name, g)
    report = write_report([copy], tmp_path / "report", settings=FAST, gif=False)
    assert not [s for s in report.skipped if "top designs" in s], report.skipped

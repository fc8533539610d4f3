"""eco.analysis.compact: the compact copy of a sweep gives the same report tables, at a fraction of the size."""

from __future__ import annotations

import re

import numpy as np
import pytest

from eco.analysis.compact import compact_sweep, main
from eco.analysis.load import load_sweeps
from eco.analysis.stats import BootstrapSettings
from eco.analysis.synthetic import write_sweep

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
        assert (tb.path / "history.jsonl").read_bytes() == (ta.path / "history.jsonl").read_bytes()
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

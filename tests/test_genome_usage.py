"""Latent usage (``eco genome usage``): spreads and active-dimension counts against hand-computed values,
and the record each shipped model's sidecar carries."""

from __future__ import annotations

import hashlib
import json
import shutil
import types

import numpy as np
import pytest
import torch

from eco.genome.usage import ACTIVE_THRESHOLD, dimensions_above, latent_usage, spread_summary, usage_of_means


def _with_spreads(stds, n: int = 8) -> np.ndarray:
    """(n, d) means whose column j has population std exactly stds[j]: +-s in a pattern per column
    (columns uncorrelated: Walsh patterns of n = 8 rows), around a mean of 3."""
    walsh = np.array([[1, -1, 1, -1, 1, -1, 1, -1], [1, 1, -1, -1, 1, 1, -1, -1], [1, 1, 1, 1, -1, -1, -1, -1],
                      [1, -1, -1, 1, 1, -1, -1, 1], [1, 1, -1, -1, -1, -1, 1, 1], [1, -1, 1, -1, -1, 1, -1, 1]], float)
    assert n == 8 and len(stds) <= len(walsh)
    return 3.0 + np.stack([s * walsh[j] for j, s in enumerate(stds)], axis=1)


def test_counts_are_of_spreads_strictly_above_each_threshold():
    spreads = np.array([0.005, 0.01, 0.05, 0.1, 0.2, 0.5, 0.6, 2.0])
    # by hand: above 0.01 -> 0.05 0.1 0.2 0.5 0.6 2.0; above 0.1 -> 0.2 0.5 0.6 2.0; above 0.5 -> 0.6 2.0
    assert dimensions_above(spreads) == {"0.01": 6, "0.1": 4, "0.5": 2}
    summary = spread_summary(spreads, top=3)
    assert ACTIVE_THRESHOLD == 0.1 and summary["active"] == 4
    assert summary["top_spreads"] == [2.0, 0.6, 0.5]
    assert summary["median_spread"] == pytest.approx((0.1 + 0.2) / 2)
    assert summary["total_variance"] == pytest.approx(round(float((spreads**2).sum()), 4))


def test_spreads_of_stub_encoder_means_in_genome_and_network_coordinates():
    # genome coordinates u with known spreads 0.8, 0.3, 0.05, 0.004, 0, 0 (by hand: 3 above 0.01,
    # 2 above 0.1, 1 above 0.5); the network's means are u rotated by an orthonormal basis Q (z = u Q^T)
    stds = [0.8, 0.3, 0.05, 0.004, 0.0, 0.0]
    u = _with_spreads(stds)
    q, _ = np.linalg.qr(np.random.default_rng(3).standard_normal((6, 6)))
    raw = u @ q.T
    usage = usage_of_means(raw, q, top=6)
    genome = usage["genome"]
    assert genome["dimensions_above"] == {"0.01": 3, "0.1": 2, "0.5": 1} and genome["active"] == 2
    np.testing.assert_allclose(genome["top_spreads"], stds, atol=1e-4)
    # the rotation keeps the total variance (0.64 + 0.09 + 0.0025 + 0.000016) but spreads it over the network's units
    assert usage["network"]["total_variance"] == pytest.approx(genome["total_variance"]) == pytest.approx(0.7325, abs=1e-4)
    network_stds = raw.std(0)
    assert usage["network"]["dimensions_above"] == {f"{t:g}": int((network_stds > t).sum()) for t in (0.01, 0.1, 0.5)}
    # with the identity basis the two coincide
    same = usage_of_means(u, np.eye(6), top=6)
    assert same["genome"] == same["network"] and same["network"]["dimensions_above"] == {"0.01": 3, "0.1": 2, "0.5": 1}


def test_latent_usage_of_a_stub_vae_encodes_once_and_counts_its_carried_std():
    stds = [1.5, 0.2, 0.02, 0.0]
    u = _with_spreads(stds)
    calls = []

    def encode(designs, raw=False):
        calls.append(raw)
        return u.astype(np.float32), np.zeros_like(u, np.float32)

    vae = types.SimpleNamespace(
        encode=encode, latent_basis=torch.eye(4), latent_std=torch.tensor([0.9, 0.3, 0.05, 1e-6]),
        genome_config=types.SimpleNamespace(train=types.SimpleNamespace(stats_count=2000)))
    usage = latent_usage(vae, np.zeros((8, 2, 2, 2), np.uint8))
    assert calls == [True]  # the network's means, rotated here: one encoding
    assert usage["genome"]["dimensions_above"] == {"0.01": 3, "0.1": 2, "0.5": 1}
    np.testing.assert_allclose(usage["genome"]["top_spreads"], stds, atol=1e-4)
    assert usage["carried"] == {"dimensions_above": {"0.01": 3, "0.1": 2, "0.5": 1}, "active": 2, "measured_on": 2000}


def test_usage_command_writes_the_sidecar_key_and_leaves_the_checkpoint(tmp_path, capsys):
    from eco.genome import shipped_checkpoint
    from eco.genome.usage import main

    source = shipped_checkpoint(16)
    pt = tmp_path / "grid16.pt"
    shutil.copy(source, pt)
    before = json.loads(source.with_suffix(".json").read_text())
    before.pop("latent_usage", None)
    pt.with_suffix(".json").write_text(json.dumps(before))
    digest = hashlib.sha256(pt.read_bytes()).hexdigest()
    assert main([str(pt), "--count", "6", "--threads", "1", "--write-sidecar"]) == 0
    printed = json.loads(capsys.readouterr().out)
    after = json.loads(pt.with_suffix(".json").read_text())
    assert hashlib.sha256(pt.read_bytes()).hexdigest() == digest
    assert list(after) == list(before) + ["latent_usage"] and after["latent_usage"] == printed
    assert {k: after[k] for k in before} == before
    assert printed["designs"] == 6 and printed["valid_only"] is True and printed["command"].startswith("eco genome usage ")
    assert printed["genome"]["active"] == printed["genome"]["dimensions_above"]["0.1"]


def test_usage_command_refuses_a_missing_sidecar_in_one_line(tmp_path, capsys):
    from eco.genome import shipped_checkpoint
    from eco.genome.usage import main

    shutil.copy(shipped_checkpoint(16), tmp_path / "x.pt")
    assert main([str(tmp_path / "x.pt"), "--count", "4", "--write-sidecar"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eco genome usage: error: ") and "x.json does not exist" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("grid", [16, 32, 64])
def test_every_shipped_sidecar_reports_its_latent_usage(grid):
    from eco.genome import load_vae, shipped_checkpoint

    path = shipped_checkpoint(grid)
    usage = json.loads(path.with_suffix(".json").read_text())["latent_usage"]
    vae = load_vae(path)
    d = vae.config.latent_size
    assert usage["active_threshold"] == ACTIVE_THRESHOLD and usage["designs"] >= 200
    assert usage["design_seed"] == vae.genome_config.train.heldout_seed and usage["valid_only"] == vae.genome_config.train.valid_only
    assert f"eco/assets/vae/grid{grid}.pt" in usage["command"] and f"--count {usage['designs']}" in usage["command"]
    for coordinates in ("genome", "network"):
        record = usage[coordinates]
        counts = record["dimensions_above"]
        assert record["active"] == counts["0.1"] and d >= counts["0.01"] >= counts["0.1"] >= counts["0.5"] >= 0
        top = record["top_spreads"]
        assert top == sorted(top, reverse=True) and sum(s > 0.5 for s in top) == min(counts["0.5"], len(top))
    # the carried counts are the checkpoint's own latent_std (measured at export), re-counted here
    assert usage["carried"]["dimensions_above"] == dimensions_above(vae.latent_std.double().numpy())
    assert usage["carried"]["measured_on"] == vae.genome_config.train.stats_count

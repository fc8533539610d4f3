"""VAE checkpoints as ``eco.statefile`` (format ``eco.genome.vae/2``): a version-1 file (a digest, then
a torch pickle) is refused in one line naming the conversion command, and ``python -m
eco.run.upgrade FILE --trust`` converts it to the same payload, bit for bit: identical weights,
identical encodings and decodings, a loadable optimizer state, the old digest kept for the runs
that recorded it."""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from eco import statefile
from eco.genome import VAE, CheckpointError, VAEConfig, load_vae, shipped_checkpoint
from eco.genome.checkpoint import FORMAT, MAGIC_V1, identities, read_checkpoint, save_checkpoint, training_payload
from eco.genome.config import GenomeConfig
from eco.morph import generate_body_plans
from eco.run.upgrade import main as upgrade_main

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]


def _version_1_file(path: Path, payload: dict) -> bytes:
    """Write ``payload`` as eco.genome.checkpoint wrote it before eco.statefile (MAGIC_V1, the
    payload's SHA-256, a torch.save pickle); returns the file's bytes."""
    buffer = io.BytesIO()
    torch.save({"format": "eco.genome.vae/1", **payload}, buffer)
    data = buffer.getvalue()
    raw = MAGIC_V1 + hashlib.sha256(data).digest() + data
    path.write_bytes(raw)
    return raw


def _trained_vae() -> tuple[VAE, GenomeConfig, torch.optim.Optimizer]:
    torch.manual_seed(0)
    vae = VAE(VAEConfig(grid=8, latent_size=8, width=4, levels=1, groups=2))
    vae.latent_mean.copy_(torch.linspace(-1, 1, 8))
    optimizer = torch.optim.AdamW(vae.parameters(), lr=1e-3)
    labels = torch.as_tensor(generate_body_plans(2, 8, seed=0)).long()
    loss = vae(labels)[0].float().pow(2).mean()
    loss.backward()
    optimizer.step()  # the optimizer has state (exp_avg, step) to round-trip
    return vae, GenomeConfig(model=vae.config), optimizer


def _same(a, b, where="payload"):
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (where, list(a), list(b))
        for key in a:
            _same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


def test_a_version_1_vae_file_is_refused_in_one_line_naming_the_conversion_command(tmp_path):
    vae, config, _ = _trained_vae()
    old = tmp_path / "old.pt"
    raw = _version_1_file(old, training_payload(vae, config, step=3, metrics={}))
    for read in (load_vae, read_checkpoint):
        with pytest.raises(CheckpointError) as refused:
            read(old)
        message = str(refused.value)
        assert len(message.splitlines()) == 1, message
        assert f"eco upgrade {old} --trust" in message and "version-1" in message
    assert old.read_bytes() == raw  # nothing changed


def test_a_version_1_pickle_is_never_unpickled_when_opened(tmp_path):
    """A crafted version-1 file (valid digest, a pickle that runs code) is refused before any unpickling."""
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    import pickle

    data = pickle.dumps({"format": "eco.genome.vae/1", "x": Evil()})
    bad = tmp_path / "bad.pt"
    bad.write_bytes(MAGIC_V1 + hashlib.sha256(data).digest() + data)
    with pytest.raises(CheckpointError, match="eco upgrade"):
        load_vae(bad)
    assert not marker.exists()


def test_the_conversion_keeps_every_weight_and_decodes_identically(tmp_path, capsys):
    vae, config, optimizer = _trained_vae()
    payload = training_payload(vae, config, step=7, metrics={"occupied_iou": 0.5}, optimizer=optimizer)
    path = tmp_path / "checkpoint.pt"
    raw = _version_1_file(path, payload)
    old_digest = hashlib.sha256(raw[len(MAGIC_V1) + 32 :]).hexdigest()
    assert raw[len(MAGIC_V1) : len(MAGIC_V1) + 32].hex() == old_digest
    assert upgrade_main([str(path)]) == 2 and path.read_bytes() == raw  # not without --trust
    capsys.readouterr()
    assert upgrade_main([str(path), "--trust"]) == 0
    out = capsys.readouterr().out
    assert "eco.genome.vae/1 -> eco.genome.vae/2" in out and f"{path}.v1" in out
    assert Path(f"{path}.v1").read_bytes() == raw  # the old file is kept as it was
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt", "checkpoint.pt.v1"]
    assert statefile.read(path, FORMAT)["step"] == 7  # an eco.statefile: no pickle
    converted = read_checkpoint(path)
    assert converted.pop("upgraded_from") == {"format": "eco.genome.vae/1", "sha256": old_digest}
    _same(payload, converted)
    loaded = load_vae(path)
    assert loaded.digests == {loaded.digest, old_digest}  # a run that recorded the old file's digest resumes
    reference = VAE(vae.config)
    reference.load_state_dict(payload["state_dict"])
    reference.eval()
    for name, tensor in reference.state_dict().items():
        assert torch.equal(loaded.state_dict()[name], tensor), name
    labels = generate_body_plans(3, 8, seed=1)
    for got, want in zip(loaded.encode(labels), reference.encode(labels)):
        np.testing.assert_array_equal(got, want)
    z = np.random.default_rng(0).standard_normal((4, 8)).astype(np.float32)
    np.testing.assert_array_equal(loaded.decode(z), reference.decode(z))
    fresh = torch.optim.AdamW(VAE(vae.config).parameters(), lr=1e-3)
    fresh.load_state_dict(converted["optimizer"])  # a training checkpoint still resumes
    # a second conversion has nothing to do, and says so in one line
    capsys.readouterr()
    assert upgrade_main([str(path), "--trust"]) == 2
    assert "already a VAE checkpoint of format eco.genome.vae/2" in capsys.readouterr().err


def test_a_damaged_version_1_file_is_not_converted(tmp_path, capsys):
    vae, config, _ = _trained_vae()
    path = tmp_path / "old.pt"
    raw = bytearray(_version_1_file(path, training_payload(vae, config, step=0, metrics={})))
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    capsys.readouterr()
    assert upgrade_main([str(path), "--trust"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "corrupted or truncated" in err[0]
    assert path.read_bytes() == bytes(raw) and sorted(p.name for p in tmp_path.iterdir()) == ["old.pt"]


def test_a_converted_init_file_still_matches_the_training_run_that_recorded_its_old_digest(tmp_path):
    from eco.genome.train import _check_resumable, _start_of

    vae, config, _ = _trained_vae()
    path = tmp_path / "init.pt"
    raw = _version_1_file(path, training_payload(vae, config, step=0, metrics={}, half=True))
    recorded = {"how": "init", "name": "init.pt", "sha256": raw[len(MAGIC_V1) : len(MAGIC_V1) + 32].hex()}
    assert upgrade_main([str(path), "--trust"]) == 0
    start = _start_of(path, "init")
    assert start["sha256"] != recorded["sha256"] and start["aliases"] == [recorded["sha256"]]
    run_payload = training_payload(vae, config, step=1, metrics={}) | {"start": recorded}
    _check_resumable(tmp_path / "checkpoint.pt", run_payload, config.train, start)  # accepted
    other = tmp_path / "other.pt"
    save_checkpoint(other, training_payload(vae, config, step=5, metrics={}, half=True))
    from eco.config import ConfigError

    with pytest.raises(ConfigError, match="other weights"):
        _check_resumable(tmp_path / "checkpoint.pt", run_payload, config.train, _start_of(other, "init"))


@pytest.mark.parametrize("grid", [16, 32, 64])
def test_the_shipped_models_are_statefiles_converted_from_the_recorded_digest(grid):
    path = shipped_checkpoint(grid)
    raw = path.read_bytes()
    assert raw.startswith(statefile.MAGIC)
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["bytes"] == len(raw) and sidecar["format"] == FORMAT
    payload = read_checkpoint(path)
    assert payload["upgraded_from"]["sha256"] == sidecar["upgraded"]["sha256_before"]
    assert identities(payload, raw[8:40].hex()) == load_vae(path).digests
    assert "latent_usage" in sidecar  # kept by the conversion

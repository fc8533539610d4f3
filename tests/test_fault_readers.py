"""Bit flips and truncations of the files a user opens, into the readers that open them: a run's
files into the viewer (``RunView``), ``eco.analysis`` (``load_trial``) and ``eco export``; expert
files and VAE checkpoints (``eco.statefile``s) into their loaders and ``eco run``; a VAE's sidecar
into ``eco genome usage --write-sidecar``.

Each case damages one file of a copy of a small synthetic run directory (``write_demo_run``: two
generations, their rollouts, a history whose lines carry digests, run.json) and reads the run
with one reader. Handled: what the reader shows equals what it shows of the undamaged run, or a
note (the exporter: a one-line error, exit 2, nothing written) names the damaged file; never a
traceback; no file is changed by reading. A bit flip inside an npz's compressed data is caught by
the zip's CRC-32; one in a zip header field is caught by the zip reader or changes nothing read;
one in a history line or run.json that leaves valid JSON is caught by the digest they carry.
The cases are recorded under tests/faults.py's rows (``make fault-report``).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from eco.viewer.demo_run import write_demo_run
from faults import bit_flips, cuts, damages, files, zip_field_bits

G0, R0, HISTORY, STATUS = "generations/gen_00000.npz", "rollouts/gen_00000.npz", "history.jsonl", "run.json"


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("readers") / "run"
    write_demo_run(path, grid=16, generations=2, population=4, experts=2, latent_dim=8)
    return path


def _first_digit_after(text: str, key: str) -> int:
    at = text.index(key) + len(key)
    return next(i for i in range(at, len(text)) if text[i].isdigit())


def file_damages(pristine: Path, name: str) -> list[tuple[str, bytes]]:
    """The bit flips and truncations tried on ``name`` (a path inside the run)."""
    raw = (pristine / name).read_bytes()
    if name.endswith(".npz"):
        bits = sorted(set(bit_flips(raw, 12, seed=7, extra=(0, 8 * len(raw) - 1)) + zip_field_bits(raw, seed=7)))
        return damages(raw, bits, cuts(raw, seed=7))
    text = raw.decode()
    special = (8 * text.index('"digest"') + 8 * 3 + 2, 8 * _first_digit_after(text, '"grid": ' if name == STATUS else
                                                                                '"best_fitness": '))
    if name == HISTORY:
        special += (8 * text.index("\n"), 8 * _first_digit_after(text, '"generation": '))
    return damages(raw, bit_flips(raw, 16 if name == HISTORY else 12, seed=7, extra=special), cuts(raw, seed=7, count=2))


def same(a, b) -> bool:
    """Deep equality of what a reader returned: dicts, lists, numpy arrays (NaN equal to NaN), floats."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                and bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def viewer_sees(run: Path) -> tuple[dict, list[str]]:
    """What the viewer shows of ``run`` (status, history, grid, voxel size, every generation's arrays and
    rollout) and its notes."""
    from eco.viewer.rundata import RunView

    view = RunView(run)
    seen = {"status": view.status, "history": view.history, "grid": view.grid, "voxel_size": view.voxel_size,
            "generations": {}, "rollouts": {}}
    for g in view.generations:
        gen = view.generation(g)
        seen["generations"][g] = None if gen is None else gen.arrays
        seen["rollouts"][g] = view.rollout(g)
    return seen, view.notes()


def analysis_sees(run: Path) -> tuple[dict, list[str]]:
    """What ``eco.analysis`` reads of ``run`` (history, status, every generation's data, latents, label
    grids, rollouts) and its notes."""
    import dataclasses

    from eco.analysis.load import load_trial

    trial = load_trial(run, "condition", "seed-0")
    seen = {"history": trial.history, "status": trial.status, "task": trial.task, "grid": trial.grid,
            "generations": {g: dataclasses.asdict(d) for g, d in trial.generations.items()},
            "latents": {g: trial.latents(g) for g in range(2)}, "labels": {g: trial.labels(g) for g in range(2)},
            "rollouts": {g: trial.rollout(g) for g in range(2)}}
    return seen, trial.notes


def names(notes: list[str], name: str) -> bool:
    """Whether a note names the file ``name`` (the viewer says ``generation 0: gen_00000.npz``)."""
    g = name.startswith("generations/")
    return any(name in n or (g and n.startswith(f"generation 0: {Path(name).name} ")) for n in notes)


@pytest.mark.parametrize("reader", ["viewer", "analysis"])
@pytest.mark.parametrize("name", [G0, R0, HISTORY, STATUS])
def test_a_damaged_run_file_is_named_or_read_as_it_was(pristine, tmp_path, faults, reader, name):
    sees = viewer_sees if reader == "viewer" else analysis_sees
    expected, _ = sees(pristine)
    run = tmp_path / "run"
    shutil.copytree(pristine, run)
    before = files(run)
    for label, damaged in file_damages(pristine, name):
        with faults.case(f"flip-run-files-{reader}", f"{name} {label}"):
            (run / name).write_bytes(damaged)
            seen, notes = sees(run)
            assert same(seen, expected) or names(notes, name), (seen.keys(), notes)
            assert files(run) == dict(before, **{name: damaged})  # reading changes nothing
    (run / name).write_bytes(before[name])


@pytest.mark.parametrize("name", [G0, R0, STATUS])
def test_a_damaged_run_file_exports_the_same_design_or_is_one_line(pristine, tmp_path, capsys, faults, name):
    from eco.viewer.export_cli import main as export_main

    def export(run: Path, out: Path) -> tuple[int, str]:
        capsys.readouterr()
        code = export_main([str(run), "--generation", "0", "--out", str(out), "--animate"])
        return code, capsys.readouterr().err

    reference = tmp_path / "reference.usda"
    assert export(pristine, reference)[0] == 0
    run = tmp_path / "run"
    shutil.copytree(pristine, run)
    before = files(run)
    for label, damaged in file_damages(pristine, name):
        with faults.case("flip-run-files-export", f"{name} {label}"):
            (run / name).write_bytes(damaged)
            out = tmp_path / "design.usda"
            out.unlink(missing_ok=True)
            code, err = export(run, out)
            assert "Traceback" not in err
            if code == 0:
                assert out.read_bytes() == reference.read_bytes()
            else:
                lines = err.strip().splitlines()
                assert code == 2 and len(lines) == 1 and lines[0].startswith("eco export: error: "), err
                assert names(lines, name) or Path(name).name in lines[0], lines[0]
                assert not out.exists()
            assert files(run) == dict(before, **{name: damaged})
    (run / name).write_bytes(before[name])


# ---- expert files and VAE checkpoints (eco.statefile) and their sidecars --------------------------------
def test_a_damaged_expert_file_is_refused_in_one_line_naming_it(tmp_path, capsys, faults):
    import torch

    from eco.policy import GraphTransformerExpert, MixturePolicy, PolicyConfig
    from test_config_fuzz import SMOKE, refused

    torch.manual_seed(3)
    path = tmp_path / "expert.pt"
    GraphTransformerExpert(PolicyConfig.tiny(expert_count=1, latent_dim=4).expert).save(path)
    good = path.read_bytes()
    cases = damages(good, bit_flips(good, 24, seed=8, extra=(0, 8 * 7, 8 * len(good) - 1)), cuts(good, seed=8))
    for i, (label, damaged) in enumerate(cases):
        with faults.case("flip-expert", label):
            path.write_bytes(damaged)
            loads = [lambda: GraphTransformerExpert.load(path),
                     lambda: MixturePolicy(PolicyConfig.tiny(expert_count=2, latent_dim=4)).load_expert(0, path)]
            for load in loads:
                with pytest.raises(ValueError) as err:
                    load()
                assert "\n" not in str(err.value) and str(path) in str(err.value), str(err.value)
            if i % 8 == 0:  # and where a run takes it (demo.pretrained_expert): exit 2, that line, nothing written
                line = refused(tmp_path, capsys, ["--config", str(SMOKE), f"demo.pretrained_expert={path}"])
                assert str(path) in line, line
            assert path.read_bytes() == damaged


def _tiny_vae_file(path: Path) -> None:
    import torch

    from eco.genome import VAE, VAEConfig
    from eco.genome.checkpoint import save_checkpoint, training_payload
    from eco.genome.config import GenomeConfig

    torch.manual_seed(0)
    vae = VAE(VAEConfig(grid=8, latent_size=8, width=4, levels=1, groups=2))
    save_checkpoint(path, training_payload(vae, GenomeConfig(model=vae.config), 0, {}))


def test_a_damaged_vae_checkpoint_is_refused_in_one_line_naming_it(tmp_path, capsys, faults):
    from eco.genome import CheckpointError, load_vae
    from test_config_fuzz import SMOKE, refused

    path = tmp_path / "vae.pt"
    _tiny_vae_file(path)
    good = path.read_bytes()
    digest_bit = 8 * (8 + 5)  # a bit of the stored SHA-256 (after the 8-byte magic)
    cases = damages(good, bit_flips(good, 24, seed=9, extra=(0, digest_bit, 8 * len(good) - 1)), cuts(good, seed=9))
    for i, (label, damaged) in enumerate(cases):
        with faults.case("flip-vae", label):
            path.write_bytes(damaged)
            with pytest.raises(CheckpointError) as err:
                load_vae(path)
            assert "\n" not in str(err.value) and str(path) in str(err.value), str(err.value)
            if i % 8 == 0:  # and where a run takes it: exit 2, that line, no run folder
                line = refused(tmp_path, capsys, ["--config", str(SMOKE), f"vae_checkpoint={path}"])
                assert str(path) in line, line
            assert path.read_bytes() == damaged


def test_a_damaged_vae_sidecar_is_written_whole_or_refused_in_one_line(tmp_path, capsys, faults):
    import json

    from eco.genome import load_vae
    from eco.genome.usage import main as usage_main

    checkpoint = tmp_path / "vae.pt"
    _tiny_vae_file(checkpoint)
    sidecar = checkpoint.with_suffix(".json")
    good = (json.dumps({"checkpoint": str(checkpoint), "note": "tiny", "metrics": {"occupied_iou": 0.5}}, indent=1)
            + "\n").encode()
    cases = damages(good, bit_flips(good, 12, seed=10), cuts(good, seed=10, count=1)) + [("a JSON list", b"[1, 2]\n")]
    for label, damaged in cases:
        with faults.case("flip-vae-sidecar", label):
            sidecar.write_bytes(damaged)
            capsys.readouterr()
            code = usage_main([str(checkpoint), "--count", "2", "--write-sidecar"])
            err = capsys.readouterr().err.strip()
            assert "Traceback" not in err
            if code == 0:  # still a JSON object (a flip inside a value or key): written whole, with the record
                before = json.loads(damaged)
                after = json.loads(sidecar.read_text())
                assert isinstance(after, dict) and after["latent_usage"]["designs"] == 2
                assert {k: v for k, v in after.items() if k != "latent_usage"} == before
            else:
                assert code == 2 and len(err.splitlines()) == 1 and str(sidecar) in err, err
                assert err.startswith("eco genome usage: error: --write-sidecar: ")
                assert sidecar.read_bytes() == damaged
            assert load_vae(checkpoint).config.grid == 8  # the checkpoint is not touched
            assert sorted(p.name for p in tmp_path.iterdir() if p.name != "work") == ["vae.json", "vae.pt"]

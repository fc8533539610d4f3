"""``eco.bench generation``: one tiny generation on CPU, its record checked against hand counts;
``PhaseClock`` against a fake clock."""

import json
from pathlib import Path

import numpy as np
import pytest

from eco.run import clock as clock_module
from eco.run.clock import PhaseClock

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "configs" / "smoke.yaml"
#: 2 samples + 1 elite, 3 control steps, 1 learning epoch, 16^3 synthetic designs
TINY = ["episode_seconds=0.3", "evo.population_size=2", "evo.elite_count=1", "voxel_samples=32"]


def test_phase_clock_accumulates_nested_sections_and_syncs_at_every_boundary(monkeypatch):
    ticks = iter(range(100))
    monkeypatch.setattr(clock_module.time, "perf_counter", lambda: float(next(ticks)))
    cpu_ticks = iter(range(0, 200, 2))
    monkeypatch.setattr(clock_module.time, "process_time", lambda: float(next(cpu_ticks)))
    syncs = []
    clock = PhaseClock(sync=lambda: syncs.append(1))
    with clock("outer"):  # reads 0 ... 5
        with clock("inner"):  # reads 1, 2
            pass
        with clock("inner"):  # reads 3, 4
            pass
    assert clock.as_dict() == {"outer": 5.0, "inner": 2.0}
    assert dict(clock.cpu_seconds) == {"outer": 10.0, "inner": 4.0}
    assert len(syncs) == 6  # two per section


def test_synthetic_designs_refuse_more_designs_than_prepared():
    from eco.bench.generation import SyntheticDesigns

    designs = SyntheticDesigns(np.zeros((2, 16, 16, 16), np.uint8), np.zeros(4), np.ones(4))
    assert designs.decode(np.zeros((2, 4))).shape == (2, 16, 16, 16)
    with pytest.raises(ValueError, match="only 2 synthetic"):
        designs.decode(np.zeros((3, 4)))


@pytest.fixture(scope="module")
def tiny_record():
    import io
    from contextlib import redirect_stdout

    from eco.bench.generation import main

    out = io.StringIO()
    with redirect_stdout(out):
        code = main(["--config", str(SMOKE), "--device", "cpu", "--synthetic-designs", *TINY])
    assert code == 0, out.getvalue()
    lines = out.getvalue().strip().splitlines()
    return json.loads(lines[-1])


def test_tiny_generation_record_matches_hand_counts(tiny_record):
    from eco.bench.generation import synthetic_labels
    from eco.config import parse_overrides
    from eco.morph.compiler import compile_robot
    from eco.run.config import load_run_config

    r = tiny_record
    config = load_run_config(SMOKE, parse_overrides(TINY))
    assert r["designs"] == 3 and r["compiled"] == 3  # synthetic designs all compile
    assert r["control_steps"] == 3 and r["learning_epochs"] == 1 and r["latent_dim"] == 512  # the shipped 16^3 VAE's
    labels = synthetic_labels(3, 16, config.voxel_size, seed=config.seed)
    nodes = sum(compile_robot(l, voxel_size=config.voxel_size).voxel_coords.shape[0] for l in labels)
    assert r["nodes"] == nodes
    assert r["substeps_per_period"] == config.sim.substeps_per_period()
    # learning rollout + evaluation rollout, 3 control periods each
    assert r["node_substeps"] == nodes * config.sim.substeps_per_period() * 3 * 2


def test_tiny_generation_phases_nest(tiny_record):
    p = tiny_record["phases"]
    for name in ("decode", "compile", "build", "learn_rollout_physics", "learn_rollout_controller", "learn_update",
                 "evaluate_physics", "evaluate_controller"):
        assert p[name] >= 0.0
    slack = 1e-3  # the record rounds to 0.1 ms
    assert p["decode_compile"] + slack >= p["decode"] + p["compile"]
    assert p["learn_rollout"] + slack >= p["learn_rollout_physics"] + p["learn_rollout_controller"]
    assert p["learn"] + slack >= p["learn_rollout"] + p["learn_update"]
    assert p["evaluate"] + slack >= p["evaluate_physics"] + p["evaluate_controller"]
    top = sum(p.get(k, 0.0) for k in ("decode_compile", "build", "learn", "evaluate", "record"))
    assert tiny_record["wall_s"] + slack >= top
    assert tiny_record["designs_per_s"] == pytest.approx(3 / tiny_record["wall_s"])
    # the rate is computed from unrounded times; each of the two rounded terms is off by at most 0.05 ms
    physics = p["learn_rollout_physics"] + p["evaluate_physics"]
    rounding = 2 * 0.5e-4
    rate = tiny_record["node_substeps_per_s"]
    assert tiny_record["node_substeps"] / (physics + rounding) <= rate <= tiny_record["node_substeps"] / (physics - rounding)
    assert tiny_record["peak_memory_kind"] == "rss" and tiny_record["peak_memory_mb"] > 0


def test_bad_arguments_are_refused_with_a_message(capsys):
    from eco.bench.generation import main

    assert main(["--config", str(SMOKE), "--warmup", "-1"]) == 2
    assert "--warmup must be >= 0" in capsys.readouterr().err
    assert main(["--config", str(SMOKE), "--latent-dim", "8"]) == 2
    assert "only for --synthetic-designs" in capsys.readouterr().err

"""eco.rundata: the typed history records both ways, old lines, unknown keys, damage, and the generation files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from eco.files import to_json_line, with_digest
from eco.rundata import (
    GenerationRecord,
    HistoryLineError,
    IterationRecord,
    LineRecord,
    generation_arrays,
    parse_history_line,
    read_generation_arrays,
    record_from_arrays,
    stored_record,
    write_generation_arrays,
)


def _loop_values() -> dict:
    """A record as the loop builds it: numpy arrays, NaN for invalid designs."""
    fitness = np.array([0.25, np.nan, 1.5])
    return dict(generation=2, fitness=fitness, told_fitness=fitness, peak_fitness=fitness + 0.125,
                rollout_fitness=np.stack([fitness, fitness], axis=1), rollout_distance=np.stack([fitness, fitness], axis=1),
                rollout_low_fraction=np.array([[0.25, 0.5], [np.nan, np.nan], [0.0, 0.125]]), valid=np.array([True, False, True]),
                reason=["", "too_few_joints", ""], is_elite=[False, False, True],
                routing=np.array([[0.5, 0.5], [1.0, 0.0], [0.25, 0.75]], np.float32), best_fitness=1.5,
                mean_fitness=0.875, mean_peak_fitness=1.0, best_index=2, valid_fraction=2 / 3, degenerate=False,
                diverged=0, sigma=np.float64(0.3), effective_limb_count=2.0, mass_bias=None, mass_bias_m=None,
                mass_bias_fraction=None, gate_entropy=0.6, expert_usage=[0.5, 0.5],
                ppo=[{"policy_loss": 0.1, "kl": float("nan")}], seconds={"evaluate": 1.0, "total": 2.0})


def test_a_record_writes_the_bytes_the_plain_dict_gave():
    """``to_json_line`` of the typed record is byte for byte what ``with_digest`` of the dict gave before."""
    values = _loop_values()
    record = GenerationRecord.new(**values)
    assert record.to_json_line() == to_json_line(with_digest(values))
    assert record.fitness == (0.25, None, 1.5) and record.valid == (True, False, True)
    assert record.absent == {"rebuilt"} and "rebuilt" not in record.to_dict()
    np.testing.assert_array_equal(record.array("fitness"), [0.25, np.nan, 1.5])
    assert record.array("routing", np.float32).shape == (3, 2)
    assert record.ppo[0]["kl"] is None  # NaN is null in JSON


def test_a_line_reads_back_to_the_same_record_and_line():
    line = GenerationRecord.new(**_loop_values()).to_json_line()
    again = GenerationRecord.from_json_line(line)
    assert again == GenerationRecord.from_json_line(line.encode())
    assert again.to_json_line() == line
    assert again.best_fitness == 1.5 and again.get("sigma") == 0.3 and again.get("nothing", 7) == 7


def test_an_old_line_without_newer_fields_loads_and_writes_back_unchanged():
    """A line from an eco before peak fitness, the metres metrics and digests: it loads, the missing
    fields read None and are not written back; unknown keys are kept."""
    old = json.dumps({"generation": 0, "fitness": [0.5, None], "valid": [True, False], "best_fitness": 0.5,
                      "sigma": 0.5, "ppo": [], "seconds": {}, "future_field": {"a": 1}}, sort_keys=True)
    record = GenerationRecord.from_json_line(old)
    assert record.mean_peak_fitness is None and record.rollout_fitness == ()
    assert {"mean_peak_fitness", "rollout_fitness", "mass_bias_m", "degenerate"} <= record.absent
    assert record.extra == {"future_field": {"a": 1}} and record.get("future_field") == {"a": 1}
    assert record.to_dict() == json.loads(old)
    dropped = dataclasses.replace(record, absent=record.absent | {"sigma"})
    assert "sigma" not in dropped.to_dict()


@pytest.mark.parametrize("line, kind", [
    ("{{ not json", "json"), ("[1, 2]", "type"), ('{"generation": -1}', "generation"),
    ('{"generation": true}', "generation"), ('{"generation": 1, "best_fitness": "x"}', "fields"),
])
def test_a_damaged_line_is_refused_in_one_line(line, kind):
    with pytest.raises(HistoryLineError) as err:
        GenerationRecord.from_json_line(line)
    assert err.value.kind == kind and "\n" not in str(err.value)


def test_a_line_that_does_not_match_its_digest_is_refused():
    line = GenerationRecord.new(**_loop_values()).to_json_line()
    flipped = line.replace('"best_fitness": 1.5', '"best_fitness": 1.6')
    with pytest.raises(HistoryLineError, match="digest"):
        parse_history_line(flipped)


def test_a_pretraining_iteration_record_round_trips():
    values = dict(iteration=3, generation=2, best_fitness=1.25, train={"episode_return": 0.5}, ppo={"kl": 0.01},
                  validation=None, best_validation_return=1.25, best_iteration=2, cpu_seconds=3.0, wall_seconds=4.0,
                  seconds={"total": 1.0})
    record = IterationRecord.new(**values)
    assert record.to_json_line() == to_json_line(with_digest(values))
    assert IterationRecord.from_json_line(record.to_json_line()) == record
    progress = LineRecord.from_json_line(record.to_json_line())  # what eco.sweep reads of either kind
    assert (progress.generation, progress.best_fitness) == (2, 1.25) and progress.extra["iteration"] == 3


def test_generation_arrays_round_trip_and_keep_the_record(tmp_path):
    record = GenerationRecord.new(**_loop_values())
    path = tmp_path / "generations" / "gen_00002.npz"
    write_generation_arrays(path, fitness=np.array([0.25, np.nan, 1.5]), valid=np.array([True, False, True]),
                            labels=np.zeros((3, 2, 2, 2), np.uint8), record=np.asarray(record.to_json_line()))
    arrays = read_generation_arrays(path)
    assert list(arrays) == ["fitness", "valid", "labels", "record"]
    assert list(read_generation_arrays(path, skip=("labels",), require=("labels",))) == ["fitness", "valid", "record"]
    with pytest.raises(ValueError, match="it has no 'latents' array"):
        read_generation_arrays(path, require=("latents",))
    assert stored_record(arrays, 2) == record.to_dict() and stored_record(arrays, 3) is None
    rebuilt = GenerationRecord.new(**record_from_arrays(2, arrays))
    assert rebuilt.rebuilt.startswith("from generations/gen_00002.npz") and rebuilt.best_fitness == 1.5


def test_a_damaged_generation_file_raises_what_numpy_raises(tmp_path):
    path = tmp_path / "gen_00000.npz"
    path.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(Exception):  # noqa: B017 (zip or value errors: each reader notes them its way)
        read_generation_arrays(path)


def test_generation_arrays_are_in_the_file_order_and_dtypes():
    record = GenerationRecord.new(**_loop_values())
    n = 3
    arrays = generation_arrays(
        latents=np.zeros((n, 4)), labels=np.zeros((n, 2, 2, 2), np.uint8), fitness=np.zeros(n), told_fitness=np.zeros(n),
        rollout_fitness=np.zeros((n, 2), np.float32), peak_fitness=np.zeros(n, np.float32), valid=np.ones(n, bool),
        reason=["", "diverged", ""], is_elite=np.zeros(n, bool), routing=np.full((n, 2), 0.5), effective_limb_count=np.ones(n),
        mass_bias=np.ones(n), joint_count=np.ones(n, np.int64), record=record, mass_bias_fraction=np.ones(n))
    assert list(arrays) == ["latents", "labels", "fitness", "told_fitness", "rollout_fitness", "peak_fitness", "valid",
                            "reason", "is_elite", "routing", "effective_limb_count", "mass_bias", "mass_bias_fraction",
                            "joint_count", "record"]
    assert (arrays["latents"].dtype, arrays["routing"].dtype, arrays["peak_fitness"].dtype) == (np.float32, np.float32, np.float64)
    assert arrays["reason"].dtype == np.dtype("U32") and str(arrays["record"]) == record.to_json_line()


def test_a_line_before_the_fitness_parts_loads_without_them():
    """A history line written before d_T and f were recorded apart (rollout_distance, rollout_low_fraction,
    2026-12-25) loads: the fields read () and are ``absent``, so the record writes back the line it read;
    a new record holds them as (n, E + 1) lists, null where missing."""
    values = _loop_values()
    old = {k: v for k, v in values.items() if k not in ("rollout_distance", "rollout_low_fraction")}
    line = GenerationRecord.new(**old).to_json_line()
    record = GenerationRecord.from_json_line(line)
    assert record.rollout_distance == () and record.rollout_low_fraction == ()
    assert {"rollout_distance", "rollout_low_fraction"} <= record.absent and record.to_json_line() == line
    assert record.get("rollout_low_fraction") is None
    new = GenerationRecord.from_json_line(GenerationRecord.new(**values).to_json_line())
    assert new.to_dict()["rollout_low_fraction"] == [[0.25, 0.5], [None, None], [0.0, 0.125]]
    np.testing.assert_array_equal(new.array("rollout_distance"), values["rollout_distance"])
    arrays = generation_arrays(
        latents=np.zeros((3, 4)), labels=np.zeros((3, 2, 2, 2), np.uint8), fitness=values["fitness"],
        told_fitness=values["fitness"], rollout_fitness=values["rollout_fitness"], peak_fitness=values["peak_fitness"],
        valid=values["valid"], reason=values["reason"], is_elite=np.zeros(3, bool), routing=values["routing"],
        effective_limb_count=np.ones(3), mass_bias=np.ones(3), joint_count=np.ones(3, np.int64), record=new,
        rollout_distance=values["rollout_distance"], rollout_low_fraction=values["rollout_low_fraction"].astype(np.float32))
    assert list(arrays)[-4:] == ["rollout_distance", "rollout_low_fraction", "joint_count", "record"]
    assert arrays["rollout_low_fraction"].dtype == np.float64
    rebuilt = GenerationRecord.new(**record_from_arrays(2, arrays))
    np.testing.assert_array_equal(rebuilt.array("rollout_low_fraction"), values["rollout_low_fraction"])

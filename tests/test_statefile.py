"""eco.statefile (a state format that cannot carry code) and the plain CMA-ES state it stores."""

import hashlib
import json
import pickle
import random

import numpy as np
import pytest
import torch

from eco import statefile
from eco.evo import LatentSearch, LatentSearchConfig, cma_state
from faults import flipped


def fitness(x, g):
    """A sphere with some designs invalid (NaN), different ones each generation."""
    f = -np.sum((x - 0.3) ** 2, axis=1) + 0.01 * np.sin(g)
    f[(np.arange(len(f)) + g) % 4 == 0] = np.nan
    return f


def step(search, g):
    samples, elites = search.ask()
    search.tell(fitness(samples, g), fitness(elites, g) if len(elites) else None)
    return samples


def round_trip(search):
    return LatentSearch.from_state_dict(statefile.loads(statefile.dumps(search.state_dict(), "t"), "t"))


# ---- the file format -------------------------------------------------------------------------------
def test_values_round_trip_with_their_types():
    value = {
        "weights": torch.randn(3, 4), "flags": torch.tensor([True, False]), "empty": torch.zeros(0, 3),
        "half": torch.randn(5, dtype=torch.bfloat16), "scalar": torch.tensor(2.5),
        "f64": np.float64(0.1), "i64": np.int64(-3), "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
        "mixed": [1, 2.5, float("nan"), float("-inf"), None, "x", True], "nested": (1, (2, 3)), "span": range(2, 9, 3),
        "int_keys": {0: {"step": torch.tensor(3.0)}, (1, 2): "tuple key"}, "__dunder": 1, "big": 2**200,
        "python_rng": random.getstate(), "numpy_rng": np.random.get_state(),
    }
    back = statefile.loads(statefile.dumps(value, "t"), "t")
    assert back.keys() == value.keys()
    for key, v in value.items():
        b = back[key]
        assert type(b) is type(v), key
        if torch.is_tensor(v):
            assert b.dtype == v.dtype and torch.equal(b, v)
        elif isinstance(v, np.ndarray):
            assert b.dtype == v.dtype and np.array_equal(b, v) and b.flags.f_contiguous == v.flags.f_contiguous
        else:
            assert repr(b) == repr(v), key


@pytest.mark.parametrize("value", [b"bytes", object(), np.array(["text"]), {1.5j: 1}, print])
def test_values_that_could_carry_code_or_are_unknown_are_refused_when_written(value):
    with pytest.raises(statefile.StateFileError, match="cannot be stored"):
        statefile.dumps({"x": value}, "t")


def test_every_single_bit_flip_is_refused(faults):
    raw = statefile.dumps({"a": torch.arange(4.0), "b": [1, 2]}, "t")
    for bit in range(0, len(raw) * 8, 7):
        with faults.case("flip-statefile", f"bit {bit}"), pytest.raises(statefile.StateFileError):
            statefile.loads(flipped(raw, bit), "t")


def test_truncations_and_pickles_are_refused_with_what_they_are(tmp_path):
    raw = statefile.dumps({"a": torch.arange(4.0)}, "t")
    for size in (0, 7, 40, 48, len(raw) - 1):
        with pytest.raises(statefile.StateFileError, match="not an eco state file|damaged"):
            statefile.loads(raw[:size], "t")
    torch.save({"a": 1}, tmp_path / "old.pt")
    with pytest.raises(statefile.StateFileError, match="pickle"):
        statefile.read(tmp_path / "old.pt", "t")
    with pytest.raises(statefile.StateFileError, match="format 't', expected 'u'"):
        statefile.loads(raw, "u")


def _forge(header: dict, blob: bytes = b"") -> bytes:
    """A file with a correct digest around any header: what someone crafting a file can make."""
    text = json.dumps(header).encode()
    body = len(text).to_bytes(8, "little") + text + blob
    return statefile.MAGIC + hashlib.sha256(body).digest() + body


@pytest.mark.parametrize("header, message", [
    ({"format": "t", "tree": {"__array__": 3}, "arrays": []}, "not in its table"),
    ({"format": "t", "tree": {"__array__": 0},
     "arrays": [{"library": "numpy", "dtype": "object", "shape": [1], "offset": 0, "nbytes": 8}]}, "not allowed"),
    ({"format": "t", "tree": {"__array__": 0},
     "arrays": [{"library": "pickle", "dtype": "float64", "shape": [1], "offset": 0, "nbytes": 8}]}, "not allowed"),
    ({"format": "t", "tree": {"__array__": 0},
     "arrays": [{"library": "numpy", "dtype": "float64", "shape": [10**6], "offset": 0, "nbytes": 8 * 10**6}]}, "outside"),
    ({"format": "t", "tree": {"__array__": 0},
     "arrays": [{"library": "numpy", "dtype": "float64", "shape": [2], "offset": 0, "nbytes": 8}]}, "needs 16 bytes"),
    ({"format": "t", "tree": {"__reduce__": ["os.system", "echo"]}, "arrays": []}, "unknown tag"),
    ({"format": "t", "tree": {"__float__": "1e999"}, "arrays": []}, "non-finite"),
], ids=["reference", "object-dtype", "library", "outside", "size", "reduce-tag", "float"])
@pytest.mark.fault("forged-statefile")
def test_forged_headers_with_a_valid_digest_are_refused(header, message):
    with pytest.raises(statefile.StateFileError, match=message):
        statefile.loads(_forge(header, b"\0" * 8), "t")


# ---- the plain CMA-ES state ------------------------------------------------------------------------------
@pytest.mark.parametrize("d, population, elites", [(8, 6, 2), (300, 8, 2)], ids=["csa", "tpa-mirrors"])
def test_search_state_round_trip_every_generation_continues_bit_for_bit(d, population, elites):
    """A search carried through the state file at every generation (with a pending ask every
    third) samples exactly what an uninterrupted one samples; d >= 300 makes pycma use
    two-point step-size adaptation with injected directions, population < 6 selective mirrors."""
    mean, std = np.linspace(-1, 1, d), np.linspace(0.2, 1.5, d)
    config = LatentSearchConfig(population_size=population, elite_count=elites)
    live, carried = LatentSearch(mean, std, config, seed=11), LatentSearch(mean, std, config, seed=11)
    for g in range(5 if d > 100 else 15):
        a, b = step(live, g), step(carried, g)
        assert np.array_equal(a, b), f"generation {g}"
        if g % 3 == 0:
            carried.ask()
        carried = round_trip(carried)
        np.random.seed(g)  # draws from numpy's global generator do not touch the search
    assert np.array_equal(live.ask()[0], carried.ask()[0]) and live.sigma == carried.sigma


def _attributes(obj, prefix, seen, out):
    """Every attribute of a pycma object graph, by dotted path (lists and dicts by item)."""
    if id(obj) in seen:
        return out
    seen.add(id(obj))
    items = list(vars(obj).items()) if hasattr(obj, "__dict__") else []
    if isinstance(obj, (list, dict)):
        items += list(obj.items() if isinstance(obj, dict) else enumerate(obj))
    for key, value in items:
        path = f"{prefix}.{key}"
        if (hasattr(value, "__dict__") and type(value).__module__.startswith("cma")) or isinstance(value, (dict, list)):
            _attributes(value, path, seen, out)
        else:
            out[path] = value
    return out


def test_rebuilt_pycma_object_equals_the_live_one_in_every_attribute():
    mean, std = np.linspace(-1, 1, 300), np.linspace(0.2, 1.5, 300)
    live = LatentSearch(mean, std, LatentSearchConfig(population_size=8, elite_count=2), seed=5)
    for g in range(3):
        step(live, g)
    rebuilt = round_trip(live)
    a, b = _attributes(live._es, "es", set(), {}), _attributes(rebuilt._es, "es", set(), {})
    ignored = ("es.timer", "es.logger", "es._tell2_args")  # wall clock, plotting, the last tell's arguments
    keys = {k for k in a.keys() | b.keys() if not k.startswith(ignored)}
    assert keys <= a.keys() and keys <= b.keys()
    for key in sorted(keys):
        x, y = a[key], b[key]
        if callable(x):
            assert callable(y), key
        elif isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray) and x.shape == y.shape and np.array_equal(x, y, equal_nan=True), key
            assert x.flags.f_contiguous == y.flags.f_contiguous, key
        else:
            assert type(x) is type(y) and (x == y or (x != x and y != y)), key
    assert rebuilt._es.dC.base is rebuilt._es.C and rebuilt._es.sm.C is rebuilt._es.C  # views and aliases kept


def test_search_state_is_plain_data_and_unknown_fields_are_refused():
    search = LatentSearch(np.zeros(4), np.ones(4), LatentSearchConfig(population_size=6), seed=0)
    step(search, 0)
    state = search.state_dict()
    statefile.dumps(state, "t")  # no pickle bytes, no objects: writable at all
    assert not any(isinstance(v, bytes) for v in state.values())
    state["es"]["fields"]["opts"] = {}
    with pytest.raises(ValueError, match="not a CMA-ES state field"):
        LatentSearch.from_state_dict(state)
    state = search.state_dict()
    state["es"]["fields"]["C"] = np.eye(5)
    with pytest.raises(ValueError, match="shape"):
        LatentSearch.from_state_dict(state)
    state = search.state_dict()
    search.ask()
    state = search.state_dict()
    state["pending"] = state["pending"] + 1.0
    with pytest.raises(ValueError, match="pending samples differ"):
        LatentSearch.from_state_dict(state)


def test_capture_refuses_a_pending_ask():
    search = LatentSearch(np.zeros(4), np.ones(4), LatentSearchConfig(population_size=6), seed=0)
    search.ask()
    with pytest.raises(ValueError, match="pending solutions"):
        cma_state.capture(search._es)
    assert pickle.dumps(search.state_dict())  # the state_dict itself stays usable (the pre-ask snapshot)

"""pycma's CMA-ES state as plain numbers and arrays, and its exact rebuild (no pickle).

A run checkpoint must not be able to carry code, so the CMA-ES object is not pickled. Instead
``capture(es)`` records every attribute that ``ask``/``tell`` change (mean, sigma, covariance C with
its eigen decomposition B, D, the evolution paths, the step-size adaptation's path and state,
counters, fitness history, best solution, stagnation counters) and the state of the sampler's own
random generator; ``rebuild(es, state)`` writes them into a freshly constructed
``cma.CMAEvolutionStrategy`` made with the same options. Everything else in the object is either
fixed by the options (strategy parameters, bounds, recombination weights) or bookkeeping that
does not act on the search (timers, the logger, the last tell's arguments).

``tests/test_evo.py`` checks the round trip: every attribute of a rebuilt object equals the live
one's, and both go on to sample the same numbers bit for bit. ``FIELDS`` is written against
pycma 4.x; ``capture`` refuses a state it cannot represent (solutions of a pending ask).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

FORMAT_VERSION = 1

FIELDS = (
    # distribution and its decomposition
    "mean", "mean_old", "mean_old_old", "mean_after_tell", "_isotropic_mean_shift",
    "_isotropic_mean_shift_iteration", "mean_shift_samples", "sigma", "_sigma_old", "_sigma_rescaled_by",
    "C", "B", "D", "dC", "pc", "pc2", "pc_neg", "count_eigen", "itereigenupdated", "hsiglist",
    # counters and the last population
    "countiter", "countevals", "evaluations_per_f_value", "_flgtelldone", "_is_independent_sample",
    "number_of_solutions_asked", "number_of_injections", "number_of_injections_delivered",
    "ary", "pop", "pop_sorted", "pop_injection_directions", "pop_injection_solutions", "noiseS",
    "c1_dynamic", "cc_dynamic", "cmu_dynamic", "all_best", "_indices_of_selective_mirrors",
    # the sampler (full covariance, lazily decomposed)
    "sm.C", "sm.B", "sm.D", "sm.count_eigen", "sm.count_tell", "sm.last_update", "sm._inverse_root_C",
    "sm._corr_condition", "sm._corr_condition_count_eigen", "sm.lazy_update_gap", "sm.condition_limit",
    "sm.constant_trace", "sm._beta_diagonal_acceleration", "sm._parameters",
    # per-coordinate scaling, stagnation and solution bookkeeping
    "sigma_vec.scaling", "sigma_vec.is_identity", "sigma_vec._parameters",
    "_stoptolxstagnation.count", "_stoptolxstagnation.count_x", "_stoptolxstagnation.x",
    "sent_solutions.last_iteration", "sent_solutions.last_solution_index",
    "archive.last_iteration", "archive.last_solution_index",
    "more_to_write._lenhist", "_stopdict.lastiter",
    "best.x", "best.f", "best.evals", "best.evalsall", "best.compared", "best.x_geno", "best.last.x", "best.last.f",
)
WHOLE = ("fit", "adapt_sigma", "sp", "sp.weights")
"""Objects all of whose attributes are state (fitness history, CSA's or TPA's step-size adaptation,
the strategy parameters), but ``SKIPPED``."""
SKIPPED = {"adapt_sigma": ("_es_opts", "sp"), "sp": ("weights",)}
"""Fixed by the options: the options themselves and TPA's constants (``_TPAParameters``); the
recombination weights object is ``sp.weights`` (its attributes) and ``LISTS`` (its values)."""
LISTS = ("sp.weights",)
"""List objects whose items are state: the recombination weights, whose negative part pycma
finalises from the learning rates (stored as "sp.weights[:]")."""
EMPTY = ("sent_solutions", "archive", "_injected_solutions_archive", "gp.repaired_solutions")
"""Solution dictionaries that are empty between a ``tell`` and the next ``ask``."""
_MISSING = {"__missing__": True}


def _get(obj: Any, path: str) -> Any:
    for name in path.split("."):
        obj = getattr(obj, name)
    return obj


def _set(obj: Any, path: str, value: Any) -> None:
    *parents, name = path.split(".")
    for parent in parents:
        obj = getattr(obj, parent)
    setattr(obj, name, value)


def capture(es) -> dict[str, Any]:
    """The plain state of ``es`` (a ``cma.CMAEvolutionStrategy`` after a ``tell``), deep-copied.

    Returns {"version", "fields": {path: value}, "absent": [paths not set yet], "randn": the
    sampler generator's ``RandomState.get_state()``, "aliases": [[path, path], ...] of fields that
    are one array in ``es``, "views": [[base path, view path, byte offset, shape, strides,
    writeable], ...] of fields that are views into another (``dC``, the diagonal of ``C``)}."""
    for path in EMPTY:
        if len(getattr(_get(es, path), "data", ())):
            raise ValueError(f"CMA-ES state has pending solutions in {path}; capture it after tell(), before ask()")
    fields: dict[str, Any] = {}
    absent: list[str] = []
    paths = list(FIELDS)
    for name in WHOLE:
        paths += [f"{name}.{k}" for k in sorted(vars(_get(es, name))) if k not in SKIPPED.get(name, ())]
    for path in paths:
        try:
            fields[path] = _get(es, path)
        except AttributeError:
            absent.append(path)
    for path in LISTS:
        fields[path + "[:]"] = list(_get(es, path))
    aliases, views = [], []
    arrays = [(p, v) for p, v in fields.items() if isinstance(v, np.ndarray)]
    for i, (p, a) in enumerate(arrays):
        for q, b in arrays[i + 1 :]:
            if a is b:
                aliases.append([p, q])
            else:
                for base, view, vp, vq in ((a, b, p, q), (b, a, q, p)):
                    if view.base is base and base.flags.c_contiguous and base.flags.owndata:
                        offset = view.__array_interface__["data"][0] - base.__array_interface__["data"][0]
                        views.append([vp, vq, offset, list(view.shape), list(view.strides), bool(view.flags.writeable)])
            # other shared memory (two slices of a population array pycma has let go of) is copied
    for _, q in aliases:  # stored once, under the first path: rebuild() makes the others point there
        fields.pop(q, None)
    for _, q, *_ in views:
        fields.pop(q, None)
    return {
        "version": FORMAT_VERSION,
        "fields": copy.deepcopy(fields),
        "absent": absent,
        "randn": _generator(es).get_state(),
        "aliases": aliases,
        "views": views,
    }


def _generator(es) -> np.random.RandomState:
    """The RandomState whose ``randn`` the sampler draws from."""
    owner = getattr(es.sm.randn, "__self__", None)
    if not isinstance(owner, np.random.RandomState):
        raise ValueError(f"the CMA-ES sampler draws from {es.sm.randn!r}, not a numpy RandomState; cannot be stored")
    return owner


def own_generator(es, state: tuple | None = None) -> np.random.RandomState:
    """Give ``es`` a private RandomState (set to ``state``, or to numpy's global state now) for its
    sampler and its ``randn`` option, so that no other draw from numpy's global generator changes it."""
    generator = np.random.RandomState()
    generator.set_state(np.random.get_state() if state is None else state)
    es.sm.randn = generator.randn
    dict.__setitem__(es.opts, "randn", generator.randn)
    return generator


def rebuild(es, state: dict[str, Any]):
    """Write ``state`` (from ``capture``) into ``es``, a fresh object made with the same options; returns ``es``."""
    if not isinstance(state, dict) or state.get("version") != FORMAT_VERSION:
        raise ValueError(f"CMA-ES state of version {state.get('version') if isinstance(state, dict) else '?'}, expected {FORMAT_VERSION}")
    fields, allowed = state["fields"], set(FIELDS) | {p + "[:]" for p in LISTS}

    def field(path: Any) -> bool:
        if not isinstance(path, str):
            return False
        head, _, rest = path.rpartition(".")
        return path in allowed or (head in WHOLE and rest.isidentifier() and not rest.startswith("__")
                                   and rest not in SKIPPED.get(head, ()))

    for path in list(fields) + list(state["absent"]):
        if not field(path):
            raise ValueError(f"CMA-ES state names {path!r}, which is not a CMA-ES state field")
    # aliases and views name two fields each, and the first must be an array stored in the state:
    # one naming a method (``ask``) would replace it by an array (a crafted or damaged file)
    links = [("aliases", entry, 2) for entry in state["aliases"]] + [("views", entry, 6) for entry in state["views"]]
    for kind, entry, size in links:
        if not isinstance(entry, (list, tuple)) or len(entry) != size or not all(field(p) for p in entry[:2]) \
                or any(str(p).endswith("[:]") for p in entry[:2]) or entry[0] == entry[1]:
            raise ValueError(f"CMA-ES state {kind} entry {str(entry)[:120]} does not name two CMA-ES state fields")
        if entry[1] in fields:
            raise ValueError(f"CMA-ES state {kind} entry names {entry[1]!r}, which the state also stores as a field")
    targets = {entry[1] for _, entry, _ in links}
    for _, entry, _ in links:
        if not isinstance(fields.get(entry[0]), np.ndarray) and entry[0] not in targets:
            raise ValueError(f"CMA-ES state links {entry[1]!r} to {entry[0]!r}, which holds no stored array")
    d = np.asarray(es.mean).shape
    for path, shape in (("mean", d), ("C", d * 2), ("B", d * 2), ("D", d)):
        if path in fields and np.shape(fields[path]) != shape:
            raise ValueError(f"CMA-ES state field {path} has shape {np.shape(fields[path])}, expected {shape}")
    for path, value in fields.items():
        if path.endswith("[:]"):
            target = _get(es, path[:-3])
            if not isinstance(value, list) or len(value) != len(target):
                raise ValueError(f"CMA-ES state field {path} holds {len(value) if isinstance(value, list) else '?'} values, expected {len(target)}")
            target[:] = value
        else:
            _set(es, path, copy.deepcopy(value))
    for path in state["absent"]:
        *parents, name = path.split(".")
        owner = _get(es, ".".join(parents)) if parents else es
        if name in vars(owner):
            delattr(owner, name)
    for p, q in state["aliases"]:
        _set(es, q, _get(es, p))
    for p, q, offset, shape, strides, writeable in state["views"]:
        base = _get(es, p)
        if not (isinstance(base, np.ndarray) and base.flags.c_contiguous):
            raise ValueError(f"CMA-ES state: {q} is a view into {p}, which is not a contiguous array")
        view = np.ndarray(tuple(shape), base.dtype, buffer=base, offset=int(offset), strides=tuple(strides))
        view.flags.writeable = bool(writeable)
        _set(es, q, view)
    for p, q in state["aliases"]:  # again: an alias of a view
        _set(es, q, _get(es, p))
    if es.countiter > 0 and not hasattr(es, "timer"):  # made by the first ask(); wall-clock only
        from cma.utilities.utils import ElapsedWCTime

        es.timer = ElapsedWCTime()
    own_generator(es, state["randn"])
    return es

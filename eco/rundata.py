"""The one reader and writer of a run's records: history lines and generation array files.

A generation's history line (``history.jsonl``, one per completed generation) is a
``GenerationRecord`` (a pretraining's iteration an ``IterationRecord``, a VAE training's logged
step a ``TrainingStepRecord``; all ``LineRecord``): ``to_json_line`` writes it (compact JSON,
sorted keys, NaN and inf as null, its digest under ``digest``: ``eco.files.with_digest``),
``from_json_line`` and ``from_dict`` read it back. A line written by an older eco that lacks newer fields still loads
(the fields read None and ``absent`` names them, so the record writes back without them); keys
this eco does not know are kept in ``extra`` and written back as they were.

A generation's arrays (``generations/gen_G.npz``) are written by ``write_generation_arrays``
(``np.savez_compressed``, atomically) and read by ``read_generation_arrays`` (``allow_pickle=False``:
a damaged file raises whatever numpy raises, and each reader turns that into its note).

``parse_history_line`` is the common first step of every history reader (JSON object, digest,
generation number); each reader keeps its own policy for what it does with a damaged line (a
resume moves it aside, the viewer and analysis note and skip it). numpy and eco.files only: the
viewer imports this module.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from eco.files import DIGEST_KEY, atomic_savez, strip_digest, to_json_line, with_digest

__all__ = ["GenerationRecord", "IterationRecord", "TrainingStepRecord", "LineRecord", "HistoryLineError", "NUMBER_FIELDS",
           "LIST_FIELDS", "parse_history_line", "history_line", "well_typed", "is_number", "record_from_arrays",
           "write_generation_arrays", "generation_arrays", "read_generation_arrays", "stored_record", "generation_name"]

#: History fields that must be a number or null, and fields that must be a list, where present: a
#: record with another value there is damaged (``well_typed``).
NUMBER_FIELDS = ("best_fitness", "mean_fitness", "mean_peak_fitness", "valid_fraction", "sigma",
                 "effective_limb_count", "mass_bias", "mass_bias_m", "mass_bias_fraction")
LIST_FIELDS = ("fitness", "told_fitness", "peak_fitness", "valid", "reason", "routing", "is_elite")


class HistoryLineError(ValueError):
    """A history line that is not a usable record; ``str`` says why in one line ("is not valid
    JSON", ...: it reads after "history.jsonl line N"); ``kind`` is "json", "type", "digest",
    "generation" or "fields" (a reader may treat a cut-off last line, kind "json", apart)."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def generation_name(generation: int) -> str:
    """The file name of a generation's arrays (and of its rollout): ``gen_GGGGG.npz``."""
    return f"gen_{generation:05d}.npz"


def is_number(value: Any) -> bool:
    """An int or float that is not a bool."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def well_typed(record: Mapping[str, Any]) -> bool:
    """Whether a history record's ``NUMBER_FIELDS`` are numbers or null and its ``LIST_FIELDS`` lists."""
    return (all(record.get(k) is None or is_number(record[k]) for k in NUMBER_FIELDS)
            and all(k not in record or isinstance(record[k], list) for k in LIST_FIELDS))


def history_line(record: Mapping[str, Any]) -> str:
    """The history line of a plain record: ``to_json_line`` with its digest (``eco.files.with_digest``).
    What the loop appends to history.jsonl and keeps as the record's copy (``generations/gen_G.npz``,
    a pretraining's ``records/``)."""
    return to_json_line(with_digest(dict(record)))


def parse_history_line(line: str | bytes) -> dict[str, Any]:
    """A history line as a plain dict without its digest: a JSON object whose digest, where it has
    one, matches and whose ``generation`` is a non-negative integer. ``HistoryLineError`` (one line)
    otherwise; ``UnicodeDecodeError`` propagates for bytes that are not UTF-8 (the viewer notes it)."""
    if isinstance(line, bytes):
        line = line.decode("utf-8")
    try:
        record = json.loads(line)
    except (json.JSONDecodeError, RecursionError):
        raise HistoryLineError("json", "is not valid JSON") from None
    if not isinstance(record, dict):
        raise HistoryLineError("type", f"is a JSON {type(record).__name__}, not a record")
    if strip_digest(record) is False:
        raise HistoryLineError("digest", "does not match its digest (damaged)")
    generation = record.get("generation")
    if isinstance(generation, bool) or not isinstance(generation, int) or generation < 0:
        raise HistoryLineError("generation", f"has generation {generation!r}, not a generation number")
    return record


def _field(doc: str, default: Any = None) -> Any:
    return dataclasses.field(default=default, metadata={"doc": doc})


def _tuple_field(doc: str) -> Any:
    return dataclasses.field(default=(), metadata={"doc": doc})


def _dict_field(doc: str) -> Any:
    return dataclasses.field(default_factory=dict, metadata={"doc": doc})


@dataclasses.dataclass(frozen=True, kw_only=True)
class LineRecord:
    """What a typed history record shares: the plain JSON form of its line both ways. Values are
    plain JSON values (numbers, strings, bools, None for NaN or missing), top-level lists as
    tuples (nested ones stay lists); ``extra`` holds the keys the class does not know and
    ``absent`` the known fields the line did not hold, so that ``to_dict`` gives back exactly
    what was read."""

    generation: int = _field("generation number from 0 (a pretraining's iteration - 1): what ``eco.sweep`` counts", 0)
    best_fitness: float | None = _field("best fitness of the generation (a pretraining's best validation return so "
                                        "far): what ``eco.sweep`` shows; None when there is none")
    extra: Mapping[str, Any] = _dict_field("keys the record's class does not know, as read")
    absent: frozenset = _field("known fields the line did not hold", frozenset())

    @classmethod
    def _names(cls) -> set[str]:
        return {f.name for f in dataclasses.fields(cls)} - {"extra", "absent"}

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]):
        """The record of a plain dict (a parsed line, or the writer's values: numpy arrays and NaN
        become lists and None exactly as ``to_json_line`` writes them; a ``digest`` key is dropped).
        ``HistoryLineError`` when its ``generation`` is not a generation number or a field has the
        wrong type (``well_typed``)."""
        plain = json.loads(to_json_line({k: v for k, v in record.items() if k != DIGEST_KEY}))
        generation = plain.get("generation")
        if isinstance(generation, bool) or not isinstance(generation, int) or generation < 0:
            raise HistoryLineError("generation", f"has generation {generation!r}, not a generation number")
        if not well_typed(plain):
            raise HistoryLineError("fields", "has a number field that holds no number, or a list field no list")
        names = cls._names()
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in plain.items() if k in names}
        extra = {k: v for k, v in plain.items() if k not in names}
        return cls(**values, extra=extra, absent=frozenset(names - set(plain)))

    @classmethod
    def new(cls, **values: Any):
        """A record as a writer makes it (``from_dict(values)``: numpy values allowed); the fields
        not given are ``absent`` (not written)."""
        return cls.from_dict(values)

    @classmethod
    def from_json_line(cls, line: str | bytes):
        """The record of one history line (``parse_history_line``, then ``from_dict``)."""
        return cls.from_dict(parse_history_line(line))

    def to_dict(self) -> dict[str, Any]:
        """The record as the plain dict its line holds (no digest; lists, not tuples)."""
        out = {name: _plain(getattr(self, name)) for name in self._names() - self.absent}
        out.update(self.extra)
        return out

    def to_json_line(self) -> str:
        """The history line (``history_line``): sorted keys, compact, with its digest."""
        return history_line(self.to_dict())

    def get(self, key: str, default: Any = None) -> Any:
        """``to_dict().get(key, default)`` without building the dict (for readers moving from dicts)."""
        if key in self.extra:
            return self.extra[key]
        if key in self.absent or key not in self._names():
            return default
        return _plain(getattr(self, key))


@dataclasses.dataclass(frozen=True, kw_only=True)
class GenerationRecord(LineRecord):
    """One generation's history line (``python -m eco.run``), typed. n = designs (samples + elites),
    E = PPO learning epochs, K = experts. Fitness is in the task's unit (``eco.tasks``: [m] for
    locomotion); a missing number (an invalid design, no valid design) is None. ``best_fitness``:
    max of ``fitness`` over the valid designs. A record written
    directly (not read) holds every field; one read from an older line lists what it lacked in
    ``absent`` (those fields read None or ())."""

    fitness: tuple = _tuple_field("(n,) task fitness of the evaluation rollout; None where invalid")
    told_fitness: tuple = _tuple_field("(n,) what CMA-ES was told (peak or evaluation; Eq. 9 under evo by demo)")
    peak_fitness: tuple = _tuple_field("(n,) max over the design's finite rollout fitnesses; None where invalid")
    rollout_fitness: tuple = _tuple_field("(n, E + 1) fitness of every rollout, evaluation last; None where frozen")
    rollout_distance: tuple = _tuple_field("(n, E + 1) d_T of every rollout, the COM's final horizontal distance from "
                                           "its start [m], evaluation last; None where frozen (absent before 2026-12-25)")
    rollout_low_fraction: tuple = _tuple_field("(n, E + 1) f of every rollout, the episode's mean fraction of voxels "
                                               "below the low height [-]; None where frozen (absent before 2026-12-25)")
    valid: tuple = _tuple_field("(n,) bool: compiled and did not diverge")
    reason: tuple = _tuple_field("(n,) \"\" when valid, else the compiler's rule or \"diverged\"")
    is_elite: tuple = _tuple_field("(n,) bool: an elite re-evaluated (they follow the samples)")
    routing: tuple = _tuple_field("(n, K) gate weights w(z) after learning")
    mean_fitness: float | None = _field("mean of ``fitness`` over valid designs; None when none is valid")
    mean_peak_fitness: float | None = _field("mean of ``peak_fitness`` over valid designs; None when none is valid")
    best_index: int | None = _field("index of the best valid design, -1 when none")
    valid_fraction: float | None = _field("valid designs / n [-]")
    degenerate: bool | None = _field("valid_fraction < min_valid_fraction")
    diverged: int | None = _field("designs that diverged in the evaluation rollout")
    sigma: float | None = _field("CMA-ES step size after tell [latent units]; None in a rebuilt record")
    effective_limb_count: float | None = _field("population mean of N_eff over compiled designs")
    mass_bias: float | None = _field("population mean mass-bias magnitude [voxels]")
    mass_bias_m: float | None = _field("population mean mass-bias magnitude [m]")
    mass_bias_fraction: float | None = _field("population mean mass bias / largest bounding-box edge [-]")
    gate_entropy: float | None = _field("entropy of the population's mean routing [nats]")
    expert_usage: tuple = _tuple_field("(K,) mean routing weight per expert")
    ppo: tuple = _tuple_field("(E,) PPO statistics of each learning epoch (dicts of numbers)")
    seconds: Mapping[str, float] = _dict_field("wall time per phase [s], ``total`` included")
    rebuilt: str | None = _field("how a record rebuilt from a generation's arrays was made (only such records)")

    def array(self, name: str, dtype: Any = np.float64) -> np.ndarray:
        """A per-design field as an array (None as NaN for floats), e.g. ``array("fitness")`` shape (n,),
        ``array("routing")`` shape (n, K)."""
        value = getattr(self, name)
        if np.dtype(dtype).kind == "f":
            return np.array([[np.nan if x is None else x for x in v] if isinstance(v, (list, tuple))
                             else (np.nan if v is None else v) for v in value], dtype=dtype)
        return np.asarray(value, dtype=dtype)


@dataclasses.dataclass(frozen=True, kw_only=True)
class IterationRecord(LineRecord):
    """One pretraining iteration's history line (``python -m eco.run.pretrain``), typed; also the
    copy in ``records/iteration_N.json``. Returns are sums of the demo reward over an episode [-];
    ``generation`` is iteration - 1 and ``best_fitness`` the best validation return so far."""

    iteration: int = _field("iteration, from 1", 1)
    train: Mapping[str, Any] | None = _field("training rollout summary: return, terms, components, com_forward [m], upright_fraction")
    ppo: Mapping[str, Any] = _dict_field("PPO diagnostics of the update")
    validation: Mapping[str, Any] | None = _field("validation rollout summary (``kept``: it replaced expert.pt); None when not due")
    best_validation_return: float | None = _field("best validation return so far")
    best_iteration: int | None = _field("the iteration that gave it")
    cpu_seconds: float | None = _field("CPU time spent so far [s]")
    wall_seconds: float | None = _field("wall time spent so far [s]")
    seconds: Mapping[str, float] = _dict_field("wall time per phase of this iteration [s], ``total`` included")



@dataclasses.dataclass(frozen=True, kw_only=True)
class TrainingStepRecord(LineRecord):
    """One logged step of a VAE training's history line (``eco genome train``), typed: a record at
    every ``log_every``-th step, every held-out evaluation and the last step. The loss terms are
    those of the step's batch (``eco.genome.loss.vae_loss``) [nats/voxel; kl nats per latent
    dimension]; the throughput is over the steps since the previous record. ``generation`` is
    step - 1; ``best_fitness`` is absent."""

    step: int = _field("training steps taken, this one included (from 1)", 1)
    lr: float | None = _field("learning rate of the step")
    beta: float | None = _field("KL weight of the step")
    loss: float | None = _field("ce + weighted_ce * wce + beta * kl of the step's batch")
    ce: float | None = _field("per-voxel cross-entropy of the step's batch")
    wce: float | None = _field("the same, weighted by the batch's inverse class frequencies")
    kl: float | None = _field("KL divergence to the prior per latent dimension")
    designs_per_s: float | None = _field("designs presented per second since the previous record [1/s]")
    fresh_designs_per_s: float | None = _field("freshly generated designs per second (designs_per_s / train.reuse) [1/s]")
    data_wait_fraction: float | None = _field("share of the wall time the loop waited for the data stream [-]")
    evaluation: Mapping[str, Any] | None = _field("the held-out evaluation after the step (``eco.genome.metrics.evaluate_vae``); "
                                                  "None when not due")

def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _mean(values: np.ndarray) -> float | None:
    values = np.asarray(values, np.float64)
    return float(np.mean(values[np.isfinite(values)])) if np.any(np.isfinite(values)) else None


def record_from_arrays(generation: int, arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """What a history record says that a generation's arrays tell (a rebuilt record's partial
    form: no PPO statistics, sigma or wall times; ``rebuilt`` says so). ValueError/KeyError when the
    arrays lack fitness and validity."""
    fitness = np.asarray(arrays["fitness"], np.float64)
    valid = np.asarray(arrays["valid"], bool)
    if fitness.ndim != 1 or valid.shape != fitness.shape:
        raise ValueError(f"fitness {fitness.shape} and valid {valid.shape} are not one vector per design")
    finite = fitness[np.isfinite(fitness)]
    peak = np.asarray(arrays.get("peak_fitness", fitness), np.float64)
    reason = [str(r) for r in arrays["reason"]] if "reason" in arrays else [""] * len(fitness)
    record: dict[str, Any] = {
        "generation": generation,
        "rebuilt": "from generations/" + generation_name(generation) + " (no ppo, sigma or seconds)",
        "fitness": fitness,
        "told_fitness": arrays.get("told_fitness", fitness),
        "peak_fitness": peak,
        "valid": valid,
        "reason": reason,
        "best_fitness": float(finite.max()) if finite.size else None,
        "mean_fitness": float(finite.mean()) if finite.size else None,
        "mean_peak_fitness": _mean(peak[valid]),
        "best_index": int(np.nanargmax(fitness)) if finite.size else -1,
        "valid_fraction": float(np.mean(valid)) if valid.size else 0.0,
        "diverged": int(sum(r == "diverged" for r in reason)),
        "sigma": None,
        "ppo": [],
        "seconds": {},
    }
    for key in ("rollout_fitness", "rollout_distance", "rollout_low_fraction", "is_elite", "routing"):
        if key in arrays:
            record[key] = arrays[key]
    for key in ("effective_limb_count", "mass_bias", "mass_bias_m", "mass_bias_fraction"):
        if key in arrays:
            record[key] = _mean(arrays[key])
    return record


# ---- generation array files -------------------------------------------------------------------
def write_generation_arrays(path: str | Path, **arrays: np.ndarray) -> None:
    """Write a generation's (or a rollout's) arrays to ``path`` (``np.savez_compressed``, atomically:
    ``eco.files.atomic_savez``). A generation file holds ``latents`` (n, d) float32, ``labels``
    (n, G, G, G) uint8, ``fitness``/``told_fitness``/``peak_fitness`` (n,) and ``rollout_fitness``
    (n, E + 1) float64 (NaN where missing), ``valid``/``is_elite`` (n,) bool, ``reason`` (n,) U32,
    ``routing`` (n, K) float32, the metrics (n,), ``rollout_distance`` [m] and ``rollout_low_fraction``
    [-] (n, E + 1) float64 (each rollout's d_T and f; files from before 2026-12-25 lack them),
    ``joint_count`` (n,) and ``record`` (0-d str: the generation's history line). The arrays are
    written in the order given (the file's bytes depend on it)."""
    atomic_savez(path, **arrays)


def generation_arrays(*, latents: np.ndarray, labels: np.ndarray, fitness: np.ndarray, told_fitness: np.ndarray,
                      rollout_fitness: np.ndarray, peak_fitness: np.ndarray, valid: np.ndarray, reason: Iterable[str],
                      is_elite: np.ndarray, routing: np.ndarray, effective_limb_count: np.ndarray, mass_bias: np.ndarray,
                      joint_count: np.ndarray, record: "GenerationRecord", mass_bias_m: np.ndarray | None = None,
                      mass_bias_fraction: np.ndarray | None = None, rollout_distance: np.ndarray | None = None,
                      rollout_low_fraction: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The arrays of ``generations/gen_G.npz`` in the file's order and dtypes, for
    ``write_generation_arrays``. n designs, d latent dimensions, G grid, E learning epochs, K experts:
    ``latents`` (n, d) -> float32; ``labels`` (n, G, G, G) uint8; ``fitness``, ``told_fitness`` (n,)
    float64 as given; ``rollout_fitness`` (n, E + 1) and ``peak_fitness`` (n,) -> float64 (NaN where
    missing); ``valid`` (n,) bool; ``reason`` (n,) -> U32; ``is_elite`` (n,) bool; ``routing`` (n, K)
    -> float32; ``effective_limb_count``, ``mass_bias`` [voxels], ``mass_bias_m`` [m] and
    ``mass_bias_fraction`` [-] (n,) as given (the last two left out when None); ``rollout_distance`` [m] and
    ``rollout_low_fraction`` [-] (n, E + 1) -> float64 (each rollout's d_T and f; left out when None);
    ``joint_count`` (n,);
    ``record``: the generation's history line (0-d str), from which a lost line is rebuilt exactly."""
    arrays = dict(latents=np.asarray(latents).astype(np.float32), labels=labels, fitness=fitness,
                  told_fitness=told_fitness, rollout_fitness=np.asarray(rollout_fitness).astype(np.float64),
                  peak_fitness=np.asarray(peak_fitness).astype(np.float64), valid=valid,
                  reason=np.asarray(list(reason), dtype="U32"), is_elite=is_elite,
                  routing=np.asarray(routing).astype(np.float32), effective_limb_count=effective_limb_count,
                  mass_bias=mass_bias)
    for key, value in (("mass_bias_m", mass_bias_m), ("mass_bias_fraction", mass_bias_fraction)):
        if value is not None:
            arrays[key] = value
    for key, value in (("rollout_distance", rollout_distance), ("rollout_low_fraction", rollout_low_fraction)):
        if value is not None:
            arrays[key] = np.asarray(value).astype(np.float64)
    arrays.update(joint_count=joint_count, record=np.asarray(record.to_json_line()))
    return arrays


def read_generation_arrays(path: str | Path, keys: Iterable[str] | None = None, skip: Iterable[str] = (),
                           require: Iterable[str] = ()) -> dict[str, np.ndarray]:
    """The arrays of a generation (or rollout) file: every one, or only ``keys`` present, less
    ``skip`` (each decompressed only when asked for). No pickles (``allow_pickle=False``); a missing
    or damaged file raises what ``np.load`` raises (OSError, ValueError, zipfile.BadZipFile, ...),
    one without an array of ``require`` (read or skipped) ValueError "it has no 'NAME' array"."""
    skip = set(skip)
    with np.load(path, allow_pickle=False) as data:
        names = [k for k in data.files if (keys is None or k in keys) and k not in skip]
        arrays = {k: np.asarray(data[k]) for k in names}
        for name in require:
            if name not in data.files:
                raise ValueError(f"it has no {name!r} array")
        return arrays


def stored_record(arrays: Mapping[str, np.ndarray], generation: int) -> dict[str, Any] | None:
    """The copy of the generation's history line a generation file keeps (``record``), as a plain
    dict, when it is intact (digest, generation, types); else None."""
    text = arrays.get("record")
    if text is None or text.dtype.kind != "U" or text.ndim != 0:
        return None
    try:
        record = parse_history_line(str(text))
    except HistoryLineError:
        return None
    return record if record["generation"] == generation and well_typed(record) else None

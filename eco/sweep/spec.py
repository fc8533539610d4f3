"""The sweep file: conditions (a base config plus overrides each) x seeds, and per-trial resources.

Schema (every key but ``conditions`` and ``seeds`` is optional; unknown keys are errors)::

    description: "what the sweep compares"
    program: run                 # run (python -m eco.run, the default) or pretrain (python -m eco.run.pretrain)
    base: ../smoke.yaml          # base config of every condition (relative to the sweep file)
    seeds: 5                     # 5 trials per condition, seeds 0..4; or a list: [0, 3, 7]
    baseline: baseline           # optional: the condition eco.analysis compares the others with
    overrides:                   # applied to every condition (nested or dotted keys)
      generations: 4
    conditions:
      moe:                       # a directory name: letters, digits, . _ - (not starting with . or -)
        description: "4 experts, routing diversity loss"
        overrides: {policy_preset: small-4, ppo.diversity_weight: 0.01}
      baseline:
        base: ../other.yaml      # a condition may name its own base config
        overrides: {policy_preset: small-1}
    resources:                   # what one trial takes (Ray's num_cpus / num_gpus)
      num_cpus: 1                # default: the largest torch_threads of the conditions
      num_gpus: 0                # default: 1 when the trials run on cuda, else 0

A condition's trials run with the base config's YAML with the common and the condition's
overrides merged in, exactly as ``python -m eco.run --config BASE key=value ... --seed K`` would
(``python -m eco.run.pretrain`` under ``program: pretrain``, with pretraining configs);
each condition is resolved for every seed before any trial runs, so a typo in the last condition
fails first. ``seed`` may not be overridden: the sweep's seeds set it.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any, Mapping

import yaml

from eco.config import NON_NEGATIVE, POSITIVE, ConfigError, check_fields, checked, from_dict, merge, one_of, rule, to_dict

CONDITION_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")
RESERVED_NAMES = frozenset({"logs", "sweep.yaml", "status.json"})
"""Names the sweep directory uses itself (``DIR/logs/``, ``DIR/sweep.yaml``, ``DIR/status.json``)."""


class SweepError(ConfigError):
    """The sweep file, or the sweep directory, is not usable; the one-line message says why and how to fix it."""


PROGRAMS = {"run": "eco.run", "pretrain": "eco.run.pretrain"}
"""Sweep ``program`` -> the module each trial runs."""

#: ``SweepEntry.seeds``: a count of at least 1, or a non-empty list of distinct non-negative seeds.
SEEDS = (rule(lambda v: not isinstance(v, int) or v >= 1, "must be at least 1 (a count of seeds)"),
         rule(lambda v: isinstance(v, int) or len(v) > 0, "is an empty list; give a count or at least one seed"),
         rule(lambda v: isinstance(v, int) or min(v) >= 0, "must hold non-negative seeds"),
         rule(lambda v: isinstance(v, int) or len(set(v)) == len(v), "lists a seed twice"))


@dataclasses.dataclass(frozen=True)
class Resources:
    """What one trial takes from a Ray cluster (and, for ``num_cpus``, from the local pool)."""

    num_cpus: float | None = checked(None, POSITIVE)
    """CPU cores per trial; None: the largest ``torch_threads`` of the conditions (1 by default)."""
    num_gpus: float | None = checked(None, NON_NEGATIVE)
    """GPUs per trial; None: 1 when the trials run on cuda, else 0. Fractions share a GPU (Ray)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class ConditionEntry:
    """One condition as written in the sweep file."""

    description: str = ""
    """Free text, kept in the resolved sweep file."""
    base: str | None = None
    """Base config of this condition (relative to the sweep file); None: the sweep's ``base``."""
    overrides: dict = dataclasses.field(default_factory=dict)
    """Config overrides on top of the sweep's common ``overrides`` (nested or dotted keys)."""


@dataclasses.dataclass(frozen=True)
class SweepEntry:
    """The sweep file's top level, as written."""

    description: str = ""
    """Free text, kept in the resolved sweep file."""
    source: str = ""
    """Informational: the file a resolved sweep (``DIR/sweep.yaml``) was written from."""
    program: str = checked("run", one_of(tuple(PROGRAMS)))
    """What each trial runs: ``run`` (``python -m eco.run``, RunConfig bases) or ``pretrain``
    (``python -m eco.run.pretrain``, PretrainConfig bases: the paper's pretraining sweeps)."""
    base: str | None = None
    """Base config of every condition without its own (relative to the sweep file)."""
    seeds: int | list[int] = checked(1, *SEEDS)
    """Trials per condition (seeds 0..n-1) or the list of seeds (required)."""
    baseline: str | None = None
    """The condition the others are compared with (``eco.analysis``'s default ``--baseline``); None: every pair."""
    overrides: dict = dataclasses.field(default_factory=dict)
    """Config overrides common to every condition."""
    conditions: dict = dataclasses.field(default_factory=dict)
    """Condition name -> ``ConditionEntry``; the name is the condition's directory (required)."""
    resources: Resources = Resources()
    """What one trial takes."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class Condition:
    """A validated condition: its base config file, its overrides and the config its trials run with."""

    name: str
    description: str
    base: Path
    """Absolute path of the base config."""
    overrides: dict[str, Any]
    """Common and condition overrides merged (nested)."""
    data: dict[str, Any]
    """The base config's YAML with the overrides merged in: what every trial of the condition runs
    with (``--config``), each with its own ``--seed``. Not resolved: ``eco.run`` derives the
    fields that follow the seed."""
    config: Any
    """The ``RunConfig`` (``PretrainConfig``) of its first seed (for what all trials share:
    generations, device, threads)."""
    program: str = "run"
    """``run`` or ``pretrain`` (``SweepEntry.program``)."""

    def resolve(self, seed: int):
        """The config of the trial with ``seed``, as ``python -m eco.run --seed`` (or
        ``eco.run.pretrain``) resolves it."""
        return config_loader(self.program)(merge(self.data, {"seed": seed}))


def config_loader(program: str):
    """``config_from_dict`` of the program's config (RunConfig or PretrainConfig)."""
    if program == "pretrain":
        from eco.run.pretrain.config import config_from_dict
    else:
        from eco.run.config import config_from_dict
    return config_from_dict


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep."""

    source: Path
    """The sweep file."""
    description: str
    seeds: tuple[int, ...]
    conditions: tuple[Condition, ...]
    baseline: str | None
    resources: Resources
    """As the sweep file gives them (None: the default, see ``trial_resources``)."""
    program: str = "run"
    """``run`` or ``pretrain`` (``SweepEntry.program``)."""

    def condition(self, name: str) -> Condition:
        return next(c for c in self.conditions if c.name == name)

    def to_dict(self) -> dict[str, Any]:
        """The resolved sweep file written to ``DIR/sweep.yaml``."""
        return {
            "description": self.description,
            "source": str(self.source),
            "program": self.program,
            "seeds": list(self.seeds),
            "baseline": self.baseline,
            "resources": to_dict(self.resources),
            "conditions": {
                c.name: {"description": c.description, "base": str(c.base), "overrides": c.overrides}
                for c in self.conditions
            },
        }


# ---- YAML: duplicate keys are errors (PyYAML keeps the last one silently) -------------------------
class _StrictLoader(yaml.SafeLoader):
    pass


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    out: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in out:
            raise SweepError(f"key {key!r} appears twice (line {key_node.start_mark.line + 1}); each key, condition names included, must be unique")
        out[key] = loader.construct_object(value_node, deep=True)
    return out


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
# 1e-3 (no dot) is a float, as in eco.config's loader (YAML 1.1 wants 1.0e-3)
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"), list("-+0123456789")
)


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.load(path.read_text(), Loader=_StrictLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise SweepError(f"not valid YAML{where}: {problem}") from None


# ---- overrides ------------------------------------------------------------------------------------
def expand_overrides(data: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Nested overrides from a mapping whose keys may be dotted (``ppo.batch_size: 8``); a key given twice is an error."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        if not isinstance(key, str) or not key or any(not part for part in key.split(".")):
            raise SweepError(f"{where}: {key!r} is not a config key (e.g. generations or ppo.batch_size)")
        if isinstance(value, Mapping):
            value = expand_overrides(value, f"{where}.{key}")
        for part in reversed(key.split(".")[1:]):
            value = {part: value}
        _insert(out, key.split(".")[0], value, where, "")
    return out


def _insert(node: dict[str, Any], key: str, value: Any, where: str, prefix: str) -> None:
    name = f"{prefix}{key}"
    if key not in node:
        node[key] = value
    elif isinstance(node[key], dict) and isinstance(value, dict) and node[key] and value:
        for sub, sub_value in value.items():
            _insert(node[key], sub, sub_value, where, f"{name}.")
    else:
        raise SweepError(f"{where}: {name} is given twice")


# ---- loading --------------------------------------------------------------------------------------
def _base_path(text: str, sweep_dir: Path, where: str) -> Path:
    path = Path(text).expanduser()
    path = path if path.is_absolute() else (sweep_dir / path)
    if not path.is_file():
        raise SweepError(f"{where}: base config {text} does not exist (looked for {path.resolve()}; paths are relative to the sweep file)")
    return path.resolve()


def _validate_run_config(name: str, base: Path, overrides: dict[str, Any], seeds: tuple[int, ...], program: str = "run"):
    """The condition's merged data and first seed's config, after the checks ``python -m eco.run``
    (or ``eco.run.pretrain``) makes before any work (config of every seed, controller, VAE file, demo)."""
    from eco.config import load_yaml
    from eco.run.config import policy_config

    config_from_dict = config_loader(program)

    where = f"conditions.{name}"
    try:
        data = merge(load_yaml(base), overrides)
    except ConfigError as err:
        raise SweepError(f"{where}: {err}") from None
    config = None
    for seed in seeds:
        try:
            resolved = config_from_dict(merge(data, {"seed": seed}))
        except ConfigError as err:
            raise SweepError(f"{where}{' (seed ' + str(seed) + ')' if config is not None else ''}: {err}") from None
        config = config or resolved
    try:
        policy_config(config, int(config.policy.get("latent_dim", 32)))
    except ConfigError as err:
        raise SweepError(f"{where}: {err}") from None
    if config.vae_checkpoint == "shipped":
        from eco.genome import CheckpointError, shipped_checkpoint

        try:
            shipped_checkpoint(config.grid)
        except CheckpointError as err:
            raise SweepError(f"{where}: {err}") from None
    elif not Path(config.vae_checkpoint).is_file():
        raise SweepError(f"{where}: vae_checkpoint {config.vae_checkpoint} does not exist (relative paths are taken from the current directory)")
    if program == "pretrain":  # the demo was checked by the config itself
        return data, config
    if config.demo.name is not None:
        from eco.morph import demo_names

        if config.demo.name not in demo_names():
            raise SweepError(f"{where}: demo.name {config.demo.name!r} is not one of {', '.join(demo_names())}")
    if config.demo.pretrained_expert is not None:
        from eco.run.config import pretrained_expert_path

        try:
            expert = pretrained_expert_path(config)
        except ConfigError as err:
            raise SweepError(f"{where}: {err}") from None
        if not expert.is_file():
            raise SweepError(f"{where}: demo.pretrained_expert {expert} does not exist (relative paths are taken from the current directory)")
    return data, config


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file: its schema, every condition's config; raises ``SweepError``."""
    path = Path(path)
    try:
        return _load_sweep(path)
    except SweepError as err:
        raise SweepError(f"{path}: {err}") from None


def _load_sweep(path: Path) -> Sweep:
    if not path.is_file():
        raise SweepError("the sweep file does not exist")
    data = _read_yaml(path)
    if not isinstance(data, Mapping):
        raise SweepError(f"the sweep file must hold a mapping at the top level, not {type(data).__name__}")
    try:
        entry = from_dict(SweepEntry, data)
    except ConfigError as err:
        raise SweepError(str(err).replace("config key", "sweep key")) from None
    if "conditions" not in data:
        raise SweepError("missing key conditions (a mapping: condition name -> {base, overrides, description})")
    if not entry.conditions:
        raise SweepError("conditions is empty; name at least one condition")
    if "seeds" not in data:
        raise SweepError("missing key seeds (a count, e.g. 5 for seeds 0..4, or a list of seeds)")
    seeds = tuple(range(entry.seeds)) if isinstance(entry.seeds, int) else tuple(entry.seeds)
    common = expand_overrides(entry.overrides, "overrides")
    sweep_dir = path.resolve().parent
    default_base = _base_path(entry.base, sweep_dir, "base") if entry.base is not None else None

    names_seen: dict[str, str] = {}
    parsed: list[tuple[str, ConditionEntry, Path, dict]] = []
    for name, raw in entry.conditions.items():
        if not isinstance(name, str) or not CONDITION_NAME.match(name):
            raise SweepError(
                f"conditions: {name!r} is not a usable condition name (it names a directory: 1-100 letters, digits, "
                "'.', '_' or '-', not starting with '.' or '-')"
            )
        if name in RESERVED_NAMES:
            raise SweepError(f"conditions: {name!r} is reserved (the sweep directory uses DIR/{name}); choose another name")
        if name.lower() in names_seen:
            raise SweepError(f"conditions: {name!r} and {names_seen[name.lower()]!r} differ only in case (one directory on some file systems)")
        names_seen[name.lower()] = name
        where = f"conditions.{name}"
        if raw is None:
            raw = {}
        if not isinstance(raw, Mapping):
            raise SweepError(f"{where}: expected a mapping with base, overrides, description; got {type(raw).__name__} {raw!r}")
        try:
            cond = from_dict(ConditionEntry, raw, where)
        except ConfigError as err:
            raise SweepError(str(err).replace("config key", "sweep key")) from None
        overrides = expand_overrides(cond.overrides, f"{where}.overrides")
        base = _base_path(cond.base, sweep_dir, f"{where}.base") if cond.base is not None else default_base
        if base is None:
            raise SweepError(f"{where}: no base config; set base: at the top of the sweep file or in the condition")
        merged = merge(common, overrides)
        if "seed" in merged:
            raise SweepError(f"{where}: seed may not be overridden; the sweep's seeds set each trial's seed")
        parsed.append((name, cond, base, merged))

    if entry.baseline is not None and entry.baseline not in entry.conditions:
        raise SweepError(f"baseline: {entry.baseline!r} is not one of the conditions ({', '.join(map(str, entry.conditions))})")

    conditions = []
    for name, cond, base, merged in parsed:
        data, config = _validate_run_config(name, base, merged, seeds, entry.program)
        conditions.append(Condition(name=name, description=cond.description, base=base, overrides=merged, data=data,
                                    config=config, program=entry.program))
    return Sweep(source=path.resolve(), description=entry.description, seeds=seeds, conditions=tuple(conditions),
                 baseline=entry.baseline, resources=entry.resources, program=entry.program)


def trial_resources(sweep: Sweep, device: str) -> Resources:
    """What one trial takes, with the defaults filled in, for trials that run on ``device``."""
    import os

    num_cpus = sweep.resources.num_cpus
    if num_cpus is None:
        threads = max(c.config.torch_threads for c in sweep.conditions)
        num_cpus = threads if threads > 0 else len(os.sched_getaffinity(0))  # 0: torch takes every core
    num_gpus = sweep.resources.num_gpus
    if num_gpus is None:
        num_gpus = 1.0 if device.startswith("cuda") else 0.0
    return Resources(num_cpus=float(num_cpus), num_gpus=float(num_gpus))


def first_difference(a: Any, b: Any, prefix: str = "") -> str | None:
    """The dotted key of the first difference between two nested values (None if equal)."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        for key in list(a) + [k for k in b if k not in a]:
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in a or key not in b:
                return name
            found = first_difference(a[key], b[key], name)
            if found is not None:
                return found
        return None
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return prefix or "(top level)"
        for i, (x, y) in enumerate(zip(a, b)):
            found = first_difference(x, y, f"{prefix}[{i}]")
            if found is not None:
                return found
        return None
    return None if a == b else (prefix or "(top level)")

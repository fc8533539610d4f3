"""The run's configuration: one frozen dataclass tree, YAML files and ``key=value`` overrides on top.

Resolution order: the dataclass defaults <- the YAML file (``--config``, else the embedded
``configs/default.yaml``) <- command-line ``key=value`` overrides <- ``--seed``/``--device``.
Unknown keys and wrong types fail before any work, naming the key. The resolved config is
written to the run directory and is all a resume needs; its checkpoint keeps a copy, and a resume
refuses an edit of config.yaml to any key but ``RESUME_MAY_CHANGE`` (``check_resume_config``).

One number, ``seed``, decides every random stream of a run; ``run_seeds`` derives them all (the
mapping is documented there). The one stream with a seed of its own in a sub-config, ``ppo.seed``,
is filled in from ``seed`` by ``finalize`` (so the resolved config shows it); a config that sets it
to anything else is refused, naming ``seed`` as the key that decides it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from eco.config import (AT_LEAST_1, DEVICE, FRACTION, NON_NEGATIVE, POSITIVE, ConfigError, FieldError, at_least, check_config,
                        check_fields, checked, from_dict, load_yaml, merge, one_of, relation, to_dict)
from eco.run.checks import check_feasible, check_memory
from eco.evo import LatentSearchConfig
from eco.morph.spec import design_voxel_size
from eco.policy import POLICY_PRESETS, PolicyConfig
from eco.rl import PPOConfig
from eco.sim import SimConfig, control_steps
from eco import tasks
from eco.tasks import FitnessConfig

REPO_ROOT = Path(__file__).resolve().parents[2]
#: The configs that ship with eco: ``configs/`` of the checkout, installed as package data
#: ``eco/configs/`` (in the checkout ``eco/configs`` is a link to ``../configs``).
PACKAGE_CONFIGS = Path(__file__).resolve().parents[1] / "configs"
DEFAULT_CONFIG = PACKAGE_CONFIGS / "default.yaml"


def config_path(path: str | Path) -> Path:
    """``path``, or where a path written relative to the checkout (``configs/paper/flat-moe.yaml``)
    lies among the shipped configs when it does not exist here (eco installed, run elsewhere)."""
    path = Path(path)
    if not path.exists() and not path.is_absolute() and path.parts[:1] == ("configs",):
        shipped = PACKAGE_CONFIGS.joinpath(*path.parts[1:])
        if shipped.is_file():
            return shipped
    return path

#: The smallest design grid a run accepts: the smallest shipped VAE's.
GRID = at_least(16, " (the smallest shipped VAE)")


@dataclasses.dataclass(frozen=True)
class RunSeeds:
    """The seed of each random stream of a run, all derived from the run's ``seed`` (``run_seeds``)."""

    cmaes: int
    """CMA-ES (``LatentSearch``): pycma's ``seed`` option, which seeds the numpy legacy generator
    pycma samples from; ``LatentSearch`` keeps that generator's state apart from numpy's global one."""
    ppo: int
    """PPO's ``torch.Generator`` (``PPOConfig.seed``): action sampling in the learning rollouts and
    the minibatch order of the updates."""
    voxel_samples: int
    """The loop's ``numpy.random.Generator`` (``Run.rng``): each generation draws from it the seed
    of the fixed voxel sample its controller sees (``generation.voxel_sample_generator``)."""
    torch: int
    """``torch.manual_seed`` (CPU and every CUDA device): the initial weights of the policy and
    the critic, and anything else that draws from torch's default generator."""
    python: int
    """``random.seed``: Python's global generator."""
    numpy: int
    """``numpy.random.seed``: numpy's legacy global generator, for library code that draws from it."""
    demo_prior: int
    """The bone-id permutations of the demo that the evo-by-demo prior encodes (``demo_prior``, Eq. 8)."""


def run_seeds(seed: int) -> RunSeeds:
    """Every stream's seed from the one run seed (a non-negative integer).

    ``numpy.random.SeedSequence(seed).spawn(7)`` gives one independent child per stream, in the
    order of ``RunSeeds``'s fields (cmaes, ppo, voxel_samples, torch, python, numpy, demo_prior);
    each child's first 64 bits (63 for the torch generators, 32 for numpy's legacy ones and
    pycma) are that stream's seed. A new stream must be appended at the end, so that the seeds of
    the existing ones (and so the runs already made) stay the same. Two run seeds give unrelated
    streams (``SeedSequence`` hashes its entropy), not shifted copies of one another.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    names = [f.name for f in dataclasses.fields(RunSeeds)]
    children = np.random.SeedSequence(int(seed)).spawn(len(names))
    words = [child.generate_state(2, np.uint32) for child in children]
    bits64 = [(int(w[0]) << 32) | int(w[1]) for w in words]
    width = {"cmaes": 32, "numpy": 32, "ppo": 63, "torch": 63}
    return RunSeeds(**{name: value & ((1 << width.get(name, 64)) - 1) for name, value in zip(names, bits64)})


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """Evo by demo (Sect. 2.3): a predesigned body and/or a pretrained frozen expert."""

    name: str | None = None
    """Demo body plan (``eco.morph.demo_names()``) for the latent prior; None: no demo."""
    predesign: bool = checked(False, relation(
        lambda v, c: not v or c.name is not None, "but {at}name is not set; name a demo (eco.morph.demo_names())"))
    """Start CMA-ES at the demo's latent prior (Eq. 8) instead of the VAE's latent statistics."""
    prior_count: int = checked(128, AT_LEAST_1)
    """Revoxelisations encoded for the prior (the paper: 128)."""
    pretrained_expert: str | None = None
    """Path of a pretrained expert (``GraphTransformerExpert.save``, e.g. a pretraining run's
    ``expert.pt``) frozen in as expert 0; relative paths are taken from the current directory.
    ``shipped``: the expert that ships for ``name`` at ``grid`` (``shipped_expert``)."""
    alpha: float = checked(2.0, NON_NEGATIVE)
    """Exponent of the compatibility score in the augmented fitness F * c^alpha (Eq. 9)."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class RecordConfig:
    """What the run records for the viewer."""

    best_rollout: bool = True
    """Replay each generation's best design alone and store its voxel frames."""
    frame_every: int = checked(1, AT_LEAST_1)
    """Store one frame every this many control steps of the replay."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One co-optimisation run (Eqs. 1-2): CMA-ES over latents, PPO on the mixture."""

    seed: int = checked(0, NON_NEGATIVE)
    """Seed of everything: every random stream of the run is derived from it (``run_seeds``:
    CMA-ES, PPO's generator, the voxel samples, torch's, Python's and numpy's global generators,
    the demo prior). ``ppo.seed`` follows it and may not be set otherwise."""
    device: str = checked("cpu", DEVICE)
    """cpu, cuda or cuda:N (N a GPU index)."""
    task: str = "flat"
    """The task, by its registered name (``eco.tasks``: flat Flat Ground, upright Upright Locomotion,
    potholes Potholes, demo the pretraining reward); ``sim.terrain`` and ``fitness.task`` follow it,
    and the task's torque limit applies where ``sim.torque_limit`` is unset."""
    generations: int = checked(10, AT_LEAST_1)
    """Generations to run (a resumed run continues up to this number). Safe to change on a resume
    (edit the run's config.yaml), as are ``device``, ``torch_threads`` and ``cuda_graphs`` (``RESUME_MAY_CHANGE``);
    a resume refuses an edit of any other key: they define the experiment."""
    grid: int = checked(16, GRID)
    """Voxel grid of the designs; must equal the VAE's."""
    voxel_size: float | None = checked(None, POSITIVE)
    """Voxel edge [m]; None: 0.64 m / grid (a 64^3 body at 1 cm has the same size at any grid)."""
    vae_checkpoint: str = "shipped"
    """Path of the VAE checkpoint; ``shipped``: the one that ships for ``grid``."""
    episode_seconds: float = checked(10.0, POSITIVE)
    """Length of every rollout [s] (the reference: 10 s, 100 control steps at 10 Hz)."""
    voxel_samples: int = checked(5000, AT_LEAST_1)
    """Voxels per robot fed to the controller (a fixed random sample, the reference: 5000)."""
    policy_preset: str = checked("small-4", one_of(tuple(POLICY_PRESETS)))
    """Controller preset: paper-1/2/4/8 (the paper's sizes, Table 3), reduced-1/2/4/8 (the paper's
    widths / 4 in Table 3's proportions, for 16^3 CPU reproductions), small-1/small-4 (CPU sized),
    or custom (``policy`` as given). ``policy`` keys in the YAML override the preset."""
    policy: dict = dataclasses.field(default_factory=dict)
    """Overrides of the controller config (``eco.policy.PolicyConfig`` fields). The resolved
    config holds the whole controller config here (the preset with these overrides applied; the
    VAE's ``latent_dim`` is left out unless set), so a run directory's config.yaml says what ran.
    A mapping, not a ``PolicyConfig``: its keys apply on top of the preset, not of the class
    defaults, and the latent size is the VAE's; ``policy_config`` gives the typed config."""
    ppo: PPOConfig = PPOConfig()
    """PPO (the paper: 5 learning epochs, batch 128, 40 steps per epoch)."""
    evo: LatentSearchConfig = LatentSearchConfig()
    """CMA-ES (the paper: population 64, 4 elites)."""
    fitness: FitnessConfig = FitnessConfig()
    """Rewards and fitness; ``task`` and ``voxel_size`` are set from the run's."""
    sim: SimConfig = SimConfig()
    """Physics; ``terrain`` and ``voxel_size`` are set from the run's."""
    demo: DemoConfig = DemoConfig()
    """Evo by demo."""
    record: RecordConfig = RecordConfig()
    """Recording for the viewer."""
    torch_threads: int = checked(1, NON_NEGATIVE)
    """CPU threads of torch; 0 keeps torch's default. One is fastest for this controller's many
    small segment operations (measured: 20x faster per scatter than two threads on a busy
    2-core machine), and it leaves the other cores to the simulation."""
    cuda_graphs: bool = True
    """CUDA: the controller's acting step replays a CUDA graph captured once per population
    (``eco.rl.graphs``): the same actions, bit for bit, without launching its ~2,700 operations
    one by one every control step. False: eager. No effect on the CPU."""
    deterministic: bool = False
    """Reproducible controller on CUDA: the segment sums, maxima and softmaxes of the graph
    transformer and the pooling (``eco.policy.segment``) reduce sorted segments with
    ``torch.segment_reduce`` instead of scattering with float atomics, and cuDNN picks
    deterministic convolutions (the dense U-Net), so that two runs of one config give the same
    bits. Costs controller time (``eco bench policy --deterministic`` prints how much).
    The values agree with the default form up to float rounding; on the CPU the default is
    already reproducible at one torch thread."""
    min_valid_fraction: float = checked(0.5, FRACTION)
    """Below this fraction of valid designs the generation is recorded as degenerate (the
    reference refused such generations); it still runs on the valid designs it has."""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)

    @property
    def control_steps(self) -> int:
        """Control steps of every episode [-]: ``episode_seconds`` at ``sim.control_hz``
        (``eco.sim.control_steps``)."""
        return control_steps(self.episode_seconds, self.sim.control_hz)


EXPERTS_DIR = Path(__file__).resolve().parents[1] / "assets" / "experts"
"""Where the shipped pretrained experts live: ``<demo>-<grid>.pt`` with a ``.json`` sidecar."""


def shipped_expert(demo: str, grid: int) -> Path:
    """The shipped pretrained expert of ``demo`` at ``grid`` (``EXPERTS_DIR``); ConfigError if none ships."""
    path = EXPERTS_DIR / f"{demo}-{grid}.pt"
    if not path.is_file():
        shipped = sorted(p.stem for p in EXPERTS_DIR.glob("*.pt")) if EXPERTS_DIR.is_dir() else []
        raise ConfigError(f"demo.pretrained_expert: shipped, but no expert ships for {demo} at grid {grid} ({path} is "
                          f"missing; shipped: {', '.join(shipped) or 'none'}); train one with python -m eco.run.pretrain")
    return path


def pretrained_expert_path(config: "RunConfig") -> Path | None:
    """The file ``demo.pretrained_expert`` names (``shipped`` resolved), or None when unset."""
    value = config.demo.pretrained_expert
    if value is None:
        return None
    if value == "shipped":
        if config.demo.name is None:
            raise ConfigError("demo.pretrained_expert is shipped but demo.name is not set; name the demo whose expert to use")
        return shipped_expert(config.demo.name, config.grid)
    return Path(value)


def policy_config(config: RunConfig, latent_dim: int) -> PolicyConfig:
    """The typed controller config: the preset ``config.policy_preset`` names
    (``PolicyConfig.preset``), the config's ``policy`` overrides on top, the VAE's latent size
    ``latent_dim`` (a ``policy.latent_dim`` that differs is refused). ``config`` is a run's or a
    pretraining's."""
    try:
        base = to_dict(PolicyConfig.preset(config.policy_preset, latent_dim))
    except FieldError as err:  # a policy.latent_dim out of range (the one value that reaches the preset)
        raise err.under("policy") from None
    merged = merge(base, dict(config.policy))
    if merged.get("latent_dim", latent_dim) != latent_dim:
        raise ConfigError(f"policy.latent_dim = {merged['latent_dim']} but the VAE's latent size is {latent_dim}; drop the key")
    merged["latent_dim"] = latent_dim
    return from_dict(PolicyConfig, merged, "policy")


def run_task(config: RunConfig) -> tasks.Task:
    """The registered task that ``config.task`` names; a ConfigError naming the registered ones if none."""
    try:
        return tasks.get(config.task)
    except tasks.UnknownTaskError as error:
        raise ConfigError(f"task: {error}") from None


#: Keys that ``finalize`` derives, and the key that decides each (``derived_values``).
DERIVED_KEYS = {
    "sim.terrain": "task",
    "sim.voxel_size": "voxel_size",
    "fitness.task": "task",
    "fitness.voxel_size": "voxel_size",
    "ppo.seed": "seed",
}


def derived_values(config: RunConfig) -> dict[str, Any]:
    """The value of every ``DERIVED_KEYS`` key that ``config``'s deciding keys give: the one place
    they are computed (``finalize`` writes them into the config, and everything downstream reads
    them from there). The voxel size [m] is ``voxel_size``, or ``design_voxel_size(grid)``."""
    a = config.voxel_size if config.voxel_size is not None else design_voxel_size(config.grid)
    return {
        "sim.terrain": run_task(config).terrain,
        "sim.voxel_size": a,
        "fitness.task": config.task,
        "fitness.voxel_size": a,
        "ppo.seed": run_seeds(config.seed).ppo,
    }


def _derived_error(key: str, given: Any, config: RunConfig, derived: Any) -> ConfigError:
    if key == "ppo.seed":
        return _ppo_seed_error(given, config.seed, derived)
    decider = DERIVED_KEYS[key]
    shown = f"voxel_size = {config.voxel_size!r} (None: 0.64 m / grid {config.grid})" if decider == "voxel_size" \
        else f"{decider} = {getattr(config, decider)!r}"
    return ConfigError(f"{key} = {given!r} is set, but the key that decides it is {decider} ({shown} gives "
                       f"{key} = {derived!r}); drop {key} and set {decider} instead")


def check_derived(config: RunConfig, given: Mapping[str, Any] | None = None) -> None:
    """Refuse a derived key whose value differs from what its deciding key gives: in ``given``
    (the raw mapping a config was read from: any value the user wrote, the default included), or
    else in ``config`` where it differs from both the default and the derived value."""
    defaults = {"sim": SimConfig(), "fitness": FitnessConfig(), "ppo": PPOConfig()}
    for key, derived in derived_values(config).items():
        section, name = key.split(".")
        value = getattr(getattr(config, section), name)
        sub = given.get(section) if given is not None else None
        if isinstance(sub, Mapping) and name in sub:
            conflict = value != derived
        else:
            conflict = value != derived and value != getattr(defaults[section], name)
        if conflict:
            raise _derived_error(key, value, config, derived)


def resolved_policy(config: RunConfig) -> dict[str, Any]:
    """The resolved controller config (preset + ``policy`` overrides) as a dict without
    ``latent_dim`` (the VAE's, known once it is loaded) unless the user set it; refuses a bad
    key, type or width here, before any work (``from_dict`` and the fields' rules). ``config``
    is a run's or a pretraining's."""
    latent_dim = config.policy.get("latent_dim", 8)  # a stand-in: the VAE decides it
    resolved = to_dict(policy_config(config, latent_dim))
    if "latent_dim" not in config.policy:
        resolved.pop("latent_dim")
    return resolved


def finalize(config: RunConfig) -> RunConfig:
    """Refuse derived keys set against their deciding key and an infeasible run (``eco.run.checks``),
    fill in the derived keys (``derived_values``: terrain and fitness follow the task, the voxel
    size, ``ppo.seed``) and the resolved controller config (``policy``: the preset with its
    overrides applied), so that the config written to a run directory says exactly what ran.
    Every field's rule is checked first (``eco.config.check_config``: a config read by ``from_dict``
    passed them already, one built in code may not have)."""
    check_config(config)
    check_derived(config)
    check_memory(config)
    derived = derived_values(config)
    a = derived["sim.voxel_size"]
    check_feasible(dataclasses.replace(config, sim=dataclasses.replace(config.sim, voxel_size=a)))
    return dataclasses.replace(
        config,
        voxel_size=a,
        policy=resolved_policy(config),
        ppo=dataclasses.replace(config.ppo, seed=derived["ppo.seed"]),
        sim=dataclasses.replace(config.sim, terrain=derived["sim.terrain"], voxel_size=a),
        fitness=dataclasses.replace(config.fitness, task=config.task, voxel_size=a),
    )


def _ppo_seed_error(given: int, seed: int, derived: int) -> ConfigError:
    return ConfigError(
        f"ppo.seed = {given} is set, but the key that decides it is seed (seed = {seed} gives ppo.seed = "
        f"{derived}: every random stream of a run is derived from seed, eco.run.config.run_seeds); drop "
        "ppo.seed and choose the trial with seed (--seed N). A run directory written by an eco from before "
        "this rule has ppo.seed: 0 in its config.yaml and cannot be resumed by this one: start it again"
    )


def _from_data(data: Mapping[str, Any]) -> RunConfig:
    """``from_dict`` then ``finalize``, refusing a derived key in ``data`` (``ppo.seed``,
    ``sim.terrain``, ...) that its deciding key does not give, even one equal to the default
    (which ``finalize`` alone cannot tell from a value left out)."""
    config = from_dict(RunConfig, data)
    check_derived(config, data)
    return finalize(config)


def _rederive(data: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``data`` (a YAML file's mapping) without the derived keys (``DERIVED_KEYS``) whose deciding
    key ``overrides`` sets and that ``overrides`` does not set itself: a deciding key given on the
    command line re-derives what it decides (a run directory's config.yaml holds every derived
    value, so ``--config RUN/config.yaml task=upright`` or ``--seed 4`` would otherwise be refused
    for ``fitness.task`` or ``ppo.seed``, keys the user never wrote)."""
    out = dict(data)
    for key, decider in DERIVED_KEYS.items():
        section, name = key.split(".")
        given = overrides.get(section)
        if decider in overrides and not (isinstance(given, Mapping) and name in given) \
                and isinstance(out.get(section), Mapping) and name in out[section]:
            out[section] = {k: v for k, v in out[section].items() if k != name}
    return out


def load_run_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> RunConfig:
    """Defaults <- YAML (``path`` or the embedded default) <- overrides; finalized. A deciding key
    among the overrides re-derives the keys it decides (``_rederive``)."""
    data = load_yaml(config_path(path) if path is not None else DEFAULT_CONFIG)
    if overrides:
        data = merge(_rederive(data, overrides), overrides)
    return _from_data(data)


#: Keys of a run's config.yaml that a resume takes when they were edited: how far the run goes and
#: where it computes, not what it computes. Every other key defines the experiment (the CMA-ES
#: state, the controller and the history were made under it) and a resume refuses a change to it.
RESUME_MAY_CHANGE = ("generations", "device", "torch_threads", "cuda_graphs")

#: run.json fields that ``Run.start`` records and the config keys they are (the record a resume
#: checks against when the checkpoint has no copy of the config: written by an older eco, or none yet).
STATUS_KEYS = {"task": "task", "grid": "grid", "voxel_size": "voxel_size"}


def _leaves(data: Mapping[str, Any], prefix: str = ""):
    for key, value in data.items():
        if isinstance(value, Mapping):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", list(value) if isinstance(value, tuple) else value


def _override_text(key: str, value: Any) -> str:
    import json

    shown = value if isinstance(value, str) and value and value.strip() == value and ":" not in value \
        else json.dumps(value)
    return f"{key}={shown}"


def check_resume_config(data: Mapping[str, Any], started: Mapping[str, Any] | None, status: Mapping[str, Any],
                        run_path: Path, *, parse: Callable[[Any], Any] | None = None,
                        may_change: tuple[str, ...] = RESUME_MAY_CHANGE, status_keys: Mapping[str, str] = STATUS_KEYS,
                        derived: Mapping[str, str] = DERIVED_KEYS, command: str = "eco run") -> None:
    """Refuse a resume whose config.yaml (``data``, as read) changes a key that defines the
    experiment: any key but ``RESUME_MAY_CHANGE``. ``started`` is the resolved config the run was
    started with (the copy in its checkpoint), or None: then the ``STATUS_KEYS`` that run.json
    (``status``) recorded are checked. The ``ConfigError`` names each key as the user wrote it (a
    derived key such as ``fitness.task`` only when it was edited itself), its value then and now,
    and how to start a new run with the change.

    The keywords fit it to another kind of run (the pretraining: ``eco.run.pretrain.trainer``):
    ``parse`` builds its config from ``data`` (default: ``from_dict(RunConfig, data)``), and
    ``may_change``, ``status_keys``, ``derived`` and ``command`` replace ``RESUME_MAY_CHANGE``,
    ``STATUS_KEYS``, ``DERIVED_KEYS`` and the command that starts a new run."""
    config = parse(data) if parse is not None else from_dict(RunConfig, data)  # unknown keys, wrong types: refused, naming the key
    now = dict(_leaves(to_dict(config)))
    if started is not None:
        # keys the record lacks (added to RunConfig by a later eco, their defaults in force) are not compared
        then = dict(_leaves(started))
        keys = list(then)
    else:
        then = {status_keys[k]: v for k, v in status.items() if k in status_keys}
        keys = list(then)
        if "voxel_size" in then and now.get("voxel_size") is None:
            now["voxel_size"] = design_voxel_size(config.grid)
    missing = object()
    changed = [k for k in keys if k not in may_change and now.get(k, missing) != then.get(k, missing)]
    changed = [k for k in changed if not (k in derived and derived[k] in changed)]
    if not changed:
        return
    absent = "(absent)"
    what = "; ".join(f"{k}: {then.get(k, absent)!r} when the run started, {now.get(k, absent)!r} now" for k in changed)
    settings = " ".join(_override_text(k, now[k]) for k in changed if k in now)
    config_file = run_path / "config.yaml"
    raise ConfigError(
        f"{config_file} was edited since the run started ({what}); a resume continues the experiment as it was "
        f"started, and {'this key defines' if len(changed) == 1 else 'these keys define'} it (only "
        f"{', '.join(may_change)} may change on a resume). Put the old value back to resume, or start a new "
        f"run with the change: {command} --config {config_file} --out NEW_DIR {settings}".rstrip()
    )


def config_from_dict(data: dict[str, Any]) -> RunConfig:
    """A RunConfig from a resolved dict (as written to a run directory)."""
    return _from_data(data)

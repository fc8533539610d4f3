"""Field rules (``eco.config.checked`` / ``invariant`` / ``check_fields``), the policy presets'
table and the derived values' one rule each: what every config family must hold."""

from __future__ import annotations

import dataclasses
import pickle
from typing import ClassVar

import pytest

from eco.config import (
    AT_LEAST_1,
    POSITIVE,
    ConfigError,
    FieldError,
    check_config,
    check_fields,
    checked,
    each,
    from_dict,
    invariant,
    relation,
    to_dict,
)
from eco.evo import LatentSearchConfig
from eco.genome.config import GenomeConfig, TrainConfig, VAEConfig
from eco.policy import POLICY_PRESETS, CriticConfig, ExpertConfig, GraphEncoderConfig, PolicyConfig
from eco.rl import PPOConfig
from eco.run.config import DemoConfig, RecordConfig, RunConfig, load_run_config
from eco.run.pretrain.config import GaitWarmStart, PretrainConfig, ValidationConfig, load_pretrain_config
from eco.sim import SimConfig, control_steps
from eco.sweep.spec import ConditionEntry, Resources, SweepEntry
from eco.tasks import FitnessConfig
from eco.tasks.config import DemoRewardConfig

FAMILIES = [RunConfig, DemoConfig, RecordConfig, SimConfig, PPOConfig, LatentSearchConfig, FitnessConfig, PolicyConfig,
            GraphEncoderConfig, ExpertConfig, CriticConfig, PretrainConfig, ValidationConfig, GaitWarmStart,
            DemoRewardConfig, VAEConfig, TrainConfig, GenomeConfig, SweepEntry, Resources, ConditionEntry]


@dataclasses.dataclass(frozen=True)
class Toy:
    key_prefix: ClassVar[str] = "toy."

    rate: float = invariant(0.5, POSITIVE)
    """a rate"""
    widths: tuple[int, ...] = invariant((4, 8), each(AT_LEAST_1))
    """widths"""
    cap: int = invariant(10, relation(lambda v, c: v >= len(c.widths), "must be at least {at}widths' length {c.widths}"))
    """a bound on another field"""
    gain: float = checked(1.0, POSITIVE)
    """an input rule"""

    def __post_init__(self) -> None:
        check_fields(self, construction=True)


def test_a_rule_is_one_line_naming_key_value_and_bound():
    with pytest.raises(FieldError, match=r"^toy\.rate = -1\.0 must be positive$"):
        Toy(rate=-1.0)
    with pytest.raises(FieldError, match=r"^toy\.widths\[1\] = 0 must be at least 1$"):
        Toy(widths=(3, 0))
    with pytest.raises(FieldError, match=r"^toy\.rate = nan is not a finite number"):
        Toy(rate=float("nan"))
    with pytest.raises(FieldError, match=r"^toy\.cap = 1 must be at least toy\.widths' length \(4, 8\)$"):
        Toy(cap=1)
    # from_dict names the key where it builds the config
    with pytest.raises(ConfigError, match=r"^inner\.cap = 1 must be at least inner\.widths' length"):
        from_dict(Toy, {"cap": 1}, "inner")
    # a value of the wrong kind, in a config built in code, fails its rule instead of raising TypeError
    with pytest.raises(FieldError, match=r"^toy\.rate = 'fast' must be positive$"):
        Toy(rate="fast")  # type: ignore[arg-type]
    # a refusal sent between processes stays a ConfigError with its line
    err = pytest.raises(FieldError, Toy, rate=0.0).value
    again = pickle.loads(pickle.dumps(err))
    assert isinstance(again, ConfigError) and str(again) == str(err) == "toy.rate = 0.0 must be positive"


def test_input_rules_hold_for_what_is_read_invariants_for_every_instance():
    # an input rule (and finiteness) binds what from_dict reads and what check_config checks ...
    assert Toy(gain=-2.0, rate=0.25).gain == -2.0
    with pytest.raises(FieldError, match=r"^toy\.gain = -2\.0 must be positive$"):
        from_dict(Toy, {"gain": -2.0})
    with pytest.raises(FieldError, match=r"^toy\.gain = inf is not a finite number"):
        from_dict(Toy, {"gain": float("inf")})
    with pytest.raises(FieldError, match=r"^sim\.damping_ratio = -0\.1 must be zero or positive$"):
        check_config(RunConfig(sim=SimConfig(damping_ratio=-0.1)))
    # ... code may build outside it on purpose: a fault injection's pumping damper, a frozen learner
    assert SimConfig(damping_ratio=-0.1).damping_ratio == -0.1 and PPOConfig(actor_lr=0.0).actor_lr == 0.0
    from eco.run.config import finalize

    with pytest.raises(FieldError, match=r"^ppo\.actor_lr = 0\.0 must be positive$"):
        finalize(RunConfig(ppo=PPOConfig(actor_lr=0.0)))
    # an invariant binds every instance: a controller, a PPO or a VAE that cannot work is never built
    for build, message in ((lambda: ExpertConfig(head_widths=(0,)), r"^head_widths\[0\] = 0 must be at least 1"),
                           (lambda: PPOConfig(clip_ratio=1.0), r"^clip_ratio = 1\.0 must be in \(0, 1\)$"),
                           (lambda: VAEConfig(levels=0), r"^model\.levels = 0 must be at least 1$"),
                           (lambda: TrainConfig(batch_size=8, reuse=3), r"^train\.reuse = 3 must be >= 1 and divide"),
                           (lambda: LatentSearchConfig(population_size=1), r"^population_size = 1 must be at least 2$")):
        with pytest.raises(FieldError, match=message):
            build()


@pytest.mark.parametrize("family", FAMILIES, ids=lambda c: c.__name__)
def test_every_family_refuses_bad_values_with_a_config_error_only(family):
    """Every field of every family, given absurd values from a file: built, or refused with one
    ConfigError line naming the key; never another exception."""
    bad = [-1, 0, -0.5, 1e300, float("inf"), "x", True, None, [], [0], [-3, 5], {"a": 1}]
    for field in dataclasses.fields(family):
        for value in bad:
            try:
                from_dict(family, {field.name: value}, "at")
            except ConfigError as err:
                text = str(err)
                assert "\n" not in text and field.name in text, (family.__name__, field.name, value, text)


# keys of the run config with a declared range (the RULES table the run checks once held), and a
# value each refuses
RUN_RULES = {
    "seed": -1, "generations": 0, "grid": 8, "voxel_size": 0.0, "episode_seconds": 0.0, "voxel_samples": 0,
    "torch_threads": -1, "min_valid_fraction": 1.5, "device": "gpu", "policy_preset": "paper-3",
    "demo.prior_count": 0, "demo.alpha": -1.0, "record.frame_every": 0,
    "evo.population_size": 1, "evo.elite_count": -1, "evo.sigma0": 0.0, "evo.bound_stds": 0.0,
    "ppo.actor_lr": 0.0, "ppo.critic_lr": 0.0, "ppo.weight_decay": -1.0, "ppo.value_weight": -1.0,
    "ppo.diversity_weight": -1.0, "ppo.max_grad_norm": 0.0, "ppo.clip_ratio": 1.0, "ppo.gamma": 1.5,
    "ppo.gae_lambda": -0.1, "ppo.micro_batch_size": 0, "ppo.learning_epochs": 0, "ppo.batch_size": 0,
    "ppo.steps_per_epoch": 0,
    "fitness.voxel_size": 0.0, "fitness.still_threshold": -1.0, "fitness.upright_scale": 0.0,
    "sim.voxel_size": 0.0, "sim.youngs_modulus": 0.0, "sim.soft_density": 0.0, "sim.bone_density": 0.0,
    "sim.damping_ratio": -1.0, "sim.tissue_damping": -1.0, "sim.pothole_cell": 0.0, "sim.pothole_depth": -1.0,
    "sim.pothole_field": 0.0, "sim.static_friction": -1.0, "sim.dynamic_friction": -1.0,
    "sim.contact_stiffness_factor": 0.0, "sim.contact_damping_ratio": -1.0, "sim.torque_limit": 0.0,
    "sim.joint_target_ke": -1.0, "sim.joint_target_kd": -1.0, "sim.joint_limit_ke": -1.0, "sim.joint_limit_kd": -1.0,
    "sim.joint_armature": -1.0, "sim.control_hz": 0.0, "sim.dt": 0.0, "sim.dt_safety": 1.5,
    "sim.mass_matrix_interval": 0, "sim.mass_matrix_max_age": 0.0, "sim.start_gap": -1.0,
    "sim.fault_max_speed": 0.0, "sim.fault_max_distance": 0.0,
}


@pytest.mark.parametrize("key", RUN_RULES)
def test_every_run_rule_is_declared_on_its_field(key):
    *sections, name = key.split(".")
    data = {name: RUN_RULES[key]}
    for section in reversed(sections):
        data = {section: data}
    with pytest.raises(FieldError) as err:
        from_dict(RunConfig, data)
    assert str(err.value).startswith(f"{key} = "), str(err.value)


def test_presets_are_named_constructors_behind_one_table():
    assert list(POLICY_PRESETS) == ["paper-1", "paper-2", "paper-4", "paper-8", "reduced-1", "reduced-2", "reduced-4",
                                    "reduced-8", "small-1", "small-4", "custom"]
    assert PolicyConfig.preset("paper-4", 512) == PolicyConfig.paper(4, 512)
    assert PolicyConfig.preset("reduced-2", 32) == PolicyConfig.reduced(expert_count=2, latent_dim=32)
    small = PolicyConfig.preset("small-1", 16)
    assert small == PolicyConfig.small(1, 16) and small.expert_count == 1
    assert small.expert.encoder.graph_widths == (32, 64) and small.expert.encoder.voxel_pooling == "sparse"
    assert PolicyConfig.preset("custom", 7) == PolicyConfig(latent_dim=7)
    for name, make in POLICY_PRESETS.items():
        config = make(512)
        assert config.latent_dim == 512 and (name == "custom" or config.expert_count == int(name.split("-")[1]))
    with pytest.raises(ConfigError, match=r"^policy_preset = 'paper-3' is not one of paper-1, .*, custom$"):
        PolicyConfig.preset("paper-3", 512)
    with pytest.raises(ConfigError, match=r"the paper has configs for \[1, 2, 4, 8\] experts, not 3"):
        PolicyConfig.paper(3)
    with pytest.raises(FieldError, match="^expert_count = 0 must be at least 1$"):
        PolicyConfig(expert_count=0)


def test_the_yaml_preset_name_still_selects_the_controller():
    from eco.run.config import policy_config

    for name in POLICY_PRESETS:
        config = load_run_config(overrides={"policy_preset": name})
        assert config.policy_preset == name
        assert policy_config(config, 512) == PolicyConfig.preset(name, 512)


def test_derived_values_have_one_rule_each():
    from eco.morph.spec import DESIGN_EXTENT, design_voxel_size

    assert DESIGN_EXTENT == 0.64 and design_voxel_size(16) == 0.04 and design_voxel_size(64) == 0.01
    assert control_steps(10.0, 10.0) == 100 and control_steps(1.0, 10.0) == 10 and control_steps(0.01, 10.0) == 1
    assert SimConfig(control_hz=20.0).control_period == 0.05
    run = load_run_config(overrides={"grid": 32})
    assert run.voxel_size == run.sim.voxel_size == run.fitness.voxel_size == 0.02
    assert run.control_steps == 40  # the default config's 4 s at 10 Hz
    pretrain = load_pretrain_config(None, {"episode_seconds": 2.0, "validation": {"seconds": 0.5}})
    assert pretrain.voxel_size == pretrain.sim.voxel_size == 0.04
    assert (pretrain.control_steps, pretrain.validation_steps) == (20, 5)
    assert to_dict(load_run_config(overrides={"voxel_size": 0.03}))["sim"]["voxel_size"] == 0.03

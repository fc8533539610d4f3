"""The strict config loader: unknown keys and wrong types are refused with a useful message."""

import dataclasses

import pytest

from eco.config import ConfigError, from_dict, load_yaml, merge, parse_overrides, to_dict


@dataclasses.dataclass(frozen=True)
class Inner:
    rate: float = 0.1
    """a rate"""
    steps: int = 3
    """a count"""


@dataclasses.dataclass(frozen=True)
class Outer:
    name: str = "x"
    """a name"""
    inner: Inner = Inner()
    """nested"""
    sizes: tuple[int, ...] = (1, 2)
    """sizes"""
    lam: float | None = None
    """optional"""
    pair: tuple[int, float] = (1, 2.0)
    """a fixed-length tuple"""


def test_round_trip_and_coercion():
    cfg = from_dict(Outer, {"inner": {"rate": 1, "steps": 5}, "sizes": [3, 4, 5], "lam": 0.9})
    assert cfg.inner == Inner(rate=1.0, steps=5) and isinstance(cfg.inner.rate, float)
    assert cfg.sizes == (3, 4, 5)
    assert from_dict(Outer, to_dict(cfg)) == cfg


def test_unknown_key_names_the_key_and_the_valid_ones():
    with pytest.raises(ConfigError, match=r"inner\.rte.*valid keys of inner: rate, steps"):
        from_dict(Outer, {"inner": {"rte": 1}})


@pytest.mark.parametrize(
    "data, where",
    [({"inner": {"steps": 1.5}}, "inner.steps"), ({"name": 3}, "name"), ({"sizes": "12"}, "sizes"), ({"lam": "a"}, "lam")],
)
def test_wrong_types_name_the_key(data, where):
    with pytest.raises(ConfigError, match=where):
        from_dict(Outer, data)


def test_overrides_and_merge():
    over = parse_overrides(["inner.steps=7", "name=abc", "lam=null"])
    assert over == {"inner": {"steps": 7}, "name": "abc", "lam": None}
    cfg = from_dict(Outer, merge(to_dict(Outer()), over))
    assert cfg.inner.steps == 7 and cfg.inner.rate == 0.1 and cfg.lam is None
    with pytest.raises(ConfigError, match="key=value"):
        parse_overrides(["oops"])


def test_fixed_length_tuples_are_checked_per_position():
    assert from_dict(Outer, {"pair": [3, 4]}).pair == (3, 4.0)
    with pytest.raises(ConfigError, match=r"pair\[0\]"):
        from_dict(Outer, {"pair": [1.5, 4]})
    with pytest.raises(ConfigError, match="expected 2 values"):
        from_dict(Outer, {"pair": [1]})


def test_exponent_without_a_dot_reads_as_a_float(tmp_path):
    # PyYAML (YAML 1.1) reads "1e-3" as a string; a learning rate typed that way must be a number
    assert parse_overrides(["inner.rate=1e-3", "a=-2E+4", "b=1.5", "c=1e3x"]) == {
        "inner": {"rate": 0.001}, "a": -20000.0, "b": 1.5, "c": "1e3x"}
    path = tmp_path / "c.yaml"
    path.write_text("inner:\n  rate: 5e-4\n")
    assert from_dict(Outer, load_yaml(path)).inner.rate == 0.0005


def test_every_paper_config_loads_and_resolves_its_controller():
    """The paper configs name a 64^3 VAE that may not be shipped; their run and controller
    configs must still load (latent size 512, the reference's)."""
    from pathlib import Path

    from eco.run.config import load_run_config, policy_config

    paths = sorted((Path(__file__).resolve().parents[1] / "configs" / "paper").glob("*.yaml"))
    assert len(paths) >= 11
    forms = {}
    for path in paths:
        config = load_run_config(path)
        forms[path.stem] = policy_config(config, 512).mixture_form
    assert forms["upright-moe-whole"] == "whole_action"
    assert {v for k, v in forms.items() if k != "upright-moe-whole"} == {"per_joint"}

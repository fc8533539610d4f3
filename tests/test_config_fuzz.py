"""Bad configs, overrides and input files: each one refused by ``eco run`` with one line
``eco run: error: ...`` naming the key or the file, exit status 2, and nothing written.

Every case runs ``eco.run.__main__.main`` in this process (no interpreter start per case); the
working directory is an empty folder that must stay empty, and ``--out`` names a run directory
inside it that must not appear.
"""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path

import pytest
import torch

from eco.config import ConfigError, load_yaml, parse_overrides
from eco.genome import shipped_checkpoint
from eco.run.__main__ import main as run_main
from eco.run.checks import VOXEL_STEP_BYTES, rollout_bytes
from eco.run.config import DEFAULT_CONFIG, load_run_config

REPO = Path(__file__).resolve().parents[1]
ROOT = REPO
SMOKE = REPO / "configs" / "smoke.yaml"


def refused(tmp_path: Path, capsys, argv: list[str]) -> str:
    """Run ``eco run ARGV --out WORK/run`` in the empty folder WORK; assert exit 2, one stderr line
    in the ``eco run: error:`` form, nothing on stdout and nothing written; return that line."""
    work = tmp_path / "work"
    work.mkdir(exist_ok=True)
    before = os.getcwd()
    os.chdir(work)
    try:
        code = run_main([*argv, "--out", str(work / "run")])
    finally:
        os.chdir(before)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith("eco run: error: "), err
    assert "Traceback" not in err and out == ""
    assert list(work.iterdir()) == [], f"written: {list(work.iterdir())}"
    return lines[0]


OVERRIDE_CASES = [
    # (override, what the one line must name)
    ("episode_seconds=.nan", "episode_seconds = nan is not a finite number"),
    ("episode_seconds=.inf", "episode_seconds = inf is not a finite number"),
    ("episode_seconds=-1", "episode_seconds = -1.0 must be positive"),
    ("voxel_size=0", "voxel_size = 0.0 must be positive"),
    ("voxel_size=-0.01", "voxel_size = -0.01 must be positive"),
    ("voxel_size=.nan", "voxel_size = nan is not a finite"),
    ("evo.sigma0=0", "evo.sigma0 = 0.0 must be positive"),
    ("evo.sigma0=-1", "evo.sigma0 = -1.0 must be positive"),
    ("evo.sigma0=.nan", "evo.sigma0 = nan is not a finite"),
    ("evo.bound_stds=0", "evo.bound_stds"),
    ("sim.youngs_modulus=-1", "sim.youngs_modulus = -1.0 must be positive"),
    ("sim.control_hz=0", "sim.control_hz = 0.0 must be positive"),
    ("sim.dt=0", "sim.dt = 0.0 must be positive"),
    ("sim.dt_safety=3", "sim.dt_safety = 3.0 must be in (0, 1]"),
    ("sim.gravity=.inf", "sim.gravity = inf"),
    ("sim.static_friction=-0.5", "sim.static_friction"),
    ("sim.mass_matrix_interval=0", "sim.mass_matrix_interval = 0 must be at least 1"),
    ("evo.elite_count=-1", "evo.elite_count = -1 must be zero or positive"),
    ("evo.population_size=1", "evo.population_size = 1 must be at least 2"),
    ("evo.population_size=1e9", "evo.population_size: expected an integer"),
    ("torch_threads=-1", "torch_threads = -1 must be zero or positive"),
    ("generations=0", "generations = 0 must be at least 1"),
    ("grid=8", "grid = 8 must be at least 16"),
    ("seed=-3", "seed = -3 must be zero or positive"),
    ("min_valid_fraction=2", "min_valid_fraction = 2.0 must be in [0, 1]"),
    ("record.frame_every=0", "record.frame_every"),
    ("ppo.actor_lr=0", "ppo.actor_lr = 0.0 must be positive"),
    ("ppo.clip_ratio=2", "ppo.clip_ratio = 2.0 must be in (0, 1)"),
    ("ppo.batch_size=0", "ppo.batch_size = 0 must be at least 1"),
    ("device=cpu:abc", "device = 'cpu:abc' is not cpu, cuda or cuda:N"),
    ("device=gpu", "device = 'gpu' is not cpu, cuda or cuda:N"),
    ("device=cuda:x", "device = 'cuda:x'"),
    ("policy.expert.head_widths=[-4]", "head_widths[0] = -4"),
    ("policy.expert.encoder.graph_widths=[32,0]", "graph_widths[1] = 0"),
    ("policy.expert.encoder.graph_widths=[]", "policy.expert.encoder.graph_widths = [] needs at least one layer"),
    ("policy.critic.head_widths=[-1]", "policy.critic.head_widths[0] = -1 must be at least 1"),
    ("policy.expert_count=0", "policy.expert_count = 0 must be at least 1"),
    ("policy.latent_dim=-2", "policy.latent_dim = -2 must be at least 1"),
    ("policy.expert.action_count=9", "policy.expert.action_count = 9 must be 5"),
    ("policy.nonsense=1", "unknown config key policy.nonsense"),
    ("policy_preset=huge", "policy_preset = 'huge' is not one of paper-1, paper-2, paper-4, paper-8, reduced-1"),
    ("policy=3", "policy: expected dict"),
    # keys that finalize derives: refused, naming the key that decides them
    ("sim.terrain=potholes", "sim.terrain = 'potholes' is set, but the key that decides it is task"),
    ("sim.terrain=flat task=potholes", "sim.terrain = 'flat' is set, but the key that decides it is task"),
    ("sim.voxel_size=0.02", "sim.voxel_size = 0.02 is set, but the key that decides it is voxel_size"),
    ("fitness.task=upright", "fitness.task = 'upright' is set, but the key that decides it is task"),
    ("fitness.voxel_size=0.5", "fitness.voxel_size = 0.5 is set, but the key that decides it is voxel_size"),
    ("ppo.seed=3", "ppo.seed = 3 is set, but the key that decides it is seed"),
    ("ppo.seed=0", "ppo.seed = 0 is set, but the key that decides it is seed"),
    # absurd sizes: refused with the estimate
    ("evo.population_size=1000000000", "GiB (1000000004 robots x 40 control steps x 512 voxels x 44 bytes)"),
    ("episode_seconds=1e9", "rollout storage needs about"),
    ("voxel_samples=0", "voxel_samples = 0 must be at least 1"),
    # impossible runs: refused with the estimate that makes them so (the first hung in the build)
    ("sim.youngs_modulus=1e15", "gives a stable substep of 1.05e-08 s, below the shortest substep a run accepts (1e-05 s)"),
    ("sim.dt=1e-7", "sim.dt = 1e-07 s, below the shortest substep a run accepts"),
    ("sim.dt_safety=1e-6", "gives a stable substep of"),
    ("evo.elite_count=100", "evo.elite_count = 100 is more than evo.population_size = 16"),
    # malformed overrides
    ("evo.sigma0=[1", "override 'evo.sigma0=[1': not valid YAML"),
    ("evo.sigma0=!!python/object:os.system x", "not valid YAML"),
    ("a..b=1", "has an empty part"),
    ("=3", "has an empty part"),
    ("evo", "is not of the form key=value"),
    ("evo=3 evo.sigma0=1", "evo was set to a value by an earlier override"),
    ("evo.sigma0=1 evo=3", "evo already has keys set by an earlier override"),
    ("evo=3", "evo: expected a mapping for LatentSearchConfig"),
    ("evo.sigma0=abc", "evo.sigma0: expected a number"),
    ("generations=true", "generations: expected an integer"),
    ("task=moon", "task: unknown task 'moon'; registered tasks: demo, flat, potholes, upright"),
    ("unknown_key=1", "unknown config key unknown_key"),
    ("vae_checkpoint=/nonexistent/vae.pt", "VAE checkpoint /nonexistent/vae.pt does not exist"),
    ("demo.pretrained_expert=/nonexistent/e.pt", "expert file /nonexistent/e.pt does not exist"),
    ("demo.predesign=true", "demo.predesign = true but demo.name is not set"),
]


@pytest.mark.parametrize("items, expected", OVERRIDE_CASES, ids=[c[0] for c in OVERRIDE_CASES])
def test_bad_override_is_one_line_exit_2_nothing_written(tmp_path, capsys, items, expected):
    line = refused(tmp_path, capsys, ["--config", str(DEFAULT_CONFIG), *items.split(" ")])
    assert expected in line, line


def test_set_alias_and_cli_flags_are_checked_the_same_way(tmp_path, capsys):
    assert "evo.sigma0 = 0.0 must be positive" in refused(tmp_path, capsys, ["--set", "evo.sigma0=0"])
    assert "voxel_size = 0.0" in refused(tmp_path, capsys, ["generations=2", "--set", "grid=16", "voxel_size=0"])
    with pytest.raises(SystemExit) as exit_:
        run_main(["--device", "cpu:abc"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("eco run: error: argument --device: 'cpu:abc' is not cpu, cuda or cuda:N"), err


def _write(path: Path, data: bytes | str) -> Path:
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


FILE_CASES = [
    # (file name, contents, what the line must say after the file's path)
    ("syntax.yaml", "evo: [1, 2\n", "not valid YAML: line 2, column 1"),
    ("tabs.yaml", "evo:\n\tsigma0: 1\n", "not valid YAML: line 2, column 1: found character '\\t'"),
    ("nul.yaml", "generations: 2\x00\n", "holds a NUL byte"),
    ("tag.yaml", "generations: !!python/object/apply:os.system ['true']\n", "not valid YAML"),
    ("unknown-tag.yaml", "generations: !mytag 3\n", "could not determine a constructor for the tag '!mytag'"),
    ("deep-flow.yaml", "a: " + "[" * 20000 + "]" * 20000 + "\n", "nested more than 64 levels deep"),
    ("deep-block.yaml", "".join("  " * i + f"k{i}:\n" for i in range(200)) + "  " * 200 + "x: 1\n", "nested more than 64 levels"),
    ("binary.yaml", bytes(range(256)) * 4, "holds a NUL byte"),
    ("png.yaml", b"\x89PNG\r\n\x1a\n" + bytes([200, 201, 202]) * 10, "is not UTF-8 text (byte 0 is 0x89)"),
    ("utf16.yaml", "generations: 2\n".encode("utf-16"), "is UTF-16 text; save it as UTF-8"),
    ("duplicate.yaml", "generations: 2\ngrid: 16\ngenerations: 3\n", "found duplicate key 'generations' (first at line 1)"),
    ("duplicate-nested.yaml", "evo:\n  sigma0: 1\n  sigma0: 2\n", "found duplicate key 'sigma0'"),
    ("list.yaml", "- generations: 2\n", "must hold a mapping at the top level, not list"),
    ("scalar.yaml", "3\n", "must hold a mapping at the top level, not int"),
    ("unknown.yaml", "generatoins: 2\n", "unknown config key generatoins"),
    ("wrong-type.yaml", "evo:\n  population_size: many\n", "evo.population_size: expected an integer"),
    ("derived.yaml", "task: potholes\nsim:\n  terrain: flat\n", "key that decides it is task"),
    ("range.yaml", "sim:\n  youngs_modulus: -1\n", "sim.youngs_modulus = -1.0 must be positive"),
    ("nan.yaml", "episode_seconds: .nan\n", "episode_seconds = nan"),
]


@pytest.mark.parametrize("name, contents, expected", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_bad_config_file_is_one_line_naming_the_file(tmp_path, capsys, name, contents, expected):
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    path = _write(inputs / name, contents)
    line = refused(tmp_path, capsys, ["--config", str(path)])
    assert expected in line, line
    if "config key" not in expected and " = " not in expected and "decides" not in expected and "expected" not in expected:
        assert f"config file {path}" in line, line


def test_directory_and_missing_config_file(tmp_path, capsys):
    assert f"config file {tmp_path} is a directory" in refused(tmp_path, capsys, ["--config", str(tmp_path)])
    assert "does not exist" in refused(tmp_path, capsys, ["--config", str(tmp_path / "nope.yaml")])


def test_empty_file_is_the_defaults_and_good_configs_still_load(tmp_path):
    assert load_yaml(_write(tmp_path / "empty.yaml", "")) == {}
    assert load_yaml(_write(tmp_path / "bom.yaml", "\ufeffgenerations: 2\n")) == {"generations": 2}
    for path in sorted((REPO / "configs").rglob("*.yaml")):
        if "sweeps" in path.parts or "vae" in path.parts:
            continue
        if "pretrain" in path.parts:  # pretraining configs (python -m eco.run.pretrain)
            from eco.run.pretrain.config import load_pretrain_config

            load_pretrain_config(path)
            continue
        config = load_run_config(path)  # the shipped configs pass every check
        assert config.sim.voxel_size == config.voxel_size == config.fitness.voxel_size, path


def test_override_parser_unit_cases():
    assert parse_overrides(["a.b=1", "a.c=2"]) == {"a": {"b": 1, "c": 2}}
    with pytest.raises(ConfigError, match="empty part"):
        parse_overrides(["a.=1"])


# ---- bad VAE and expert files --------------------------------------------------------------------

def _vae_cases(folder: Path) -> list[tuple[Path, str]]:
    import hashlib

    from eco import statefile
    from eco.genome.checkpoint import FORMAT, MAGIC_V1

    shipped = shipped_checkpoint(16).read_bytes()

    def framed(payload: object) -> bytes:
        """A sealed eco.statefile of the VAE format (its digest matches) holding ``payload``."""
        return statefile.dumps(payload, FORMAT)

    def version_1(raw: bytes) -> bytes:
        """A version-1 VAE file (its digest matches): ``raw`` is never unpickled."""
        return MAGIC_V1 + hashlib.sha256(raw).digest() + raw

    folder.mkdir()
    cases = [
        (_write(folder / "truncated.pt", shipped[: len(shipped) // 2]), "is corrupted or truncated"),
        (_write(folder / "short.pt", shipped[:20]), "is not an eco VAE checkpoint"),
        (_write(folder / "garbage.pt", b"not a checkpoint at all"), "is not an eco VAE checkpoint"),
        (_write(folder / "foreign-pickle.pt", version_1(pickle.dumps({"x": Path("foreign")}))), "eco upgrade"),
        (_write(folder / "missing-keys.pt", framed({})), "lacks config and state_dict"),
        (_write(folder / "other-format.pt", statefile.dumps({"a": 1}, "something/9")), f"expected {FORMAT!r}"),
        (_write(folder / "bad-config.pt", framed({"config": {"nonsense": 1}, "state_dict": {}})), "unreadable config"),
    ]
    # sealed (the digest matches) but holding the wrong kinds of values: ints for weights
    # ('int' object has no attribute 'is_floating_point'), NaN weights, a step that is text
    from eco.genome.checkpoint import read_checkpoint

    payload = read_checkpoint(shipped_checkpoint(16))
    ints = {**payload, "state_dict": {k: 3 for k in payload["state_dict"]}}
    nan = {**payload, "state_dict": dict(payload["state_dict"])}
    first = next(k for k, v in nan["state_dict"].items() if v.is_floating_point())
    nan["state_dict"][first] = torch.full_like(nan["state_dict"][first], float("nan"))
    old = io.BytesIO()
    torch.save({"format": "eco.genome.vae/1", **payload}, old)
    cases += [
        (_write(folder / "int-weights.pt", framed(ints)), "is a int, not a tensor"),
        (_write(folder / "nan-weights.pt", framed(nan)), "holds NaN or infinite values"),
        (_write(folder / "text-step.pt", framed({**payload, "step": "ten"})), "its step is 'ten', not an integer"),
        (_write(folder / "version-1.pt", version_1(old.getvalue())), "is a version-1 file"),
    ]
    directory = folder / "a-directory.pt"
    directory.mkdir()
    cases.append((directory, "is a directory"))
    return cases


@pytest.mark.fault("damaged-expert")
def test_a_pretrained_expert_with_nan_weights_is_one_line(tmp_path, capsys):
    from eco.genome import load_vae, shipped_checkpoint
    from eco.policy import GraphTransformerExpert
    from eco.run.config import load_run_config, policy_config

    config = load_run_config(SMOKE)
    latent = int(load_vae(shipped_checkpoint(16)).latent_mean.shape[0])
    expert = GraphTransformerExpert(policy_config(config, latent).expert)
    with torch.no_grad():
        next(p for p in expert.parameters() if p.numel() > 1).view(-1)[0] = float("nan")
    path = tmp_path / "nan-expert.pt"
    expert.save(path)
    line = refused(tmp_path, capsys, ["--config", str(SMOKE), f"demo.pretrained_expert={path}"])
    assert "holds NaN or infinite values" in line and str(path) in line, line


def test_genome_train_init_from_a_file_without_weights_is_one_line_and_writes_nothing(tmp_path, capsys, faults):
    from eco.genome.train import main as train_main

    for path, expected in _vae_cases(tmp_path / "vae"):
        if path.is_dir():
            continue
        with faults.case("damaged-vae", f"eco genome train --init {path.name}"):
            out = tmp_path / "never"
            capsys.readouterr()
            code = train_main(["--config", str(ROOT / "configs" / "vae" / "grid16.yaml"), "--init", str(path),
                               "--out", str(out), "train.steps=1"])
            err = capsys.readouterr().err.strip()
            assert code == 2 and len(err.splitlines()) == 1 and err.startswith("eco genome train: error:"), (path.name, err)
            assert expected in err and str(path) in err, (path.name, err)
            assert not out.exists(), path.name


def test_bad_vae_files_are_one_line_naming_the_file(tmp_path, capsys, faults):
    for path, expected in _vae_cases(tmp_path / "vae"):
        with faults.case("damaged-vae", f"eco run vae_checkpoint={path.name}"):
            line = refused(tmp_path, capsys, ["--config", str(SMOKE), f"vae_checkpoint={path}"])
            assert expected in line and str(path) in line, (path.name, line)


def test_bad_expert_files_are_one_line_naming_the_file(tmp_path, capsys, faults):
    from eco import statefile
    from eco.policy import GraphTransformerExpert, PolicyConfig
    from eco.policy.expert import EXPERT_FILE_FORMAT

    folder = tmp_path / "experts"
    folder.mkdir()
    good = folder / "good.pt"
    GraphTransformerExpert(PolicyConfig.tiny(expert_count=1, latent_dim=4).expert).save(good)
    old = io.BytesIO()
    torch.save(GraphTransformerExpert(PolicyConfig.tiny(expert_count=1, latent_dim=4).expert).checkpoint(), old)
    cases = [
        (_write(folder / "truncated.pt", good.read_bytes()[:100]), "cannot be read as an expert checkpoint"),
        (_write(folder / "foreign.pt", pickle.dumps({"x": Path("foreign")})), "older torch expert file"),
        (_write(folder / "torch.pt", old.getvalue()), "eco upgrade"),
        (_write(folder / "text.pt", "hello\n"), "cannot be read as an expert checkpoint"),
        (_write(folder / "other-format.pt", statefile.dumps({"a": 1}, "eco.run.checkpoint/2")), f"expected {EXPERT_FILE_FORMAT!r}"),
        (_write(folder / "not-an-expert.pt", statefile.dumps({"a": 1, "b": "text"}, EXPERT_FILE_FORMAT)), "not an expert checkpoint"),
        (folder, "is a directory"),
    ]
    for path, expected in cases:
        with faults.case("damaged-expert", path.name):
            line = refused(tmp_path, capsys, ["--config", str(SMOKE), f"demo.pretrained_expert={path}"])
            assert expected in line and str(path) in line, (path.name, line)


def test_genome_tools_on_a_truncated_checkpoint_print_one_line(tmp_path, capsys):
    """``eco genome evaluate`` / ``export`` (``eco genome evaluate`` ...) on a truncated
    file: one line, exit 2, no traceback, no output file."""
    from eco.cli import main as eco_main
    from eco.genome.evaluate import main as evaluate_main

    shipped = shipped_checkpoint(16).read_bytes()
    bad = _write(tmp_path / "bad.pt", shipped[:1000])
    for name, call in (("genome evaluate", lambda: evaluate_main([str(bad), "--count", "2", "--json", str(tmp_path / "m.json")])),
                       ("genome export", lambda: eco_main(["genome", "export", str(bad), str(tmp_path / "out.pt")]))):
        code = call()
        out, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert code == 2 and out == "", (name, err)
        assert len(lines) == 1 and lines[0].startswith(f"eco {name}: error: VAE checkpoint {bad} is corrupted or truncated"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.pt"]


# ---- what a run directory says -------------------------------------------------------------------

def test_resolved_controller_config_is_in_the_config():
    """The controller config (preset plus overrides) is part of the resolved config, and reading it
    back resolves to the same controller and the same config."""
    from eco.config import to_dict
    from eco.policy import PolicyConfig
    from eco.run.config import config_from_dict, policy_config

    config = load_run_config(SMOKE)
    expected = to_dict(PolicyConfig.tiny(expert_count=4, latent_dim=8, voxel_pooling="sparse", width=32))
    expected["expert"]["head_widths"] = [16]  # the smoke config's override
    expected.pop("latent_dim")
    assert config.policy == expected
    again = config_from_dict(to_dict(config))
    assert again == config and policy_config(again, 8) == policy_config(config, 8)
    assert policy_config(config, 8).expert.head_widths == (16,)


def test_memory_estimate_is_the_product_it_states():
    config = load_run_config(DEFAULT_CONFIG)
    # 16 + 4 robots, 4 s at 10 Hz = 40 steps, 512 sampled voxels, 44 bytes each
    assert rollout_bytes(config) == 20 * 40 * 512 * VOXEL_STEP_BYTES == 20 * 40 * 512 * 44


def test_a_pretraining_with_an_impossible_substep_is_refused_with_the_estimate():
    from eco.run.pretrain.config import load_pretrain_config

    with pytest.raises(ConfigError, match=r"sim.youngs_modulus = 1e\+15 Pa .* gives a stable substep of .* below the shortest"):
        load_pretrain_config(None, {"sim": {"youngs_modulus": 1e15}})
    load_pretrain_config(None, {"sim": {"youngs_modulus": 1e6}})  # a stiff but possible material

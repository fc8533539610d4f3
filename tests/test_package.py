"""Packaging and layering: what the README's install gives, and imports flow one way."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Modules a layer must not pull in (architecture.md, "Data flows one way").
FORBIDDEN = {
    "eco.morph": ["warp", "torch", "newton", "eco.genome", "eco.sim", "eco.policy", "eco.rl", "eco.evo"],
    "eco.config": ["warp", "torch", "numpy", "eco.morph"],
    # reading, checking or showing a config does not start the physics (eco.sim's names load lazily)
    "eco.run.config": ["warp", "newton", "eco.sim.simulation"],
    "eco.run.pretrain.config": ["warp", "newton", "eco.sim.simulation"],
}


def modules_after_import(module: str) -> set[str]:
    code = f"import json, sys; import {module}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    return set(json.loads(out.stdout))


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_lower_layers_do_not_import_higher_ones(layer):
    loaded = modules_after_import(layer)
    for name in FORBIDDEN[layer]:
        assert not any(m == name or m.startswith(name + ".") for m in loaded), f"{layer} imports {name}"


def test_main_job_command_answers_help():
    """The main job's entry point imports and parses (tests/test_run.py runs it end to end)."""
    out = subprocess.run([sys.executable, "-m", "eco.run", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "--resume" in out.stdout and "key=value" in out.stdout


@pytest.mark.slow
def test_wheel_install_runs_eco_outside_the_checkout(tmp_path):
    """A wheel (non-editable) installed into a fresh venv, with this environment's packages as its
    dependencies (offline: --no-deps --no-index): the package's own modules (``eco.kernels`` and
    ``eco.viewer`` included) are imported from the install, and the ``eco`` console command finds the
    embedded default config and the shipped VAE from the package, in a folder that is not the
    checkout. (One build and one install serve every check: a second install into another venv
    would repeat the same build.)"""
    import shutil
    import sysconfig

    # setuptools writes build/ and eco.egg-info/ beside the sources: build from a copy in tmp_path
    # (what the wheel packs: pyproject.toml, README.md and the package folders; the symlinks
    # eco/kernels, eco/viewer and eco/configs copied as symlinks)
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    for name in ("eco", "kernels", "viewer", "configs"):
        shutil.copytree(ROOT / name, source / name, symlinks=True,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    # pip offline, without its cache and version check (nothing written outside tmp_path)
    pip_env = {**os.environ, "PIP_NO_CACHE_DIR": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
                            "-w", str(wheels), str(source)], capture_output=True, text=True, timeout=600, env=pip_env)
    assert build.returncode == 0, build.stderr[-2000:]
    wheel = next(wheels.glob("eco-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    # the dependencies: this environment's site-packages, after the venv's own (the wheel's eco wins)
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index",
                              str(wheel)], capture_output=True, text=True, timeout=600, env=pip_env)
    assert install.returncode == 0, install.stderr[-2000:]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    eco = str(venv / "bin" / "eco")

    def eco_run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
        return subprocess.run([eco, *args], capture_output=True, text=True, cwd=elsewhere, env=env, timeout=timeout)

    code = ("import eco, eco.kernels, eco.viewer, eco.run.config as c; "
            "print(eco.__file__); print(eco.kernels.__file__); print(eco.viewer.__file__); print(c.DEFAULT_CONFIG)")
    where = subprocess.run([str(python), "-c", code], capture_output=True, text=True, cwd=elsewhere, env=env)
    assert where.returncode == 0, where.stderr[-2000:]
    *modules, default = where.stdout.split()
    for line in modules:
        assert line.startswith(site), f"{line} was not imported from the installed package"
    assert default.startswith(site) and default.endswith("eco/configs/default.yaml"), where
    shown = eco_run("run", "--device", "cpu", "--show-config")
    assert shown.returncode == 0, shown.stderr
    assert "generations: int = 10  (this config: 15)" in shown.stdout  # the embedded default's value
    paper = eco_run("run", "--config", "configs/paper/flat-moe.yaml", "--show-config")  # a shipped config by its checkout path
    assert paper.returncode == 0 and "policy_preset: str = small-4  (this config: paper-4)" in paper.stdout, paper.stderr
    run = eco_run("run", "--device", "cpu", "--out", "run", "generations=1", "episode_seconds=0.3", "evo.population_size=2",
                  "evo.elite_count=0", "voxel_samples=32", "ppo.learning_epochs=1", "ppo.batch_size=4", "ppo.steps_per_epoch=1",
                  timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (elsewhere / "run" / "config.yaml").is_file() and "eco view run" in run.stdout
    bad = eco_run("run", "--device", "cpu", "evo.sigma0=0")
    assert bad.returncode == 2 and bad.stderr.strip() == "eco run: error: evo.sigma0 = 0.0 must be positive"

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


def test_install_from_the_repository_provides_kernels_and_viewer(tmp_path):
    """A plain (non-editable) install into a fresh venv imports eco.kernels and eco.viewer."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    if not (venv / "bin" / "pip").exists():
        pytest.skip("this Python's venv has no pip")
    # --no-deps: the point is where the package's own modules land, not its dependencies
    build = subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", str(ROOT)],
        capture_output=True,
        text=True,
    )
    if build.returncode != 0 and "setuptools" in (build.stderr + build.stdout):
        build = subprocess.run(
            [str(python), "-m", "pip", "install", "-q", "--no-deps", str(ROOT)], capture_output=True, text=True
        )
    assert build.returncode == 0, build.stderr[-2000:]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = "import eco, eco.kernels, eco.viewer; print(eco.kernels.__file__); print(eco.viewer.__file__)"
    out = subprocess.run([str(python), "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    for line in out.stdout.split():
        assert str(venv) in line, f"{line} was not imported from the installed package"


def test_main_job_command_answers_help():
    """The main job's entry point imports and parses (tests/test_run.py runs it end to end)."""
    out = subprocess.run([sys.executable, "-m", "eco.run", "--help"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "--resume" in out.stdout and "key=value" in out.stdout

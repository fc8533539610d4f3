"""The ``eco`` command: every subcommand answers ``--help`` (with its defaults), follows one
convention for devices, overrides and errors, and the package spellings ``python -m eco.<package>``
keep working. The entry points are the ``eco`` subcommands: at most ``MAX_MAIN_MODULES`` modules
carry a ``__main__`` block.

Help is asked in this process (``eco.cli.main``), except for the ``python -m`` spellings, which
must work as modules.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from eco import cli

ROOT = Path(__file__).resolve().parents[1]

#: eco subcommand (argv) -> a phrase its help must show.
HELP = {
    ("run",): "--show-config",
    ("view",): "--screenshot",
    ("export",): "--format",
    ("sweep",): "--dry-run",
    ("analysis",): "--resamples",
    ("analysis", "claims"): "--update",
    ("analysis", "compact"): "--finished-only",
    ("analysis", "pretrain"): "--copy-to",
    ("bench", "morph"): "--grids",
    ("bench", "sim"): "--robots",
    ("bench", "policy"): "--voxels",
    ("bench", "vae"): "--seconds",
    ("bench", "census"): "--designs",
    ("bench", "generation"): "--synthetic-designs",
    ("genome", "train"): "--max-minutes",
    ("genome", "export"): "--fp32",
    ("genome", "evaluate"): "--random-count",
    ("genome", "usage"): "--write-sidecar",
    ("genome", "probe"): "--designs",
    ("pretrain",): "--show-config",
    ("pretrain", "walk"): "--demo",
    ("sizes",): "--reduced",
    ("toy",): "updates",
    ("upgrade",): "--trust",
}

#: The most modules under eco/ (kernels/ and viewer/ included: eco.kernels, eco.viewer) with a
#: ``if __name__ == "__main__"`` block: ``eco.cli``, the package ``__main__`` of each command
#: (``python -m eco.run``, ...), ``eco.view``/``eco.export`` and ``eco.sweep.child`` (what a sweep spawns).
MAX_MAIN_MODULES = 12

#: eco subcommands that compute nothing on a device (files, statistics in numpy, parameter counts)
#: or only on the CPU by design; every other one takes ``--device``.
NO_DEVICE = {
    ("view",): "serves a page of a run directory",
    ("export",): "writes a design's meshes or USD stage",
    ("analysis",): "statistics and figures in numpy/matplotlib",
    ("analysis", "claims"): "statistics in numpy",
    ("analysis", "compact"): "copies files",
    ("analysis", "pretrain"): "reads validations",
    ("bench", "morph"): "the numpy-only generator and compiler",
    ("genome", "probe"): "a CPU capacity probe",
    ("sizes",): "counts parameters",
    ("toy",): "a CPU smoke test of learning",
    ("upgrade",): "converts files",
}


#: eco commands that are only a list of subcommands (no options of their own)
GROUPS = ("bench", "genome")


def tools(name: str) -> list[str]:
    """The subcommands of ``eco <name>``: its module's ``TOOLS`` (or ``BENCHMARKS``)."""
    mod = importlib.import_module(cli.COMMANDS[name][0])
    return [*getattr(mod, "TOOLS", {}), *getattr(mod, "BENCHMARKS", {})]


def subcommands() -> list[tuple[str, ...]]:
    """Every ``eco`` command that has options, nested ones included."""
    return [argv for name in cli.COMMANDS for argv in ([] if name in GROUPS else [(name,)]) + [(name, t) for t in tools(name)]]


def _help(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as done:
        cli.main([*argv, "--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("argv", sorted(HELP), ids=[" ".join(a) for a in sorted(HELP)])
def test_every_subcommand_answers_help_with_its_defaults(capsys, argv):
    text = _help(capsys, list(argv))
    assert text.startswith(f"usage: eco {' '.join(argv)}"), text[:200]
    assert HELP[argv] in text
    if "--device" in text:
        assert "cpu|cuda|cuda:N" in text
    if any(part in text for part in ("--rank", "--port", "--count", "--robots", "--resamples")):
        assert "(default: " in text  # argparse's defaults, shown


def test_every_subcommand_has_a_help_check():
    assert sorted(subcommands()) == sorted(HELP)


@pytest.mark.parametrize("argv", subcommands(), ids=" ".join)
def test_every_subcommand_that_computes_takes_device(capsys, argv):
    text = _help(capsys, list(argv))
    if argv in NO_DEVICE:
        return
    assert "--device" in text and "cpu|cuda|cuda:N" in text, f"eco {' '.join(argv)} has no --device"


def test_at_most_twelve_modules_carry_a_main_block():
    block = re.compile(r"^if __name__ == [\"']__main__[\"']:", re.M)
    files = {p.resolve() for top in ("eco", "kernels", "viewer") for p in (ROOT / top).rglob("*.py")}
    mains = sorted(str(p.relative_to(ROOT)) for p in files if block.search(p.read_text()))
    assert len(mains) <= MAX_MAIN_MODULES, mains
    assert "eco/cli.py" in mains and "eco/run/__main__.py" in mains


def test_the_command_list_names_every_subcommand(capsys):
    assert cli.main([]) == 2
    listing = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert f"\n  {name} " in listing
    for group in GROUPS:
        assert cli.main([group, "--help"]) == 0
        listing = capsys.readouterr().out
        assert all(f"\n  {tool} " in listing for tool in tools(group)), listing
    assert cli.main(["genome"]) == 2 and "train" in capsys.readouterr().out
    assert cli.main(["nope"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("eco: error: unknown command 'nope'")


def test_run_show_config_prints_every_key_with_type_default_and_doc(capsys):
    from eco.config import describe
    from eco.policy import PolicyConfig
    from eco.run.__main__ import main
    from eco.run.config import RunConfig

    assert main(["--show-config", "evo.sigma0=0.5"]) == 0
    text = capsys.readouterr().out
    keys = [r[0] for r in describe(RunConfig) if r[0] != "policy"] + [f"policy.{r[0]}" for r in describe(PolicyConfig)]
    lines = {line.split(":")[0]: line for line in text.splitlines() if not line.startswith(" ")}
    assert sorted(lines) == sorted(keys)
    assert lines["evo.sigma0"] == "evo.sigma0: float = 1.0  (this config: 0.5)"
    assert lines["sim.terrain"] == "sim.terrain: flat | potholes | none = flat"
    assert lines["sim.dt"] == "sim.dt: float | None = null"
    assert "    Initial step size, in units of the per-dimension latent std." in text


@pytest.mark.parametrize("text, ok", [("cpu", True), ("cuda", True), ("cuda:3", True), ("cpu:abc", False),
                                       ("gpu", False), ("cuda:", False), ("CUDA", False)])
def test_device_argument(text, ok):
    if ok:
        assert cli.device(text) == text
    else:
        with pytest.raises(argparse.ArgumentTypeError, match="is not cpu, cuda or cuda:N"):
            cli.device(text)


def test_set_is_an_alias_of_positional_overrides():
    p = cli.parser("x", "test")
    cli.add_overrides(p)
    args = p.parse_args(["a=1", "--set", "b=2", "c=3", "--set", "d=4"])
    assert cli.overrides(args) == ["a=1", "b=2", "c=3", "d=4"]


def test_errors_are_one_line_in_the_eco_command_form(capsys):
    assert cli.guarded("run", lambda: (_ for _ in ()).throw(ValueError("bad\nthing"))) == 2
    assert capsys.readouterr().err == "eco run: error: bad thing\n"
    assert cli.guarded("x", lambda: {}["key"]) == 2
    assert capsys.readouterr().err == "eco x: error: missing key 'key'\n"


@pytest.mark.parametrize("module, phrase", [
    ("eco.cli toy", "updates"), ("eco.cli sizes", "--reduced"), ("eco.cli", "commands:"), ("eco.run", "--show-config"),
    ("eco.sweep", "--dry-run"), ("eco.analysis", "--resamples"), ("eco.analysis claims", "--update"),
    ("eco.bench sim", "--robots"), ("eco.genome train", "--max-minutes"), ("eco.run.pretrain", "--resume"),
    ("eco.run.pretrain walk", "--demo"), ("eco.view", "--port"), ("eco.export", "--format")])
def test_python_m_spellings_still_work(module, phrase):
    """``python -m eco.<package> [<subcommand>] --help`` prints the help and does none of the command's
    work (``eco sizes --help`` prints no size table)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", *module.split(), "--help"], capture_output=True, text=True, cwd=ROOT,
                         env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-1000:]
    assert phrase in out.stdout and "Traceback" not in out.stderr
    assert "largest deviation" not in out.stdout  # sizes did not run its table

"""The ``eco`` command: every subcommand answers ``--help`` (with its defaults), follows one
convention for devices, overrides and errors, and ``python -m eco.<x>`` keeps working.

Help is asked in this process (``eco.cli.main``), except for a few ``python -m`` spellings that
must work as modules (the two that were broken among them).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from eco import cli

ROOT = Path(__file__).resolve().parents[1]

#: eco subcommand (argv) -> a phrase its help must show.
HELP = {
    ("run",): "--show-config",
    ("view",): "--port",
    ("export",): "--format",
    ("sweep",): "--dry-run",
    ("analysis",): "--resamples",
    ("bench", "morph"): "--grids",
    ("bench", "sim"): "--robots",
    ("bench", "policy"): "--voxels",
    ("bench", "vae"): "--seconds",
    ("bench", "census"): "--designs",
    ("genome", "train"): "--max-minutes",
    ("genome", "export"): "--fp32",
    ("genome", "evaluate"): "--random-count",
    ("genome", "usage"): "--write-sidecar",
    ("pretrain",): "--resume",
    ("sizes",): "--reduced",
    ("toy",): "updates",
}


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


def test_the_command_list_names_every_subcommand(capsys):
    assert cli.main([]) == 2
    listing = capsys.readouterr().out
    for name in ("run", "view", "export", "sweep", "analysis", "bench", "genome", "pretrain", "sizes"):
        assert f"\n  {name} " in listing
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


@pytest.mark.parametrize("module, phrase", [("eco.rl.toy", "updates"), ("eco.policy.sizes", "--reduced"),
                                            ("eco.run", "--show-config"), ("eco.cli", "commands:")])
def test_python_m_spellings_still_work(module, phrase):
    """``python -m eco.rl.toy --help`` crashed and ``python -m eco.policy.sizes --help`` ignored the
    flag (it printed the size table); both answer help now, as do ``python -m eco.run``/``eco.cli``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-1000:]
    assert phrase in out.stdout and "Traceback" not in out.stderr
    assert "largest deviation" not in out.stdout  # sizes did not run its table

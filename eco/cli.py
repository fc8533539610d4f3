"""The command-line convention every ``eco`` command follows, and the ``eco`` console command.

``eco <command> [options]`` dispatches to the command's ``main(argv)`` (``COMMANDS``); a command
with subcommands (``eco genome train``, ``eco analysis claims``, ``eco bench sim``, ``eco pretrain
walk``) dispatches once more. The commands of a package are also ``python -m eco.<package>``
(``python -m eco.run``, ``eco.sweep``, ``eco.analysis``, ``eco.bench``, ``eco.genome``,
``eco.run.pretrain``, ``eco.view``, ``eco.export``); ``python -m eco.cli <command>`` is ``eco
<command>`` in a source checkout. One convention for all of them:

- ``--device cpu|cuda|cuda:N`` (``add_device``), ``--threads N`` torch CPU threads
  (``add_threads``), ``--resume DIR``;
- ``key=value`` config overrides as positional arguments, ``--set key=value`` an alias
  (``add_overrides``, ``overrides``);
- defaults shown in ``--help`` (``parser``);
- a refused input is one line ``eco <command>: error: ...`` on stderr and exit status 2
  (``fail``, ``guarded``), never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Callable

from eco.config import DEVICE_PATTERN

#: ``eco`` subcommand -> (module whose ``main(argv)`` runs it, one line of what it does).
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("eco.run.__main__", "evolve robots while PPO trains the mixture-of-experts controller"),
    "view": ("eco.viewer.view_cli", "serve the web viewer of a run directory"),
    "export": ("eco.viewer.export_cli", "write one design of a run as USD, glTF (glb), OBJ or STL"),
    "sweep": ("eco.sweep.__main__", "every condition x seed of a sweep file, each a run directory"),
    "analysis": ("eco.analysis.__main__", "the paper's figures and report.md from sweep trials"),
    "bench": ("eco.bench.__main__", "run one benchmark and print its figures"),
    "genome": ("eco.genome.__main__", "the VAE genome: train, export, evaluate a checkpoint or measure its latent usage"),
    "pretrain": ("eco.run.pretrain.__main__", "pretrain an expert on a demo body (evo by demo)"),
    "sizes": ("eco.policy.sizes", "parameter counts of the paper's controllers (Table 3)"),
    "toy": ("eco.rl.toy", "PPO on the mixture on a toy task (a smoke test of learning)"),
    "upgrade": ("eco.run.upgrade", "convert a run checkpoint, expert file or VAE checkpoint of an older eco (a pickle)"),
}


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Keeps the description's line breaks and appends ``(default: ...)`` to every option's help
    (not to an option whose default is None or empty: its help says what leaving it out means)."""

    def _get_help_string(self, action):
        if action.default is None or action.default == [] or action.default is False:
            return action.help
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose options all show their default in ``--help``, even those
    declared without a help text (argparse shows defaults only after a help text)."""

    def add_argument(self, *args, **kwargs):
        if kwargs.get("help") is None and args and str(args[0]).startswith("-"):
            kwargs["help"] = "(default: %(default)s)"
        return super().add_argument(*args, **kwargs)


def parser(command: str, description: str, epilog: str | None = None) -> argparse.ArgumentParser:
    """The parser of ``eco <command>``: its usage and errors say ``eco <command>``, defaults shown."""
    return Parser(prog=f"eco {command}", description=description, epilog=epilog, formatter_class=HelpFormatter)


def device(text: str) -> str:
    """argparse type of ``--device``: ``cpu``, ``cuda`` or ``cuda:N``."""
    if not DEVICE_PATTERN.match(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not cpu, cuda or cuda:N (N a GPU index, e.g. cuda:0)")
    return text


def add_device(p: argparse.ArgumentParser, default: str | None = "cpu", what: str = "where to compute") -> None:
    shown = "the config's" if default is None else default
    p.add_argument("--device", type=device, default=default, metavar="cpu|cuda|cuda:N",
                   help=f"{what}" + ("" if default is not None else f" (None: {shown})"))


def threads(text: str) -> int:
    """argparse type of ``--threads``: a positive integer."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def add_threads(p: argparse.ArgumentParser, default: int | None = None) -> None:
    p.add_argument("--threads", type=threads, default=default, metavar="N",
                   help="torch CPU threads (None: torch's choice)" if default is None else "torch CPU threads")


def add_overrides(p: argparse.ArgumentParser, example: str = "evo.population_size=8") -> None:
    """``key=value`` overrides as positional arguments, and ``--set key=value`` (repeatable) as an alias."""
    p.add_argument("overrides", nargs="*", metavar="key=value", help=f"config overrides, e.g. {example}")
    p.add_argument("--set", dest="set_overrides", action="append", nargs="+", default=[], metavar="key=value",
                   help="config overrides (an alias of the positional key=value)")


def overrides(args: argparse.Namespace) -> list[str]:
    """The ``key=value`` items of ``add_overrides``'s two spellings, positional first."""
    return list(args.overrides) + [item for group in args.set_overrides for item in group]


def add_show_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--show-config", action="store_true",
                   help="print every config key (type, default, this config's value, docstring) and exit")


def config_listing(rows: list[tuple[str, str, str, str]], config) -> str:
    """``--show-config``'s text: one line ``key: type = default`` per row of ``eco.config.describe``
    (with ``(this config: value)`` where ``config``'s value differs), its docstring indented below."""
    from eco.config import to_dict

    values = dict(_flat(to_dict(config)))
    lines = []
    for key, kind, default, doc in rows:
        value = values.get(key)
        shown = f"  (this config: {value})" if value is not None and str(value) != default and key in values else ""
        lines.append(f"{key}: {kind} = {default}{shown}")
        if doc:
            lines.append(f"    {doc}")
    return "\n".join(lines)


def _flat(data, prefix=""):
    for key, value in data.items():
        if isinstance(value, dict):
            yield from _flat(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", "null" if value is None else str(value)


def fail(command: str, message: object) -> int:
    """Print ``eco <command>: error: <message>`` (its first line) on stderr; returns 2."""
    text = " ".join(str(message).split()) or type(message).__name__
    print(f"eco {command}: error: {text}", file=sys.stderr, flush=True)
    return 2


def refusals() -> tuple[type[BaseException], ...]:
    """The exceptions that mean "bad input" (printed as one line, exit 2)."""
    import yaml

    from eco.config import ConfigError

    # TypeError: a damaged file holding a value of the wrong kind (a JSON list where a record belongs)
    return (ConfigError, ValueError, OSError, KeyError, EOFError, TypeError, yaml.YAMLError)


def guarded(command: str, body: Callable[[], int]) -> int:
    """``body()``, a refused input (``refusals``) turned into ``fail``'s one line and exit 2."""
    try:
        return int(body() or 0)
    except refusals() as err:
        if isinstance(err, KeyError):
            err = f"missing key {err}"
        return fail(command, err)


def dispatch(prog: str, commands: dict[str, tuple[str, str]], argv: list[str] | None) -> int:
    """``prog <command> [options]``: run ``commands[command]``'s module ``main(options)``; with no
    command (or ``--help``) print the list of commands (exit 2, or 0 for ``--help``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    width = max(len(name) for name in commands)
    usage = f"usage: {prog} <command> [options]   ({prog} <command> --help for its options)\n\ncommands:\n" + "\n".join(
        f"  {name:<{width}}  {what}" for name, (_, what) in commands.items())
    if not argv or argv[0] in ("-h", "--help"):
        print(usage)
        return 0 if argv else 2
    if argv[0] not in commands:
        print(usage, file=sys.stderr)
        print(f"{prog}: error: unknown command {argv[0]!r}; the commands are {', '.join(commands)}", file=sys.stderr)
        return 2
    return int(importlib.import_module(commands[argv[0]][0]).main(argv[1:]) or 0)


def main(argv: list[str] | None = None) -> int:
    """``eco <command> [options]``."""
    return dispatch("eco", COMMANDS, argv)


if __name__ == "__main__":
    sys.exit(main())

"""The import layers of eco: every package imports only packages of lower layers, and no import
goes round in a circle.

``LAYERS`` below is the order, lowest first, written out here (not read from the code it checks).
A *unit* is one package directly under ``eco`` (``eco.sim``, its subpackages included:
``eco.run.pretrain`` is part of ``eco.run``) or one top-level module (``eco.cli``); ``eco.kernels``
is the ``kernels/`` folder and ``eco.viewer`` the ``viewer/`` folder (installed under those names).

The rule: a unit imports only units of LOWER layers. Units of one layer are independent: neither
imports the other. The order is the architecture's data flow (config -> genome -> morph -> sim ->
policy -> rl -> evo -> run -> analysis) but for two places where the code depends the other way
from how data flows, which the order follows:

- ``eco.morph`` sits below ``eco.genome``: the VAE's grids are compiled by the morphology
  compiler, but ``eco.genome`` imports ``eco.morph`` (its label vocabulary, the compiler and
  metrics for the VAE's quality figures) and ``eco.morph`` imports nothing of ``eco.genome``.
- ``eco.tasks`` (the registered tasks: terrain, torque default, per-step reward in torch, episode
  fitness) sits below ``eco.env``, whose environment calls a task's reward every step, and below
  ``eco.evo``, ``eco.run`` and ``eco.analysis``, which ask the registry; ``eco.env`` (the
  rsl_rl-style environment over the simulator) sits between ``eco.policy`` and ``eco.rl``, so it
  imports neither ``eco.evo`` nor ``eco.run``.

What counts as an import (``imports_of``): every ``import`` and ``from ... import`` statement in
every module of ``eco/``, ``kernels/`` and ``viewer/``, wherever it stands: at module level, inside
a function or method (a lazy import is still a dependency, and the one that runs last decides
whether a circle bites), under ``if TYPE_CHECKING:`` or in a ``try:``. Relative imports are
resolved; ``from PKG import NAME`` counts as importing the module ``PKG.NAME`` where that is a
module of the tree (``from eco import cli`` imports ``eco.cli``), else ``PKG``. Not counted: modules
named by a string and loaded with ``importlib`` (``eco.cli``'s table of subcommands,
``eco.bench``'s table of benchmarks, ``eco.sim``'s lazily loaded names): a dispatch table names
entry points as data; and the implicit import of a parent package when a submodule is imported
(otherwise every package face that imports its own submodules would be a circle).

Three checks: the static rule over the units (``test_no_import_from_a_lower_layer_to_a_higher_one``);
no circle among modules, which implies none among units
(``test_the_module_import_graph_has_no_circle``); and at run time, each unit's modules imported
together in a fresh interpreter, no module of a higher or sibling unit in ``sys.modules``
(``test_importing_a_unit_loads_nothing_of_a_higher_layer``; this also sees what the static check
cannot, imports through ``importlib`` at import time). The first two take under a second and are
in the fast subset; the third starts 22 interpreters, several of which import torch, Warp and
Newton (about 50 s on the shared 2-core machine), and is marked slow.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the layers, lowest first; a unit imports only units of lower layers, none of its own layer
LAYERS: tuple[tuple[str, ...], ...] = (
    ("eco",),  # the package's face: its version, nothing imported
    ("eco.files", "eco.provenance", "eco.config"),  # atomic files, provenance, the config schema
    ("eco.statefile", "eco.cli", "eco.rundata"),  # state files (eco.files), the command-line convention (eco.config),
    # run records: history lines and generation files (eco.files)
    ("eco.rundir", "eco.progress"),  # run folders (lock, run.json, history repair; eco.rundata, eco.provenance);
    # the progress bar: what eco.genome's trainer shares with eco.run's
    ("eco.morph",),  # numpy only: label grids -> RobotSpec
    ("eco.genome", "eco.kernels"),  # the VAE genome; the Warp kernels
    ("eco.sim",),
    ("eco.policy",),
    ("eco.tasks",),
    ("eco.env",),
    ("eco.rl",),
    ("eco.evo",),
    ("eco.run",),
    ("eco.bench", "eco.sweep", "eco.analysis", "eco.viewer"),  # tools over runs and run directories
    ("eco.export", "eco.view"),  # the `python -m eco.export` / `python -m eco.view` spellings of viewer commands
)

#: (folder in the checkout, the package it is installed as)
SOURCES = (("eco", "eco"), ("kernels", "eco.kernels"), ("viewer", "eco.viewer"))


def layer_of(unit: str) -> int:
    for rank, layer in enumerate(LAYERS):
        if unit in layer:
            return rank
    raise KeyError(f"{unit} has no layer in LAYERS: place it in this test's order")


def unit_of(module: str) -> str:
    """``eco.run.pretrain.walk`` -> ``eco.run``; ``eco`` -> ``eco``."""
    return ".".join(module.split(".")[:2])


@cache
def modules() -> dict[str, Path]:
    """Every module of the package by its import name -> its file (symlinked folders under
    ``eco/`` are skipped: they are ``kernels/``, ``viewer/`` and ``configs/``)."""
    found: dict[str, Path] = {}
    for folder, package in SOURCES:
        base = ROOT / folder
        for path in sorted(base.rglob("*.py")):
            relative = path.relative_to(base)
            if folder == "eco" and (base / relative.parts[0]).is_symlink():
                continue
            parts = package.split(".") + list(relative.with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


@cache
def imports_of(module: str) -> frozenset[tuple[str, int]]:
    """The modules of the package that ``module`` imports, as (module, line), by the rules of the
    module docstring."""
    known = modules()
    path = known[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[tuple[str, int]] = set()

    def add(name: str, line: int) -> None:
        for prefix in ("kernels", "viewer"):  # the checkout's own spelling of the installed names
            if name == prefix or name.startswith(prefix + "."):
                name = "eco." + name
        if name in known and name != module:
            found.add((name, line))

    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            for alias in node.names:
                submodule = f"{source}.{alias.name}"
                add(submodule if submodule in known else source, node.lineno)
    return frozenset(found)


def test_every_unit_has_a_layer():
    units = {unit_of(m) for m in modules()}
    placed = {u for layer in LAYERS for u in layer}
    assert not units - placed, f"units without a layer (place them in LAYERS): {sorted(units - placed)}"
    assert not placed - units, f"LAYERS names units that do not exist: {sorted(placed - units)}"
    assert len(placed) == sum(len(layer) for layer in LAYERS), "a unit stands in two layers"


def test_no_import_from_a_lower_layer_to_a_higher_one():
    wrong = []
    for module, path in modules().items():
        for target, line in sorted(imports_of(module)):
            source_unit, target_unit = unit_of(module), unit_of(target)
            if source_unit != target_unit and layer_of(target_unit) >= layer_of(source_unit):
                where = "a higher layer" if layer_of(target_unit) > layer_of(source_unit) else "its own layer"
                wrong.append(f"{path.relative_to(ROOT)}:{line}: {module} imports {target} ({target_unit}, {where})")
    assert not wrong, "imports against the layers:\n" + "\n".join(wrong)


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_circles_finds_a_loop_and_passes_a_chain():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_the_module_import_graph_has_no_circle():
    graph = {module: {target for target, _ in imports_of(module)} for module in modules()}
    found = circles(graph)
    detail = []
    for component in found:
        members = set(component)
        for module in component:
            detail += [f"  {module} -> {t} (line {line})" for t, line in sorted(imports_of(module)) if t in members]
    assert not found, "import circles:\n" + "\n".join(detail)
    units = {unit_of(m): set() for m in graph}
    for module, targets in graph.items():
        units[unit_of(module)] |= {unit_of(t) for t in targets} - {unit_of(module)}
    assert circles(units) == []


def loaded_after_importing(unit: str) -> tuple[set[str], str]:
    """The modules in ``sys.modules`` after a fresh interpreter imports every module of ``unit``
    (``__main__`` modules too: their commands run only under ``python -m``), and the stderr of a
    failure."""
    names = sorted(m for m in modules() if unit_of(m) == unit)
    code = ("import importlib, json, sys\n"
            f"for name in {names!r}:\n"
            "    importlib.import_module(name)\n"
            "print(json.dumps(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    if out.returncode != 0:
        return set(), out.stderr[-3000:]
    return set(json.loads(out.stdout.splitlines()[-1])), ""


UNITS = sorted(u for layer in LAYERS for u in layer)


@pytest.fixture(scope="module")
def loaded() -> dict[str, tuple[set[str], str]]:
    """Every unit's fresh-interpreter import, two or more at a time (each is one process)."""
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 1)) as pool:
        return dict(zip(UNITS, pool.map(loaded_after_importing, UNITS)))


@pytest.mark.slow
@pytest.mark.parametrize("unit", UNITS)
def test_importing_a_unit_loads_nothing_of_a_higher_layer(unit, loaded):
    modules_loaded, error = loaded[unit]
    assert not error, f"importing {unit}'s modules failed:\n{error}"
    rank = layer_of(unit)
    wrong = sorted(m for m in modules_loaded if (m == "eco" or m.startswith("eco.")) and unit_of(m) != unit
                   and layer_of(unit_of(m)) >= rank)
    assert not wrong, f"importing {unit} loads modules of its own or a higher layer: {wrong}"

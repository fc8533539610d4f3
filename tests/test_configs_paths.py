"""Every config under ``configs/`` loads through the loader that uses it, and every file it names exists.

Run configs (``configs/*.yaml``, ``configs/paper/``, ``configs/repro/``) load with
``eco.run.config.load_run_config``, pretraining configs (``configs/pretrain/``) with
``eco.run.pretrain.load_pretrain_config``, sweep files (``configs/sweeps/``) with
``eco.sweep.spec.load_sweep`` (each condition's base config, and the resolved config of every
trial: condition x seed), VAE training configs (``configs/vae/``) with
``eco.genome.load_genome_config``. The files a loaded config names (the VAE checkpoint, with
``shipped`` resolved by grid; the pretrained expert, ``shipped`` resolved by demo and grid; a
sweep's base configs) must exist, except those listed in ``OWED``: files that a config names
before they are made. A new dangling path fails here (issue 42: ``configs/pretrain/demo*-64.yaml``
named ``vae/grid64.pt``, which does not exist, and could not start), and so does an ``OWED`` entry
that exists by now or that no config names any more, so that the set stays the list of what is owed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"

#: Files that configs name and that do not exist yet, relative to the repository root (where the
#: commands of the README run: relative paths in a config are taken from the current directory).
OWED = {
    # issue 42 item 2: the three demo experts pretrained at 64^3 (configs/pretrain/demo{1,2,3}-64.yaml),
    # named by configs/paper/upright-{pretrainonly,costeering}-demo{1,2,3}.yaml
    "experts/quadruped-radial-8dof-64.pt",
    "experts/quadruped-bilateral-4dof-64.pt",
    "experts/quadruped-bilateral-8dof-64.pt",
}

#: Files under configs/ that are not configs of any loader.
NOT_CONFIGS = {"sweeps/README.md", "vae/gpu-sweep.sh"}

#: Suffixes of strings in a loaded config that name a file (a path-valued key added later, not
#: resolved by ``_named_files``, is still checked).
FILE_SUFFIXES = (".pt", ".yaml", ".yml", ".json", ".npz")


def _family(relative: Path) -> str:
    """Which loader reads the config at ``relative`` (to ``configs/``)."""
    top = relative.parts[0] if len(relative.parts) > 1 else ""
    families = {"": "run", "paper": "run", "repro": "run", "pretrain": "pretrain", "sweeps": "sweep", "vae": "vae"}
    if relative.suffix != ".yaml" or top not in families:
        raise AssertionError(f"configs/{relative}: no loader is known for it; add its folder to _family or the file to NOT_CONFIGS")
    return families[top]


def _relative(path: Path) -> str:
    path = path if path.is_absolute() else ROOT / path
    try:
        return path.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return str(path.resolve())


def _vae_file(config) -> Path:
    """The VAE file a run or pretraining run loads (``eco.run.loop.vae_path``: ``shipped`` by grid).
    ``eco.run.loop`` is not imported for it: it pulls in the simulator (20 s on the 2-core VM)."""
    from eco.genome import ASSETS

    return ASSETS / f"grid{config.grid}.pt" if config.vae_checkpoint == "shipped" else Path(config.vae_checkpoint)


def _expert_file(config) -> Path | None:
    """The expert file a run loads (``pretrained_expert_path``; a missing shipped one is the path it would have)."""
    from eco.config import ConfigError
    from eco.run.config import EXPERTS_DIR, pretrained_expert_path

    try:
        return pretrained_expert_path(config)
    except ConfigError:
        if config.demo.pretrained_expert == "shipped" and config.demo.name is not None:
            return EXPERTS_DIR / f"{config.demo.name}-{config.grid}.pt"
        raise


def _string_leaves(value, prefix=""):
    if dataclasses.is_dataclass(value):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        for key, sub in value.items():
            yield from _string_leaves(sub, f"{prefix}{key}.")
    elif isinstance(value, (list, tuple)):
        for i, sub in enumerate(value):
            yield from _string_leaves(sub, f"{prefix}{i}.")
    elif isinstance(value, str):
        yield prefix.rstrip("."), value


def _named_files(config) -> dict[str, Path]:
    """Key -> file of every file a loaded config names."""
    files = {}
    if hasattr(config, "vae_checkpoint"):
        files["vae_checkpoint"] = _vae_file(config)
    if hasattr(config, "demo") and hasattr(config.demo, "pretrained_expert"):
        expert = _expert_file(config)
        if expert is not None:
            files["demo.pretrained_expert"] = expert
    for key, text in _string_leaves(config):
        if key not in files and text.endswith(FILE_SUFFIXES):
            files[key] = Path(text)
    return files


def _load(family: str, path: Path) -> list[tuple[str, object]]:
    """(what, config) of every config the file gives: itself, or a sweep's trials."""
    if family == "run":
        from eco.run.config import load_run_config

        return [("", load_run_config(path))]
    if family == "pretrain":
        from eco.run.pretrain import load_pretrain_config

        return [("", load_pretrain_config(path))]
    if family == "vae":
        from eco.genome import load_genome_config

        return [("", load_genome_config(path))]
    from eco.sweep.spec import load_sweep

    sweep = load_sweep(path)
    out = []
    for condition in sweep.conditions:
        assert condition.base.is_file(), f"{path}: conditions.{condition.name}: base {condition.base} does not exist"
        out += [(f" conditions.{condition.name} seed {seed}", condition.resolve(seed)) for seed in sweep.seeds]
    return out


def _every_config_file() -> list[Path]:
    return sorted(p.relative_to(CONFIGS) for p in CONFIGS.rglob("*") if p.is_file())


def test_every_config_loads_and_names_only_files_that_exist_or_are_owed(monkeypatch):
    monkeypatch.chdir(ROOT)  # relative paths in a config are taken from the current directory: the checkout's root
    files = _every_config_file()
    assert len(files) >= 50  # the glob found the tree
    missing: dict[str, list[str]] = {}
    loaded = {"run": 0, "pretrain": 0, "sweep": 0, "vae": 0}
    for relative in files:
        if relative.as_posix() in NOT_CONFIGS:
            continue
        family = _family(relative)
        for what, config in _load(family, CONFIGS / relative):
            for key, file in _named_files(config).items():
                if not file.is_file():
                    missing.setdefault(_relative(file), []).append(f"configs/{relative}{what}: {key}")
        loaded[family] += 1
    assert all(loaded.values()), loaded
    dangling = {path: where for path, where in missing.items() if path not in OWED}
    assert not dangling, "configs name files that do not exist (fix the config, or list a file still to be made in OWED): " + \
        "; ".join(f"{path} (named by {', '.join(sorted(set(where)))})" for path, where in sorted(dangling.items()))
    settled = sorted(OWED - set(missing))
    assert not settled, f"OWED lists files that exist by now or that no config names any more; remove them from OWED: {settled}"


def test_the_64_pretraining_configs_resolve_the_shipped_vae_and_the_owed_experts_are_what_they_make():
    from eco.genome import shipped_checkpoint
    from eco.run.config import load_run_config
    from eco.run.pretrain import load_pretrain_config

    for n, demo in ((1, "quadruped-radial-8dof"), (2, "quadruped-bilateral-4dof"), (3, "quadruped-bilateral-8dof")):
        pretrain = load_pretrain_config(CONFIGS / "pretrain" / f"demo{n}-64.yaml")
        assert pretrain.vae_checkpoint == "shipped" and _vae_file(pretrain) == shipped_checkpoint(64) and pretrain.demo == demo
        assert pretrain.ppo.micro_batch_size is None  # one pass per minibatch, as the paper run configs (eco.rl.PPOConfig)
        for kind in ("pretrainonly", "costeering"):
            run = load_run_config(CONFIGS / "paper" / f"upright-{kind}-demo{n}.yaml")
            assert run.demo.name == demo and run.grid == pretrain.grid == 64
            assert _relative(Path(run.demo.pretrained_expert)) in OWED


@pytest.mark.parametrize("relative", ["notes.txt", "other/x.yaml"])
def test_a_file_of_no_known_family_is_refused(relative):
    with pytest.raises(AssertionError, match="no loader is known"):
        _family(Path(relative))

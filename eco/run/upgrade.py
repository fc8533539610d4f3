"""``eco upgrade RUN_DIR|FILE --trust``: convert a version-1 run checkpoint, expert file or VAE checkpoint (a torch pickle) to version 2.

Version 1 of ``checkpoints/last.pt`` was a ``torch.save`` pickle holding a pickled pycma object;
loading it runs whatever code the file names, so ``--resume`` refuses it. For a run directory
you made yourself (or otherwise trust), this command loads it once, with pickle, and writes the
same state as an ``eco.statefile`` (plain values and tensors, SHA-256 checked): the CMA-ES state
through ``eco.evo.cma_state.capture``, so the run continues exactly as it would have. The old file
is kept as ``checkpoints/last.v1.pt``. Nothing is loaded without ``--trust``.

Given a file instead of a run directory, it converts an expert file (``GraphTransformerExpert.save``
of an older eco: a pretraining run's ``expert.pt``, a ``demo.pretrained_expert``) the same way:
loaded once with ``torch.load(weights_only=True)``, checked by building the expert it describes,
written back as an ``eco.statefile`` (format ``eco.policy.expert/2``); the old file is kept beside
it as ``NAME.v1``.

Given a VAE checkpoint of ``eco.genome.checkpoint`` version 1 (``ECOVAE1`` header, a SHA-256, then
a ``torch.save`` pickle: any ``eco.genome.train`` checkpoint or export of an older eco), it checks
the digest, loads the payload once with ``torch.load(weights_only=True)`` and writes the same
payload as an ``eco.statefile`` (format ``eco.genome.vae/2``), recording the old digest as
``upgraded_from`` so that runs started with the old file still resume; the old file is kept as ``NAME.v1``.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path


def upgrade(run_dir: str | Path) -> str:
    """Convert ``RUN_DIR/checkpoints/last.pt`` from version 1 to 2 (it runs the pickle: trusted files
    only); returns a one-line summary. ValueError when there is nothing to convert."""
    import torch
    import yaml

    from eco import statefile
    from eco.evo import cma_state
    from eco.run.config import config_from_dict, run_seeds
    from eco.run.loop import CHECKPOINT_FORMAT, CHECKPOINT_VERSION
    from eco.run.rundir import RunDirectory

    run = RunDirectory.open(run_dir)
    path = run.checkpoint_path
    if not path.is_file():
        raise ValueError(f"{path} does not exist: nothing to upgrade")
    try:
        statefile.read(path, CHECKPOINT_FORMAT)
        raise ValueError(f"{path} is already a version-{CHECKPOINT_VERSION} checkpoint")
    except statefile.StateFileError:
        pass
    run.lock()
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)  # trusted by the caller
        if not isinstance(state, dict) or state.get("version") != 1:
            raise ValueError(f"{path} is not a version-1 eco checkpoint (version {state.get('version') if isinstance(state, dict) else '?'})")
        config = config_from_dict(yaml.safe_load(run.config_path.read_text()))
        old = state["search"]
        if old.get("pending") is not None:
            raise ValueError(f"{path} was written with a pending CMA-ES ask; eco never writes such checkpoints")
        es = pickle.loads(old["es"])
        state["search"] = {
            "config": old["config"], "seed": run_seeds(config.seed).cmaes, "es": cma_state.capture(es),
            "rng_state": old["rng_state"], "pending": None, "elite_latents": old["elite_latents"],
            "elite_fitness": old["elite_fitness"], "mean0": old["mean0"], "std0": old["std0"],
        }
        state["version"] = CHECKPOINT_VERSION
        backup = path.with_name("last.v1.pt")
        os.replace(path, backup)
        statefile.write(path, state, CHECKPOINT_FORMAT)
    finally:
        run.release()
    return f"{path}: version 1 -> {CHECKPOINT_VERSION} (generation {state['generation']}); the old file is {backup}"


def upgrade_expert(path: str | Path) -> str:
    """Convert the version-1 expert file at ``path`` (a ``torch.save`` pickle; trusted files only)
    to an ``eco.statefile``; returns a one-line summary. ValueError when there is nothing to convert."""
    import warnings

    import torch

    from eco.policy.expert import EXPERT_FILE_FORMAT, GraphTransformerExpert, is_pickle, read_expert_file

    path = Path(path)
    raw = path.read_bytes()
    if not is_pickle(raw):
        read_expert_file(path)  # a readable new-format file passes; anything else raises its own one line
        raise ValueError(f"{path} is already an expert file of format {EXPERT_FILE_FORMAT}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch's note on the pickle protocol of an old file
            checkpoint = torch.load(path, map_location="cpu", weights_only=True)  # trusted by the caller
    except Exception as err:  # noqa: BLE001 (any unpickling failure)
        raise ValueError(f"{path} cannot be read as a torch expert file ({type(err).__name__}: {str(err)[:200]})") from None
    if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get("config"), dict) or "state_dict" not in checkpoint:
        raise ValueError(f"{path} is not an expert checkpoint (GraphTransformerExpert.save): no config and state_dict")
    from eco.config import from_dict
    from eco.policy.config import ExpertConfig

    expert = GraphTransformerExpert(from_dict(ExpertConfig, checkpoint["config"]))
    expert.load_state_dict(checkpoint["state_dict"])  # the parameters fit the architecture it names
    backup = path.with_name(path.name + ".v1")
    os.replace(path, backup)
    expert.save(path)
    return f"{path}: torch expert file -> {EXPERT_FILE_FORMAT}; the old file is {backup}"


def upgrade_vae(path: str | Path) -> str:
    """Convert the version-1 VAE checkpoint at ``path`` (``eco.genome.checkpoint`` format
    ``eco.genome.vae/1``: a SHA-256, then a ``torch.save`` pickle; trusted files only) to an
    ``eco.statefile`` of format ``eco.genome.vae/2`` holding the same payload, bit for bit, and
    ``upgraded_from`` (the old digest, so that runs that recorded it still resume); the old file is
    kept beside it as ``NAME.v1``. Returns a one-line summary; ValueError when there is nothing to convert."""
    import hashlib
    import io
    import warnings

    import torch

    from eco.genome.checkpoint import (
        FORMAT,
        FORMAT_V1,
        HEADER,
        CheckpointError,
        _check_payload,
        is_version_1,
        read_bytes,
        read_checkpoint,
        save_checkpoint,
    )

    path = Path(path)
    raw = read_bytes(path)
    if not is_version_1(raw):
        read_checkpoint(path)  # a readable new-format file passes; anything else raises its own one line
        raise ValueError(f"{path} is already a VAE checkpoint of format {FORMAT}")
    digest, data = raw[HEADER - 32 : HEADER], raw[HEADER:]
    if len(raw) < HEADER or hashlib.sha256(data).digest() != digest:
        raise CheckpointError(f"VAE checkpoint {path} is corrupted or truncated: its SHA-256 does not match the stored "
                              f"one ({len(data)} payload bytes); nothing converted: restore the file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch's note on the pickle protocol of an old file
            payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)  # trusted by the caller
    except Exception as err:  # noqa: BLE001 (any unpickling failure)
        raise ValueError(f"{path} cannot be read as a version-1 VAE checkpoint ({type(err).__name__}: {str(err)[:200]})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT_V1:
        raise ValueError(f"{path} holds format {payload.get('format') if isinstance(payload, dict) else '?'!r}, expected {FORMAT_V1!r}")
    payload = {key: value for key, value in payload.items() if key != "format"}
    _check_payload(path, payload)  # config and weights of the right kinds, finite
    payload["upgraded_from"] = {"format": FORMAT_V1, "sha256": digest.hex()}
    backup = path.with_name(path.name + ".v1")
    temporary = path.with_name(path.name + ".v2")
    save_checkpoint(temporary, payload)
    read_checkpoint(temporary)  # what was written reads back before the old file is moved aside
    os.replace(path, backup)
    os.replace(temporary, path)
    return f"{path}: VAE checkpoint {FORMAT_V1} -> {FORMAT}; the old file is {backup}"


def upgrade_file(path: str | Path) -> str:
    """``upgrade_vae`` for a version-1 VAE checkpoint, else ``upgrade_expert``."""
    from eco.genome.checkpoint import FORMAT, MAGIC_V1, CheckpointError, read_checkpoint

    with open(path, "rb") as f:
        head = f.read(len(MAGIC_V1))
    if head == MAGIC_V1:
        return upgrade_vae(path)
    try:
        read_checkpoint(path)
    except CheckpointError:
        return upgrade_expert(path)  # not a VAE checkpoint of this eco: an expert file, or refused as one
    raise ValueError(f"{path} is already a VAE checkpoint of format {FORMAT}")


def main(argv: list[str] | None = None) -> int:
    from eco import cli

    parser = cli.parser("upgrade", "Convert a version-1 run checkpoint, expert file or VAE checkpoint (a torch pickle) of an "
                        "older eco to version 2 (an eco.statefile); the old file is kept beside it.")
    parser.add_argument("run_dir", metavar="RUN_DIR|FILE",
                        help="a run directory (its checkpoints/last.pt), an expert file (expert.pt) or a VAE checkpoint")
    parser.add_argument("--trust", action="store_true",
                        help="load the old checkpoint with pickle (it can run code: only for files you trust)")
    args = parser.parse_args(argv)
    if not args.trust:
        return cli.fail("upgrade", "a version-1 checkpoint, expert file or VAE checkpoint is a pickle and loading it can "
                        "run code; pass --trust if the file is yours")
    try:
        print(upgrade_file(args.run_dir) if Path(args.run_dir).is_file() else upgrade(args.run_dir))
    except (ValueError, OSError) as err:
        return cli.fail("upgrade", err)
    return 0

"""``python -m eco.run.upgrade RUN_DIR|EXPERT_FILE --trust``: convert a version-1 run checkpoint or expert file (a torch pickle) to version 2.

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
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eco.run.upgrade", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", metavar="RUN_DIR|EXPERT_FILE",
                        help="a run directory (its checkpoints/last.pt) or an expert file (expert.pt)")
    parser.add_argument("--trust", action="store_true",
                        help="load the old checkpoint with pickle (it can run code: only for files you trust)")
    args = parser.parse_args(argv)
    if not args.trust:
        print("error: a version-1 checkpoint or expert file is a pickle and loading it can run code; pass --trust if "
              "the file is yours", file=sys.stderr)
        return 2
    try:
        print(upgrade_expert(args.run_dir) if Path(args.run_dir).is_file() else upgrade(args.run_dir))
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

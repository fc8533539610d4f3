"""``python -m eco.run.upgrade RUN_DIR --trust``: convert a version-1 run checkpoint (a torch pickle) to version 2.

Version 1 of ``checkpoints/last.pt`` was a ``torch.save`` pickle holding a pickled pycma object;
loading it runs whatever code the file names, so ``--resume`` refuses it. For a run directory
you made yourself (or otherwise trust), this command loads it once, with pickle, and writes the
same state as an ``eco.statefile`` (plain values and tensors, SHA-256 checked): the CMA-ES state
through ``eco.evo.cma_state.capture``, so the run continues exactly as it would have. The old file
is kept as ``checkpoints/last.v1.pt``. Nothing is loaded without ``--trust``.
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m eco.run.upgrade", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--trust", action="store_true",
                        help="load the old checkpoint with pickle (it can run code: only for files you trust)")
    args = parser.parse_args(argv)
    if not args.trust:
        print("error: a version-1 checkpoint is a pickle and loading it can run code; pass --trust if this run "
              "directory is yours", file=sys.stderr)
        return 2
    try:
        print(upgrade(args.run_dir))
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``python -m eco.run``: the co-optimisation loop, its run directories, checkpoints and resume."""

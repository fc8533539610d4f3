"""Helpers shared by the pretraining tests (tests/test_pretrain_run.py, tests/test_pretrain_gait.py).

A plain module beside the tests, not a test file: pytest puts ``tests/`` on ``sys.path`` (the
``pythonpath`` setting in pyproject.toml), so ``from pretrain_helpers import ...`` works under
``pytest`` and ``python -m pytest`` alike, from any working directory."""

from pathlib import Path

#: Tiny sizes: two copies of Demo 2 (4 hinges), 0.3 s episodes, a 32-wide expert, 2 PPO steps.
TINY = {
    "demo": "quadruped-bilateral-4dof", "policy_preset": "small-1", "robots": 2, "episode_seconds": 0.3,
    "voxel_samples": 24, "iterations": 4, "ppo": {"batch_size": 3, "steps_per_epoch": 2, "actor_lr": 1e-3},
    "validation": {"every": 2, "robots": 2, "deterministic": False},
}


def scientific(history):
    """History records without wall and CPU times (the only parts that may differ between runs)."""
    return [{k: v for k, v in r.items() if k not in ("seconds", "cpu_seconds", "wall_seconds")} for r in history]


def expert_tensors(path):
    """The parameters an expert file holds, read as an eco.statefile (no pickle)."""
    from eco import statefile
    from eco.policy.expert import EXPERT_FILE_FORMAT

    return statefile.read(path, EXPERT_FILE_FORMAT)["state_dict"]


def files(folder):
    """{relative path: bytes} of every file below ``folder``."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def read_checkpoint(path):
    """A pretraining checkpoint (an eco.statefile: plain values and tensors, no pickle)."""
    from eco import statefile
    from eco.run.pretrain.trainer import CHECKPOINT_FORMAT

    return statefile.read(path, CHECKPOINT_FORMAT)

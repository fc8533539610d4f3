"""The graph-transformer expert: per-joint categorical logits over the target angles.

Head input per joint (as in the reference): [layer-1 feature of the parent bone, layer-1 feature of
the child bone, the robot's pooled graph feature] -> MLP -> ``action_count`` logits.

An expert file (``GraphTransformerExpert.save``: a pretraining run's ``expert.pt``, a shipped
``eco/assets/experts/<demo>-<grid>.pt``, what ``demo.pretrained_expert`` names) is an
``eco.statefile`` of format ``EXPERT_FILE_FORMAT``: plain values and tensors, SHA-256 checked, so
opening one runs no code. Version 1 was a ``torch.save`` pickle; it is refused (a crafted pickle
can run code, and ``torch.load(weights_only=True)`` is a restricted unpickler, not a format that
cannot carry code); ``eco upgrade FILE --trust`` converts a file you trust.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import torch
from torch import nn

from eco import statefile
from eco.config import from_dict, to_dict
from eco.policy.batch import GraphBatch
from eco.policy.config import ExpertConfig
from eco.policy.graph import GraphEncoder
from eco.policy.voxel import mlp

#: Marker stored in expert checkpoints.
EXPERT_CHECKPOINT_KIND = "eco.policy.expert"
EXPERT_FILE_FORMAT = "eco.policy.expert/2"
"""The ``eco.statefile`` format of expert files (version 1: a ``torch.save`` pickle, refused)."""


class GraphTransformerExpert(nn.Module):
    """One expert pi^k(a | s): ``forward(batch)`` -> per-joint logits, shape (J, action_count)."""

    def __init__(self, config: ExpertConfig = ExpertConfig()):
        super().__init__()
        self.config = config
        self.encoder = GraphEncoder(config.encoder)
        head_in = 2 * self.encoder.first_width + self.encoder.pooled_width
        self.head = mlp([head_in, *config.head_widths, config.action_count], final_activation=False)

    def forward(self, batch: GraphBatch) -> torch.Tensor:
        features, pooled = self.encoder(batch)
        first = features[0]
        head_in = torch.cat([first[batch.joint_parent], first[batch.joint_child], pooled[batch.joint_robot]], dim=1)
        return self.head(head_in)

    # ----------------------------------------------------------------------------- checkpoints
    def checkpoint(self) -> dict[str, Any]:
        """A self-describing checkpoint: architecture config + parameters."""
        return {"kind": EXPERT_CHECKPOINT_KIND, "config": to_dict(self.config), "state_dict": self.state_dict()}

    def save(self, path: str | Path) -> None:
        """Write ``checkpoint()`` to ``path`` as an ``eco.statefile`` (atomically; no pickle)."""
        statefile.write(Path(path), self.checkpoint(), EXPERT_FILE_FORMAT)

    @staticmethod
    def load(path: str | Path) -> "GraphTransformerExpert":
        """Build the expert a checkpoint describes and load its parameters."""
        checkpoint = read_expert_file(path)
        if not isinstance(checkpoint, Mapping) or not isinstance(checkpoint.get("config"), Mapping) or "state_dict" not in checkpoint:
            raise ValueError(f"expert file {path} is not an expert checkpoint (GraphTransformerExpert.save): no config and state_dict")
        expert = GraphTransformerExpert(from_dict(ExpertConfig, checkpoint["config"]))
        expert.load_state_dict(checkpoint["state_dict"])
        return expert


def _flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def check_fits(target: nn.Module, state_dict: Mapping[str, torch.Tensor], what: str) -> None:
    """Raise ValueError naming the first parameter whose name or shape differs between the two."""
    own = target.state_dict()
    for name, tensor in own.items():
        if name not in state_dict:
            raise ValueError(f"{what}: parameter {name!r} (shape {tuple(tensor.shape)}) is missing from the checkpoint")
        if tuple(state_dict[name].shape) != tuple(tensor.shape):
            raise ValueError(
                f"{what}: parameter {name!r} has shape {tuple(state_dict[name].shape)} in the checkpoint "
                f"but {tuple(tensor.shape)} in the mixture's expert architecture"
            )
    for name in state_dict:
        if name not in own:
            raise ValueError(f"{what}: the checkpoint has parameter {name!r}, which the mixture's expert architecture lacks")


def is_pickle(raw: bytes) -> bool:
    """Whether ``raw`` starts as a ``torch.save`` file (a zip archive) or a pickle (protocol 2-5)."""
    return raw[:4] == b"PK\x03\x04" or (len(raw) >= 2 and raw[0] == 0x80 and 2 <= raw[1] <= 5)


def read_expert_file(path: str | Path) -> Any:
    """The checkpoint dict an expert file holds (``eco.statefile``, format ``EXPERT_FILE_FORMAT``),
    every failure one ValueError naming the file: missing, a directory, truncated or bit-flipped
    (digest), another kind of file, an older torch file (refused with the command that converts
    it). Nothing is unpickled."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"expert file {path} is a directory; give the .pt file that GraphTransformerExpert.save wrote")
    if not path.is_file():
        raise ValueError(f"expert file {path} does not exist")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ValueError(f"expert file {path} cannot be read ({err.strerror or err})") from None
    if is_pickle(raw):
        raise ValueError(f"expert file {path} is an older torch expert file (a pickle, which could run code, so it is not "
                         f"loaded); if the file is yours, convert it once: eco upgrade {path} --trust")
    try:
        return statefile.loads(raw, EXPERT_FILE_FORMAT, name=f"expert file {path}")
    except statefile.StateFileError as err:
        raise ValueError(f"{err}; it cannot be read as an expert checkpoint: save the expert again with "
                         "GraphTransformerExpert.save (or python -m eco.run.pretrain)") from None


def expert_state(source: "GraphTransformerExpert | Mapping[str, Any] | str | Path", target: GraphTransformerExpert, what: str) -> dict[str, torch.Tensor]:
    """Parameters from ``source`` (an expert, a checkpoint dict or path, or a bare state dict),
    checked against ``target``'s architecture; mismatches raise ValueError naming the parameter
    (or, when the parameters fit, the config setting that differs, e.g. ``encoder.grid_cells``).
    """
    config = None
    if isinstance(source, (str, Path)):
        what = f"{what} (file {source})"
        source = read_expert_file(source)
    if isinstance(source, GraphTransformerExpert):
        config, state = to_dict(source.config), source.state_dict()
    elif isinstance(source, Mapping) and source.get("kind") == EXPERT_CHECKPOINT_KIND:
        config, state = source.get("config"), source.get("state_dict")
        if not isinstance(config, Mapping) or not isinstance(state, Mapping):
            raise ValueError(f"{what}: the expert checkpoint lacks its config or state_dict (damaged); save it again")
    elif isinstance(source, Mapping) and all(isinstance(v, torch.Tensor) for v in source.values()):
        state = dict(source)
    else:
        raise ValueError(f"{what}: not an expert checkpoint (GraphTransformerExpert.save) nor a state dict of tensors")
    check_fits(target, state, what)
    bad = statefile.first_non_finite(dict(state))
    if bad is not None:  # NaN weights would only fail later, deep in action sampling
        raise ValueError(f"{what} holds NaN or infinite values in {bad}: the file is damaged or its training diverged; "
                         "retrain it (python -m eco.run.pretrain) or restore it")
    if config is not None:
        mine, theirs = _flatten(to_dict(target.config)), _flatten(config)
        # a setting added after the checkpoint was written reads as its default there
        for key, default in _flatten(to_dict(type(target.config)())).items():
            theirs.setdefault(key, default)
        for key in sorted(set(mine) | set(theirs)):
            if mine.get(key) != theirs.get(key):
                raise ValueError(f"{what}: setting {key!r} is {theirs.get(key)!r} in the checkpoint but {mine.get(key)!r} in the mixture")
    return {name: tensor.detach().clone() for name, tensor in state.items()}

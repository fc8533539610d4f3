"""Progressive growing: start a VAE for grid 2G from a trained VAE for grid G.

The synthetic generator scales every body to fit the grid (``eco.morph.bodyplans.fit_to_grid``),
so a 2G³ design is the G³ design of the same tree drawn at twice the resolution, and a trained G³
model's features describe the 2G³ data one level down. A model for 2G with one more level,
whose levels 1..L+1 have the channels of the smaller model's levels 0..L (``VAEConfig.widths``:
``big.widths[1:] == small.widths``), contains the smaller model's network: its encoder levels
(shifted one level down), pooling head, latent heads, decoder input and its decoder levels down to
G³, and the smaller model's latent stats (the genome coordinates: mean, std, basis). Only the new
full-resolution layers (stem, level-0 blocks and stride-2 conv, the last transposed conv, the
full-resolution decoder blocks and the output 1x1 conv) start from their random initialisation,
together with the smaller model's output layer, which is dropped, and with it the output's
calibrated ``logit_bias`` (thresholds measured on the smaller model's decodes, eco.genome.calibrate;
the grown model starts at zero, as training does). The grown model is not the small
one's function at the start (the new layers are random); it starts with the small model's
learned inner representation.
"""

from __future__ import annotations

import re

import torch

from eco.config import to_dict
from eco.genome.checkpoint import CheckpointError
from eco.genome.config import VAEConfig
from eco.genome.model import VAE

_SAME = ("latent_size", "pool_channels", "label_count", "groups")


def check_growable(small: VAEConfig, big: VAEConfig) -> None:
    """Raise CheckpointError (what differs and what to set) unless ``big`` is ``small`` grown by one level."""
    problems = []
    if big.grid != 2 * small.grid:
        problems.append(f"model.grid must be {2 * small.grid} (twice {small.grid}), not {big.grid}")
    if big.levels != small.levels + 1:
        problems.append(f"model.levels must be {small.levels + 1} (one more than {small.levels}), not {big.levels}")
    elif big.widths[1:] != small.widths:
        problems.append(
            f"the channels of levels 1..{big.levels} must be the smaller model's {small.widths}, not {big.widths[1:]}: "
            f"set model.channels=[C, {', '.join(map(str, small.widths))}] (C: the full-resolution channels)"
        )
    if big.blocks != small.blocks or big.blocks != small.full_res_blocks:
        problems.append(f"model.blocks must be {small.blocks} (the smaller model's, at every level it has), not {big.blocks}")
    for name in _SAME:
        if getattr(big, name) != getattr(small, name):
            problems.append(f"model.{name} must be {getattr(small, name)} like the smaller model's, not {getattr(big, name)}")
    if problems:
        raise CheckpointError(f"cannot grow a grid-{small.grid} VAE {to_dict(small)} into {to_dict(big)}: " + "; ".join(problems))


def grown_state(small_state: dict[str, torch.Tensor], small: VAEConfig, big: VAEConfig) -> dict[str, torch.Tensor]:
    """The entries of ``big``'s state dict taken from ``small_state`` (a state dict of ``small``), renamed.

    Encoder module ``down.i`` of the small model is ``down.(i + top_blocks + 3)`` of the big one
    (the new level 0: its residual blocks, norm, SiLU, stride-2 conv); decoder modules ``up.i`` keep
    their index up to the small model's full-resolution blocks (the big model's level-1 blocks);
    ``stem``, the small model's output layers and its ``logit_bias`` are left out.
    """
    check_growable(small, big)
    shift = big.full_res_blocks + 3
    keep_up = small.levels * (small.blocks + 3) + small.full_res_blocks
    out = {}
    for key, value in small_state.items():
        match = re.match(r"(down|up)\.(\d+)\.(.+)", key)
        if key.startswith("stem.") or key == "logit_bias":  # the bias: thresholds of the small model's output
            continue
        if match is None:
            out[key] = value
        elif match.group(1) == "down":
            out[f"down.{int(match.group(2)) + shift}.{match.group(3)}"] = value
        elif int(match.group(2)) < keep_up:
            out[key] = value
    return out


def grow_into(vae: VAE, small_state: dict[str, torch.Tensor], small: VAEConfig) -> int:
    """Copy the smaller model's weights and latent stats into ``vae`` (in place); returns the number of
    values copied. Every copied tensor must match the big model's shape (checked)."""
    state = grown_state(small_state, small, vae.config)
    target = vae.state_dict()
    if "latent_basis" not in state:  # a checkpoint from before the basis existed: identity
        state["latent_basis"] = torch.eye(small.latent_size)
    for key, value in state.items():
        if key not in target or tuple(target[key].shape) != tuple(value.shape):
            raise CheckpointError(
                f"growing: {key} of shape {tuple(value.shape)} has no match in the grid-{vae.config.grid} model "
                f"({tuple(target[key].shape) if key in target else 'absent'}); the architectures differ"
            )
    with torch.no_grad():
        for key, value in state.items():
            target[key].copy_(value.to(target[key].dtype))
    return sum(v.numel() for v in state.values())

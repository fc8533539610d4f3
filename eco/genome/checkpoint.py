"""VAE checkpoints: one ``eco.statefile`` (plain values and tensors, SHA-256 checked), written atomically.

Format ``FORMAT`` (``eco.genome.vae/2``): the state file holds a dict of ``config`` (the full
GenomeConfig as a dict: grid, latent size, label count, ...), ``step``, ``metrics``,
``state_dict`` (weights; latent_mean, latent_std, latent_basis buffers), in training checkpoints
``optimizer``, and, in a file converted from version 1, ``upgraded_from`` (``{"format",
"sha256"}``: the old file's stored digest, which run checkpoints may have recorded). Opening one
only parses JSON and copies bytes into arrays, so it runs no code; a truncated or bit-flipped file
fails the digest with a message saying so.

Version 1 (``MAGIC_V1`` + SHA-256 + a ``torch.save`` pickle) is refused in one line naming the
command that converts a file you trust: ``eco upgrade FILE --trust``
(``eco.run.upgrade.upgrade_vae``; the only place a version-1 file is unpickled).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from eco import statefile
from eco.config import from_dict, to_dict
from eco.genome.config import GenomeConfig
from eco.genome.model import VAE

MAGIC = statefile.MAGIC
FORMAT = "eco.genome.vae/2"
#: The header of version 1 (then the payload's SHA-256 and a ``torch.save`` pickle): refused.
MAGIC_V1 = b"ECOVAE1\n"
FORMAT_V1 = "eco.genome.vae/1"
#: Bytes before the body: MAGIC, then the body's SHA-256 (32 bytes), in either version.
HEADER = len(MAGIC) + 32


class CheckpointError(ValueError):
    """A VAE checkpoint is missing, damaged, or does not match the expected configuration."""


def upgrade_command(path: str | Path) -> str:
    """The command that converts the version-1 VAE checkpoint ``path`` (a file you trust)."""
    return f"eco upgrade {path} --trust"


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` to ``path`` as an ``eco.statefile`` of format ``FORMAT``, atomically
    (temporary file in the same folder, then os.replace). Refuses (``CheckpointError``) a payload
    holding anything but plain values and tensors, before anything is written."""
    try:
        statefile.write(path, {key: value for key, value in payload.items() if key != "format"}, FORMAT)
    except statefile.StateFileError as err:
        raise CheckpointError(f"VAE checkpoint {path} cannot be written: {err}") from None


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The payload dict of a checkpoint; raises CheckpointError when it is missing or damaged."""
    return _read_with_digest(path)[0]


def stored_digest(path: str | Path) -> str | None:
    """The SHA-256 (hex) that a checkpoint file stores for its body, read from its header alone
    (``read_checkpoint`` checks it against the body); None when ``path`` is no readable eco
    checkpoint file. It identifies the weights wherever the file is copied to."""
    try:
        with open(path, "rb") as f:
            digest = _header_digest(f.read(HEADER))
    except OSError:
        return None
    return None if digest is None else digest.hex()


def _header_digest(raw: bytes) -> bytes | None:
    """The stored SHA-256 of a checkpoint file's bytes ``raw`` (at least its header), or None when
    they do not start with an eco checkpoint header (either version)."""
    ok = len(raw) >= HEADER and (raw.startswith(MAGIC) or raw.startswith(MAGIC_V1))
    return raw[len(MAGIC) : HEADER] if ok else None


def is_version_1(raw: bytes) -> bool:
    """Whether ``raw`` is (the start of) a version-1 VAE checkpoint (a digest, then a pickle)."""
    return raw.startswith(MAGIC_V1)


def read_bytes(path: str | Path) -> bytes:
    """The bytes of the checkpoint file ``path``; CheckpointError when it is missing, a directory or unreadable."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"VAE checkpoint {path} is a directory; give the path of a .pt file")
    if not path.is_file():
        raise CheckpointError(f"VAE checkpoint {path} does not exist")
    try:
        return path.read_bytes()
    except OSError as err:
        raise CheckpointError(f"VAE checkpoint {path} cannot be read: {err.strerror or err}") from None


def _read_with_digest(path: str | Path) -> tuple[dict[str, Any], str]:
    """``read_checkpoint`` and the file's stored (and checked) SHA-256, hex."""
    path = Path(path)
    raw = read_bytes(path)
    if is_version_1(raw):
        raise CheckpointError(
            f"VAE checkpoint {path} is a version-1 file (format {FORMAT_V1}: a torch pickle, which could run code, "
            f"so it is not loaded); if the file is yours, convert it once: {upgrade_command(path)}"
        )
    if _header_digest(raw) is None:
        raise CheckpointError(
            f"{path} is not an eco VAE checkpoint (it does not start with {MAGIC!r}; {len(raw)} bytes); "
            "it may be truncated, corrupted or another kind of file"
        )
    try:
        payload = statefile.loads(raw, FORMAT, name=f"VAE checkpoint {path}")
    except statefile.StateFileError as err:
        if "SHA-256" in str(err):
            raise CheckpointError(
                f"VAE checkpoint {path} is corrupted or truncated: its SHA-256 does not match the stored one "
                f"({len(raw)} bytes); retrain or restore the file"
            ) from None
        raise CheckpointError(f"{err}; retrain or restore the file") from None
    if not isinstance(payload, dict):
        raise CheckpointError(f"VAE checkpoint {path} holds a {type(payload).__name__}, not a checkpoint dict; retrain or restore it")
    _check_payload(path, payload)
    return payload, raw[len(MAGIC) : HEADER].hex()


def _check_payload(path: Path, payload: dict[str, Any]) -> None:
    """Refuse a payload whose parts are not what every eco VAE checkpoint holds: ``config`` and
    ``state_dict`` mappings, the weights tensors with finite values, ``step`` an integer and
    ``metrics`` a mapping (where present); a digest only proves the file is whole, not that its
    writer put the right kinds of values in it."""
    missing = [key for key in ("config", "state_dict") if not isinstance(payload.get(key), dict)]
    if missing:
        raise CheckpointError(f"VAE checkpoint {path} lacks {' and '.join(missing)} (a damaged or foreign payload); retrain or restore it")
    for name, value in payload["state_dict"].items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"VAE checkpoint {path}: its weight {name!r} is a {type(value).__name__}, not a tensor "
                                  "(a damaged or foreign payload); retrain or restore it")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise CheckpointError(f"VAE checkpoint {path}: its weight {name!r} holds NaN or infinite values (the file is "
                                  "damaged, or its training diverged); retrain or restore it")
    step = payload.get("step", 0)
    if isinstance(step, bool) or not isinstance(step, int):
        raise CheckpointError(f"VAE checkpoint {path}: its step is {step!r}, not an integer (a damaged or foreign payload)")
    if not isinstance(payload.get("metrics", {}), dict):
        raise CheckpointError(f"VAE checkpoint {path}: its metrics are a {type(payload['metrics']).__name__}, not a "
                              "mapping (a damaged or foreign payload)")


def identities(payload: dict[str, Any], digest: str) -> frozenset[str]:
    """The SHA-256 digests (hex) that name a checkpoint's weights: its own ``digest`` and, for a file
    converted from version 1 (``upgraded_from``), the old file's, so that a run or training record
    made with the old file still matches the converted one."""
    upgraded = payload.get("upgraded_from")
    old = upgraded.get("sha256") if isinstance(upgraded, dict) else None
    return frozenset([digest] + ([old] if isinstance(old, str) else []))


def checkpoint_config(payload: dict[str, Any]) -> GenomeConfig:
    """The GenomeConfig stored in a checkpoint payload."""
    return from_dict(GenomeConfig, payload["config"])


def payload_config(path: str | Path, payload: dict[str, Any]) -> GenomeConfig:
    """``checkpoint_config(payload)`` of the file ``path``; an unreadable config is a CheckpointError naming it."""
    try:
        return checkpoint_config(payload)
    except ValueError as err:
        raise CheckpointError(f"VAE checkpoint {path} has an unreadable config: {err}") from None


def _check_expected(path: Path, config: GenomeConfig, expect: dict[str, int | None]) -> None:
    for name, wanted in expect.items():
        if wanted is None:
            continue
        have = getattr(config.model, name)
        if have != wanted:
            label = name.replace("_", " ")
            raise CheckpointError(
                f"VAE checkpoint {path} has {label} {have}, but the run's config expects {label} {wanted}; "
                f"use a checkpoint trained for {label} {wanted} or change the config"
            )


def load_vae(
    path: str | Path,
    expect_grid: int | None = None,
    expect_label_count: int | None = None,
    expect_latent_size: int | None = None,
    device: str | torch.device = "cpu",
) -> VAE:
    """Load a VAE (eval mode, float32) from ``path``.

    ``expect_*``: values the caller's config requires; a checkpoint that differs is refused with a
    CheckpointError naming both values. The returned module carries ``step``, ``metrics``,
    ``genome_config``, ``digest`` (the file's stored SHA-256, hex) and ``digests`` (``identities``: that
    digest and, for a converted version-1 file, the old file's) attributes; ``vae.latent_mean`` / ``vae.latent_std`` (d,) are its buffers.
    """
    path = Path(path)
    payload, digest = _read_with_digest(path)
    config = payload_config(path, payload)
    _check_expected(
        path, config, {"grid": expect_grid, "label_count": expect_label_count, "latent_size": expect_latent_size}
    )
    vae = VAE(config.model)
    state = {k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()}
    try:
        load_weights(vae, state)
    except RuntimeError as err:
        # weights of an older architecture under the same config keys
        first = str(err).strip().splitlines()[1].strip() if len(str(err).splitlines()) > 1 else str(err)
        raise CheckpointError(
            f"VAE checkpoint {path} does not fit this eco's VAE for its config ({first}); "
            "it was written by another version of eco.genome: retrain or re-export it"
        ) from err
    vae.to(device).eval()
    vae.digest = digest
    vae.digests = identities(payload, digest)
    vae.step = int(payload.get("step", 0))
    vae.metrics = dict(payload.get("metrics", {}))
    vae.genome_config = config
    return vae


def load_weights(vae: VAE, state: dict[str, torch.Tensor]) -> None:
    """``vae.load_state_dict(state)``; a checkpoint written before ``latent_basis`` existed has
    its latent stats in the network's own coordinates, i.e. the identity basis, and one written
    before ``logit_bias`` existed has no calibrated bias, i.e. zero."""
    if "latent_basis" not in state:
        state = {**state, "latent_basis": torch.eye(vae.config.latent_size)}
    if "logit_bias" not in state:
        state = {**state, "logit_bias": torch.zeros(vae.config.label_count)}
    vae.load_state_dict(state)


def training_payload(vae: VAE, config: GenomeConfig, step: int, metrics: dict, optimizer=None, half: bool = False) -> dict[str, Any]:
    """The payload of a checkpoint: weights (fp16 when ``half``; latent stats and the logit bias stay fp32), config, step."""
    state = {}
    for k, v in vae.state_dict().items():
        v = v.detach().cpu()
        state[k] = v.half() if half and v.is_floating_point() and not k.startswith("latent_") and k != "logit_bias" else v
    payload = {"config": to_dict(config), "step": int(step), "metrics": dict(metrics), "state_dict": state}
    if optimizer is not None:
        payload["optimizer"] = optimizer.state_dict()
    return payload

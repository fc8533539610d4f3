"""State files that cannot carry code: plain values and arrays, a JSON header, raw bytes, a SHA-256.

The run checkpoint (``checkpoints/last.pt``) is written in this format, so that a run directory
received from someone else cannot run code on ``--resume`` (a pickle, which ``torch.save`` writes,
can). Nothing here calls pickle, ``torch.load`` or ``eval``: reading a file only parses JSON and
copies bytes into arrays of a fixed set of numeric dtypes.

Layout::

    MAGIC (8 bytes) | SHA-256 of the rest (32 bytes) | header length n (8 bytes, little endian)
    | header: n bytes of UTF-8 JSON {"format", "tree", "arrays"} | blob: the arrays' raw bytes

``tree`` is the value with every array replaced by ``{"__array__": i}`` (``arrays[i]`` gives its
library ``numpy`` | ``torch`` | ``numpy-scalar``, dtype name, shape, byte range in the blob and,
for a Fortran-ordered numpy array, ``"order": "F"``: memory order is kept).
Tags keep what JSON cannot say: ``{"__tuple__": [...]}``, ``{"__dict__": [[key, value], ...]}``
(a dict with a non-string key, or a key starting with ``__``), ``{"__float__": "nan" | "inf" |
"-inf"}``, ``{"__range__": [start, stop, step]}``. Supported values: None, bool, int, float, str,
list, tuple, range, dict (str/int/float/bool/
None/tuple keys), numpy arrays and scalars of numeric or bool dtype, torch tensors (any device;
read back on the CPU). Anything else is refused when writing, so a state that cannot be stored
fails at the first save, not at a resume.

numpy only at import time; torch is imported when a tensor is written or read.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from eco.files import atomic_write_bytes

MAGIC = b"ECOSTAT\n"
_TAGS = ("__array__", "__tuple__", "__dict__", "__float__", "__range__")
NUMPY_DTYPES = frozenset(
    ["bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "float16", "float32", "float64"]
)
TORCH_DTYPES = frozenset(NUMPY_DTYPES | {"bfloat16"}) - {"uint16", "uint32", "uint64"}
MAX_DEPTH = 64
"""Deepest nesting of containers accepted (a run checkpoint nests about 8 deep)."""


class StateFileError(ValueError):
    """A state file is missing, damaged, of another kind, or holds something it may not."""


# ---- writing ---------------------------------------------------------------------------------------
def dumps(value: Any, format: str) -> bytes:
    """``value`` (see the module docstring for what it may hold) as the bytes of a state file."""
    arrays: list[dict[str, Any]] = []
    chunks: list[bytes] = []
    offset = [0]

    def add(library: str, dtype: str, shape: tuple[int, ...], data: bytes) -> dict[str, int]:
        arrays.append({"library": library, "dtype": dtype, "shape": list(shape), "offset": offset[0], "nbytes": len(data)})
        chunks.append(data)
        offset[0] += len(data)
        return {"__array__": len(arrays) - 1}

    def encode(v: Any, depth: int) -> Any:
        if depth > MAX_DEPTH:
            raise StateFileError(f"state nests deeper than {MAX_DEPTH} containers")
        if isinstance(v, (np.ndarray, np.generic)):  # before float: np.float64 is a float
            a = np.asarray(v)
            if a.dtype.name not in NUMPY_DTYPES:
                raise StateFileError(f"numpy dtype {a.dtype} cannot be stored (allowed: {', '.join(sorted(NUMPY_DTYPES))})")
            library = "numpy-scalar" if isinstance(v, np.generic) else "numpy"
            # memory order is kept: BLAS may round a product of a Fortran-ordered matrix
            # differently from its C-ordered copy, and resume must be bit for bit
            fortran = a.ndim > 1 and a.flags.f_contiguous and not a.flags.c_contiguous
            ref = add(library, a.dtype.name, a.shape, a.tobytes(order="F" if fortran else "C"))
            if fortran:
                arrays[-1]["order"] = "F"
            return ref
        if v is None or isinstance(v, (bool, str)):
            return v
        if isinstance(v, int):
            return int(v)
        if isinstance(v, float):
            return float(v) if math.isfinite(v) else {"__float__": repr(float(v))}
        if type(v).__module__.startswith("torch") and type(v).__name__ in ("Tensor", "Parameter"):
            return add("torch", *_tensor_bytes(v))
        if isinstance(v, tuple):
            return {"__tuple__": [encode(x, depth + 1) for x in v]}
        if isinstance(v, range):
            return {"__range__": [v.start, v.stop, v.step]}
        if isinstance(v, list):
            return [encode(x, depth + 1) for x in v]
        if isinstance(v, dict):
            if all(isinstance(k, str) and not k.startswith("__") for k in v):
                return {k: encode(x, depth + 1) for k, x in v.items()}
            for k in v:
                if not (k is None or isinstance(k, (str, int, float, bool, tuple))):
                    raise StateFileError(f"dict key of type {type(k).__name__} cannot be stored")
            return {"__dict__": [[encode(k, depth + 1), encode(x, depth + 1)] for k, x in v.items()]}
        raise StateFileError(f"a value of type {type(v).__module__}.{type(v).__qualname__} cannot be stored in a state file")

    tree = encode(value, 0)
    header = json.dumps({"format": format, "tree": tree, "arrays": arrays}, allow_nan=False, separators=(",", ":")).encode()
    body = len(header).to_bytes(8, "little") + header + b"".join(chunks)
    return MAGIC + hashlib.sha256(body).digest() + body


def _tensor_bytes(tensor) -> tuple[str, tuple[int, ...], bytes]:
    import torch

    t = tensor.detach().to("cpu").contiguous()
    name = str(t.dtype).removeprefix("torch.")
    if name not in TORCH_DTYPES:
        raise StateFileError(f"torch dtype {t.dtype} cannot be stored (allowed: {', '.join(sorted(TORCH_DTYPES))})")
    flat = t.reshape(-1)
    raw = flat.view(torch.uint8) if flat.dtype != torch.uint8 and flat.numel() else flat
    return name, tuple(t.shape), raw.numpy().tobytes() if flat.numel() else b""


def write(path: str | Path, value: Any, format: str) -> None:
    """``dumps(value, format)`` to ``path`` atomically (``eco.files.atomic_write``)."""
    atomic_write_bytes(path, dumps(value, format))


# ---- reading ---------------------------------------------------------------------------------------
def loads(raw: bytes, format: str, name: str = "state file") -> Any:
    """The value stored by ``dumps(value, format)``; ``StateFileError`` (naming ``name``) when the
    bytes are not such a file, are damaged (SHA-256 mismatch), or hold another ``format``."""
    if len(raw) < len(MAGIC) + 40 or raw[: len(MAGIC)] != MAGIC:
        what = "an older eco checkpoint (a pickle), which is not loaded because it could run code" if raw[:2] in (b"PK", b"\x80\x02") else "another kind of file"
        raise StateFileError(f"{name} is not an eco state file ({len(raw)} bytes, it does not start with {MAGIC!r}): it is {what}, or truncated")
    digest, body = raw[len(MAGIC) : len(MAGIC) + 32], raw[len(MAGIC) + 32 :]
    if hashlib.sha256(body).digest() != digest:
        raise StateFileError(f"{name} is damaged: its SHA-256 does not match the stored one ({len(raw)} bytes; truncated or bit-flipped)")
    n = int.from_bytes(body[:8], "little")
    if n > len(body) - 8:
        raise StateFileError(f"{name}: header length {n} exceeds the file")
    try:
        header = json.loads(body[8 : 8 + n].decode("utf-8"), parse_constant=_no_constant)
    except (ValueError, RecursionError) as err:
        raise StateFileError(f"{name}: header is not valid JSON ({err})") from None
    if not isinstance(header, dict) or header.get("format") != format:
        got = header.get("format") if isinstance(header, dict) else None
        raise StateFileError(f"{name} holds format {got!r}, expected {format!r}")
    blob = memoryview(body)[8 + n :]
    arrays = header.get("arrays")
    if not isinstance(arrays, list):
        raise StateFileError(f"{name}: header has no array table")
    cache: dict[int, Any] = {}

    def array(i: Any) -> Any:
        if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < len(arrays):
            raise StateFileError(f"{name}: array reference {i!r} is not in its table of {len(arrays)}")
        if i not in cache:
            cache[i] = _array(arrays[i], blob, name)
        return cache[i]

    def decode(v: Any, depth: int) -> Any:
        if depth > MAX_DEPTH:
            raise StateFileError(f"{name} nests deeper than {MAX_DEPTH} containers")
        if isinstance(v, list):
            return [decode(x, depth + 1) for x in v]
        if not isinstance(v, dict):
            return v
        if len(v) == 1 and next(iter(v)) in _TAGS:
            tag, inner = next(iter(v.items()))
            if tag == "__array__":
                return array(inner)
            if tag == "__float__":
                if inner not in ("nan", "inf", "-inf"):
                    raise StateFileError(f"{name}: {inner!r} is not a non-finite float")
                return float(inner)
            if not isinstance(inner, list):
                raise StateFileError(f"{name}: {tag} holds {type(inner).__name__}, expected a list")
            if tag == "__range__":
                if len(inner) != 3 or not all(isinstance(x, int) and not isinstance(x, bool) for x in inner) or inner[2] == 0:
                    raise StateFileError(f"{name}: {inner!r} is not a range's start, stop, step")
                return range(*inner)
            if tag == "__tuple__":
                return tuple(decode(x, depth + 1) for x in inner)
            out = {}
            for pair in inner:
                if not (isinstance(pair, list) and len(pair) == 2):
                    raise StateFileError(f"{name}: a __dict__ entry is not a [key, value] pair")
                key = decode(pair[0], depth + 1)
                if not (key is None or isinstance(key, (str, int, float, bool, tuple))):
                    raise StateFileError(f"{name}: dict key of type {type(key).__name__}")
                out[key] = decode(pair[1], depth + 1)
            return out
        if any(k.startswith("__") for k in v):
            raise StateFileError(f"{name}: unknown tag in {sorted(v)[:3]}")
        return {k: decode(x, depth + 1) for k, x in v.items()}

    return decode(header.get("tree"), 0)


def _no_constant(token: str) -> Any:
    raise ValueError(f"{token} is not allowed")


def _array(entry: Any, blob: memoryview, name: str) -> Any:
    try:
        library, dtype, shape = entry["library"], entry["dtype"], tuple(entry["shape"])
        offset, nbytes = entry["offset"], entry["nbytes"]
    except (TypeError, KeyError) as err:
        raise StateFileError(f"{name}: malformed array entry {str(entry)[:80]} ({err})") from None
    allowed = TORCH_DTYPES if library == "torch" else NUMPY_DTYPES
    if library not in ("numpy", "numpy-scalar", "torch") or dtype not in allowed:
        raise StateFileError(f"{name}: array of {library!r} dtype {dtype!r} is not allowed")
    if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape) or len(shape) > 32:
        raise StateFileError(f"{name}: array shape {list(shape)} is not a list of non-negative integers")
    if not (isinstance(offset, int) and isinstance(nbytes, int) and 0 <= offset and 0 <= nbytes and offset + nbytes <= len(blob)):
        raise StateFileError(f"{name}: array bytes {offset}+{nbytes} lie outside the {len(blob)}-byte blob")
    itemsize = 2 if dtype == "bfloat16" else np.dtype(dtype).itemsize
    if math.prod(shape) * itemsize != nbytes:
        raise StateFileError(f"{name}: array of shape {list(shape)} and dtype {dtype} needs {math.prod(shape) * itemsize} bytes, has {nbytes}")
    data = bytes(blob[offset : offset + nbytes])
    if library == "torch":
        import torch

        torch_dtype = getattr(torch, dtype)
        if nbytes == 0:
            return torch.zeros(shape, dtype=torch_dtype)
        raw = torch.frombuffer(bytearray(data), dtype=torch.uint8)
        return raw.view(torch_dtype).reshape(shape).clone()
    order = entry.get("order", "C") if isinstance(entry, dict) else "C"
    if order not in ("C", "F"):
        raise StateFileError(f"{name}: array order {order!r} is not C or F")
    a = np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape, order=order).copy(order=order)
    if library == "numpy-scalar":
        if a.shape != ():
            raise StateFileError(f"{name}: a numpy scalar of shape {a.shape}")
        return a[()]
    return a


def read(path: str | Path, format: str) -> Any:
    """``loads`` of the file at ``path``; ``StateFileError`` also when it does not exist."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise StateFileError(f"{path} cannot be read ({err.strerror or err})") from None
    return loads(raw, format, name=str(path))


def first_non_finite(value: Any, prefix: str = "") -> str | None:
    """The path (``a.b[2]``) of the first float array, tensor or number in ``value`` that holds a
    NaN or an infinity, depth first; None when all are finite. For weights and optimiser states,
    where such a value means a damaged or diverged file (a state file stores NaN faithfully)."""
    if isinstance(value, float):
        return None if math.isfinite(value) else prefix or "(the value)"
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":
        return None if np.isfinite(value).all() else prefix or "(the value)"
    if type(value).__module__.startswith("torch") and hasattr(value, "is_floating_point"):
        import torch

        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            return prefix or "(the value)"
        return None
    if isinstance(value, dict):
        items = [(f"{prefix}.{k}" if prefix else str(k), v) for k, v in value.items()]
    elif isinstance(value, (list, tuple)):
        items = [(f"{prefix}[{i}]", v) for i, v in enumerate(value)]
    else:
        return None
    for path, item in items:
        found = first_non_finite(item, path)
        if found is not None:
            return found
    return None

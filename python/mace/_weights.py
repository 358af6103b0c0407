"""Compact storage of shipped weights: float16, large matrices as int8 with per-row scales.

A packed state is a plain dict of tensors that ``torch.load(weights_only=True)`` reads:

- ``{"tensors": {name: float16 tensor}, "int8": {name: {"q": int8, "scale": float16}}}``.

Matrices (2-D) with at least :data:`INT8_MIN_ELEMENTS` entries are stored as symmetric int8
with one float16 scale per output row (``w ≈ q · scale``, ``scale = max|row| / 127``): the
decoder's 1024 → 6144 layer is 86% of a point-cloud VAE's weights, and quantising it this
way changed the held-out reconstruction Chamfer of the boxes prior from 2.7187 to 2.7191
(128 boxes) while halving the file. Everything else is float16.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from mace.errors import InputError

#: Version of the file layout written by :func:`save_weights` (1: float16 ``state_dict``).
FORMAT_VERSION = 2

#: Matrices at least this large are stored as int8 + per-row scales.
INT8_MIN_ELEMENTS = 65_536


def pack_state(state: Mapping[str, Tensor], *, int8: bool = True) -> dict[str, Any]:
    """A model's ``state_dict`` → the packed dict described in the module doc."""
    tensors: dict[str, Tensor] = {}
    quantised: dict[str, dict[str, Tensor]] = {}
    for name, value in state.items():
        v = value.detach().to("cpu")
        if int8 and v.is_floating_point() and v.ndim == 2 and v.numel() >= INT8_MIN_ELEMENTS:
            w = v.float()
            scale = (w.abs().amax(dim=1, keepdim=True) / 127.0).clamp_min(1e-12)
            scale = scale.half().float().clamp_min(6e-8)  # the scale actually stored
            q = torch.round(w / scale).clamp(-127, 127).to(torch.int8)
            quantised[name] = {"q": q.contiguous(), "scale": scale.half().contiguous()}
        elif v.is_floating_point():
            tensors[name] = v.half().contiguous()
        else:
            tensors[name] = v.contiguous()
    return {"tensors": tensors, "int8": quantised}


def unpack_state(packed: Mapping[str, Any]) -> dict[str, Tensor]:
    """The inverse of :func:`pack_state`: float32 tensors (non-float ones unchanged)."""
    if not isinstance(packed, Mapping) or "tensors" not in packed:
        raise InputError("packed: not a packed mace state (no 'tensors' entry)")
    out = {k: (v.float() if v.is_floating_point() else v) for k, v in packed["tensors"].items()}
    for name, entry in packed.get("int8", {}).items():
        out[name] = entry["q"].float() * entry["scale"].float()
    return out


def state_nbytes(packed: Mapping[str, Any]) -> int:
    """Bytes of tensor data in a packed state."""
    total = sum(v.numel() * v.element_size() for v in packed["tensors"].values())
    for entry in packed.get("int8", {}).values():
        total += sum(t.numel() * t.element_size() for t in entry.values())
    return total


def save_weights(
    path: str | os.PathLike[str],
    kind: str,
    config: Mapping[str, Any],
    state: Mapping[str, Tensor],
    metadata: Mapping[str, Any] | None = None,
    *,
    int8: bool = True,
) -> Path:
    """Write a weights file of format ``mace-{kind}/2`` (atomically) and return its path.

    The file is a plain dict — ``format``, ``config`` (the constructor arguments),
    ``mace_version``, ``metadata`` (how the weights were made) and ``packed`` (see
    :func:`pack_state`) — that :func:`read_weights` reads with ``weights_only=True``.
    """
    from mace import __version__

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": f"mace-{kind}/{FORMAT_VERSION}",
        "config": dict(config),
        "mace_version": str(__version__),
        "metadata": dict(metadata or {}),
        "packed": pack_state(state, int8=int8),
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def read_weights(
    path: str | os.PathLike[str], kind: str, map_location: str | torch.device = "cpu"
) -> tuple[dict[str, Any], dict[str, Tensor], dict[str, Any]]:
    """``(config, float32 state_dict, metadata)`` of a file written by :func:`save_weights`.

    Also reads version 1 files (a float16 ``state_dict``, no int8), so weights written by
    earlier releases keep loading.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such weights file")
    payload = torch.load(path, map_location=map_location, weights_only=True)
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt == f"mace-{kind}/1" and "state_dict" in payload:
        state = {
            k: (v.float() if v.is_floating_point() else v) for k, v in payload["state_dict"].items()
        }
    elif fmt == f"mace-{kind}/{FORMAT_VERSION}":
        state = unpack_state(payload["packed"])
    else:
        raise InputError(f"path: {path} is not a mace {kind} weights file (format {fmt!r})")
    metadata = dict(payload.get("metadata", {}))
    metadata.setdefault("mace_version", payload.get("mace_version"))
    metadata["format"] = fmt
    return dict(payload["config"]), state, metadata

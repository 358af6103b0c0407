"""Compact storage of shipped weights: float16, large matrices as int8 with per-row scales.

A packed state is a plain dict of tensors that ``torch.load(weights_only=True)`` reads:

- ``{"tensors": {name: float16 tensor}, "int8": {name: {"q": int8, "scale": float16}}}``.

Matrices (2-D) with at least :data:`INT8_MIN_ELEMENTS` entries are stored as symmetric int8
with one float16 scale per output row (``w ≈ q · scale``, ``scale = max|row| / 127``): the
decoder's 1024 → 6144 layer is 86% of a point-cloud VAE's weights, and quantising it this
way changed the held-out reconstruction Chamfer of the boxes prior from 2.7187 to 2.7191
(128 boxes) while halving the file. Everything else is float16.

A weights file is read as hostile until checked (:func:`read_weights`, :func:`build_model`):
a regular file of at most :data:`mace._saves.MAX_FILE_BYTES`, a torch zip archive (never a
legacy pickle) read with ``weights_only=True``, every entry type-checked, the model built
from its ``config`` only within a memory budget set by the tensors the file holds, and its
tensors compared with the model's by name, shape and dtype before they are copied in. Every
problem is a :class:`~mace.errors.FormatError` naming the file and the field.
"""

from __future__ import annotations

import inspect
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from torch.overrides import TorchFunctionMode

from mace.errors import FormatError, InputError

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
    from mace._core import __version__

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


def _plain(t: Any) -> bool:
    return isinstance(t, Tensor) and t.layout == torch.strided


def _tensor_dict(x: Any, path: Path, field: str) -> dict[str, Tensor]:
    if not isinstance(x, dict) or not all(isinstance(k, str) and _plain(v) for k, v in x.items()):
        raise FormatError(
            f"{path}: {field}: expected a dict of name → tensor, got {type(x).__name__}",
            path=str(path),
        )
    return x


def _float(t: Tensor) -> Tensor:
    return t.float() if t.is_floating_point() else t


def _unpack_checked(packed: Any, path: Path) -> dict[str, Tensor]:
    """:func:`unpack_state` of a packed state read from ``path``, every entry checked first
    (an int8 matrix's scales must be one per row: no broadcast to a larger tensor)."""
    if not isinstance(packed, dict):
        raise FormatError(f"{path}: packed: expected a dict, got {type(packed).__name__}",
                          path=str(path))  # fmt: skip
    tensors = _tensor_dict(packed.get("tensors"), path, "packed.tensors")
    quantised = packed.get("int8", {})
    if not isinstance(quantised, dict):
        raise FormatError(f"{path}: packed.int8: expected a dict, got {type(quantised).__name__}",
                          path=str(path))  # fmt: skip
    out = {k: _float(v) for k, v in tensors.items()}
    for name, entry in quantised.items():
        field = f"packed.int8[{str(name)[:60]!r}]"
        if not isinstance(name, str) or name in out or not isinstance(entry, dict):
            raise FormatError(f"{path}: {field}: expected a new name → {{q, scale}}",
                              path=str(path))  # fmt: skip
        q, scale = entry.get("q"), entry.get("scale")
        if not (_plain(q) and q.dtype == torch.int8 and q.ndim == 2):
            raise FormatError(f"{path}: {field}.q: expected a 2-D int8 tensor", path=str(path))
        if not (_plain(scale) and scale.is_floating_point() and scale.shape == (q.shape[0], 1)):
            raise FormatError(
                f"{path}: {field}.scale: expected a float tensor of shape ({q.shape[0]}, 1)",
                path=str(path),
            )
        out[name] = q.float() * scale.float()
    return out


def _config(x: Any, path: Path) -> dict[str, Any]:
    def plain(v: Any, depth: int) -> bool:
        if v is None or isinstance(v, (bool, int, float, str)):
            return not isinstance(v, int) or abs(v) < 2**63
        if isinstance(v, (list, tuple)) and depth < 3:
            return all(plain(e, depth + 1) for e in v)
        return False

    if not isinstance(x, dict):
        raise FormatError(f"{path}: config: expected a dict, got {type(x).__name__}",
                          path=str(path))  # fmt: skip
    for k, v in x.items():
        if not isinstance(k, str) or not k.isidentifier() or not plain(v, 0):
            raise FormatError(
                f"{path}: config[{str(k)[:60]!r}]: expected a constructor argument (numbers, "
                f"strings, lists), got {type(v).__name__}",
                path=str(path),
            )
    return dict(x)


def read_weights(
    path: str | os.PathLike[str],
    kind: str | tuple[str, ...],
    map_location: str | torch.device = "cpu",
) -> tuple[dict[str, Any], dict[str, Tensor], dict[str, Any]]:
    """``(config, float32 state_dict, metadata)`` of a file written by :func:`save_weights`.

    ``kind`` may be a tuple of kinds, any of which is accepted (``metadata["format"]`` says
    which the file is).

    Also reads version 1 files (a float16 ``state_dict``, no int8), so weights written by
    earlier releases keep loading.

    Raises:
        FormatError: ``path`` is missing, a directory, a FIFO or device, larger than
            :data:`mace._saves.MAX_FILE_BYTES`, not a torch zip archive of tensors and plain
            containers (legacy and pickled files are refused, nothing is unpickled), not a
            mace ``kind`` weights file, or has an entry of the wrong type (the message names
            the file and the entry).
    """
    from mace._saves import load_torch

    path = Path(path)
    payload = load_torch(path, map_location)
    fmt = payload.get("format") if isinstance(payload, dict) else None
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    if fmt in {f"mace-{k}/1" for k in kinds} and "state_dict" in payload:
        saved = _tensor_dict(payload["state_dict"], path, "state_dict")
        state = {k: _float(v) for k, v in saved.items()}
    elif fmt in {f"mace-{k}/{FORMAT_VERSION}" for k in kinds}:
        state = _unpack_checked(payload.get("packed"), path)
    else:
        got = fmt if isinstance(fmt, str) else type(fmt).__name__
        raise FormatError(
            f"path: {path} is not a mace {' or '.join(kinds)} weights file (format "
            f"{str(got)[:80]!r})",
            path=str(path),
        )
    config = _config(payload.get("config"), path)
    metadata = payload.get("metadata", {})
    if not isinstance(metadata, dict) or not all(isinstance(k, str) for k in metadata):
        raise FormatError(f"{path}: metadata: expected a dict, got {type(metadata).__name__}",
                          path=str(path))  # fmt: skip
    metadata = dict(metadata)
    version = payload.get("mace_version")
    metadata.setdefault("mace_version", version if isinstance(version, str) else None)
    metadata["format"] = fmt
    return config, state, metadata


# --------------------------------------------------------------------------------------------
# Building a model from a file's config, within a memory budget
# --------------------------------------------------------------------------------------------

#: Numbers a model built from a file may allocate beyond twice the numbers the file holds.
BUILD_SLACK = 1 << 22

_FACTORIES = frozenset(
    getattr(torch, name)
    for name in (
        "empty",
        "zeros",
        "ones",
        "full",
        "rand",
        "randn",
        "randint",
        "randperm",
        "empty_strided",
        "normal",
        "eye",
        "arange",
        "linspace",
        "logspace",
        "tensor",
        "as_tensor",
    )  # fmt: skip
    if hasattr(torch, name)
)


def _ints(x: Any) -> list[int] | None:
    if isinstance(x, torch.Size) or (
        isinstance(x, (list, tuple)) and all(isinstance(e, int) for e in x)
    ):
        return [int(e) for e in x]
    return None


def _numel(func: Any, args: tuple[Any, ...], kwargs: dict[str, Any]) -> int:
    """How many numbers a torch factory call asks for (0 where it cannot tell, e.g. data)."""
    if func in (torch.tensor, torch.as_tensor):  # data, not a size: its length, if a list
        data = args[0] if args else kwargs.get("data")
        return len(data) if isinstance(data, (list, tuple)) else 0
    if func in (torch.arange,):
        nums = [a for a in args if isinstance(a, (int, float)) and not isinstance(a, bool)]
        if not nums:
            return 0
        start, end, step = (0, nums[0], 1) if len(nums) == 1 else (*nums[:2], 1)
        if len(nums) > 2:
            step = nums[2]
        try:
            return max(0, math.ceil((end - start) / step)) if step else 0
        except (OverflowError, ValueError):
            return 1 << 62
    if func in (torch.linspace, torch.logspace):
        steps = kwargs.get("steps", args[2] if len(args) > 2 else 0)
        return int(steps) if isinstance(steps, int) else 0
    if func is torch.eye:
        dims = [a for a in args[:2] if isinstance(a, int)]
        return dims[0] * (dims[1] if len(dims) > 1 else dims[0]) if dims else 0
    if func is torch.randperm:
        return int(args[0]) if args and isinstance(args[0], int) else 0
    size = _ints(kwargs["size"]) if "size" in kwargs else None
    if size is None:
        for a in args:
            size = _ints(a)
            if size is not None:
                break
    if size is None:
        lead = []
        for a in args:
            if not isinstance(a, int) or isinstance(a, bool):
                break
            lead.append(a)
        size = lead if func not in (torch.full, torch.randint, torch.normal) else []
    return math.prod(max(0, d) for d in size) if size else 0


class _Budget(TorchFunctionMode):
    """Refuses torch factory calls once they ask for more than ``limit`` numbers in all."""

    def __init__(self, limit: int) -> None:
        super().__init__()
        self.limit, self.used = limit, 0

    def __torch_function__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None) -> Any:
        kwargs = kwargs or {}
        if func in _FACTORIES:
            self.used += _numel(func, args, kwargs)
            if self.used > self.limit:
                raise _OverBudget(self.used)
        return func(*args, **kwargs)


class _OverBudget(Exception):
    def __init__(self, used: int) -> None:
        super().__init__(used)
        self.used = used


def short(x: Any) -> str:
    text = repr(x)
    return text if len(text) <= 80 else text[:76] + " ..."


def build_model(
    cls: Callable[..., Any],
    config: dict[str, Any],
    state: dict[str, Tensor],
    path: str | os.PathLike[str],
    ignore: frozenset[str] = frozenset(),
) -> Any:
    """``cls(**config)`` with the tensors ``state`` loaded, for a ``config`` and ``state``
    read from ``path``: a :class:`FormatError` naming the file unless ``config`` holds only
    arguments of ``cls``, builds a model (of at most twice the numbers ``state`` holds plus
    :data:`BUILD_SLACK`: a config cannot make mace allocate more than the file warrants; its
    integers, sizes, are bounded by that number too, before anything is built)
    and ``state`` has exactly the model's entries (``ignore``: entries that derive from the
    config, dropped from ``state`` and recomputed), with the same shapes and kinds of dtype.
    """
    path = Path(path)
    name = getattr(cls, "__name__", "model")
    params = inspect.signature(cls).parameters
    if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(config) - set(params))
        if unknown:
            raise FormatError(f"{path}: config: {name} takes no argument {unknown[0]!r}",
                              path=str(path))  # fmt: skip
    held = sum(t.numel() for t in state.values())
    limit = 2 * held + BUILD_SLACK
    for key, value in config.items():  # a size (layers, points, widths) above the numbers held
        ints = value if isinstance(value, (list, tuple)) else [value]
        if any(isinstance(v, int) and abs(v) > limit for v in ints):
            raise FormatError(
                f"{path}: config[{key!r}]: expected integers of at most {limit:,} (sizes of "
                f"weights the file holds), got {short(value)}",
                path=str(path),
            )
    try:
        with _Budget(limit):
            model = cls(**config)
    except _OverBudget as e:
        raise FormatError(
            f"{path}: config: describes {name} weights of more than {e.used:,} numbers, but "
            f"the file holds {held:,}",
            path=str(path),
        ) from None
    except (InputError, TypeError, ValueError, RuntimeError, OverflowError, IndexError) as e:
        raise FormatError(f"{path}: config: does not build {name} weights ({str(e)[:200]})",
                          path=str(path)) from None  # fmt: skip
    state = {k: v for k, v in state.items() if k not in ignore}
    own = {k: v for k, v in model.state_dict().items() if k not in ignore}
    missing, extra = sorted(set(own) - set(state)), sorted(set(state) - set(own))
    if missing or extra:
        raise FormatError(
            f"{path}: does not match its config (missing {missing[:5]}, unexpected {extra[:5]})",
            path=str(path),
        )
    for k, v in own.items():
        saved = state[k]
        same_kind = saved.is_floating_point() if v.is_floating_point() else saved.dtype == v.dtype
        if saved.shape != v.shape or not same_kind:
            raise FormatError(
                f"{path}: {k}: expected {v.dtype} {tuple(v.shape)} (from its config), got "
                f"{saved.dtype} {tuple(saved.shape)}",
                path=str(path),
            )
    model.load_state_dict(state, strict=not ignore)
    return model

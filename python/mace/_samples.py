"""Sample batches as the engine and the domains handle them: a tensor or array ``(n, ...)``
or an indexable batch object with ``.points`` (see :class:`mace.Model`). Their length, rows
taken and parts joined, moving them to the CPU, concatenating them, the device their index
tensors go to, and their points as a tensor or an array. torch and numpy only (the
:class:`~mace.models.LatentSamples` case of :func:`take` and :func:`join` imports it when
called).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "concat",
    "cpu_points",
    "float64_numpy",
    "index_device",
    "join",
    "length",
    "points_numpy",
    "points_of",
    "take",
    "to_cpu",
]


def to_cpu(obj: Any) -> tuple[Any, bool]:
    """``obj`` on the CPU and whether it could be moved (tensors, dataclasses, ``.cpu()``)."""
    if isinstance(obj, Tensor):
        return obj.detach().cpu(), True
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {
            f.name: getattr(obj, f.name).detach().cpu()
            for f in dataclasses.fields(obj)
            if f.init and isinstance(getattr(obj, f.name), Tensor)
        }
        return dataclasses.replace(obj, **changes), True
    mover = getattr(obj, "cpu", None)
    if callable(mover):
        return mover(), True
    return obj, False


def concat(items: list[Any]) -> Any:
    """Concatenate sample batches; TypeError when the type does not allow it."""
    first = items[0]
    if len(items) == 1:
        return first
    if isinstance(first, Tensor):
        return torch.cat(items)
    cat = getattr(type(first), "cat", None)
    if callable(cat):
        return cat(items)
    if dataclasses.is_dataclass(first) and not isinstance(first, type):
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(first):
            if not f.init:
                continue
            values = [getattr(i, f.name) for i in items]
            if all(isinstance(v, Tensor) for v in values):
                changes[f.name] = torch.cat(values)
            elif all(v is values[0] for v in values):
                continue
            elif f.default is not dataclasses.MISSING:
                changes[f.name] = f.default  # e.g. a per-draw cache that no longer applies
            elif f.default_factory is not dataclasses.MISSING:
                changes[f.name] = f.default_factory()
            else:
                raise TypeError(f"field {f.name!r} differs between batches")
        return dataclasses.replace(first, **changes)
    raise TypeError(f"cannot concatenate {type(first).__name__}")


def index_device(x: Any) -> torch.device:
    """The device of the index tensors for ``x``: a tensor's own, the ``points`` field's of a
    batch object that has one, the CPU otherwise."""
    if isinstance(x, Tensor):
        return x.device
    pts = getattr(x, "points", None)
    return pts.device if isinstance(pts, Tensor) else torch.device("cpu")


def points_of(x: Any) -> Any:
    """The ``.points`` of a batch object that has them, ``x`` itself otherwise."""
    return getattr(x, "points", x)


def length(x: Any) -> int:
    """How many samples: ``len()`` of a batch object with ``.points``, the first dimension of
    a tensor or an array."""
    return len(x) if hasattr(x, "points") else int(x.shape[0])


def take(x: Any, index: Tensor) -> Any:
    """The rows ``index`` (a LongTensor) of samples: a draw with ``.points``, a tensor or an
    array. A :class:`~mace.models.LatentSamples` draw gives a copy without the draw's encoder
    cache (a kept part must not hold its batch); a batch object that cannot be indexed, the
    rows of its points."""
    from mace.models.vae import LatentSamples

    if isinstance(x, np.ndarray):
        return x[index.numpy()]
    if isinstance(x, LatentSamples):
        return LatentSamples(x.points[index], x.z[index])
    if isinstance(x, Tensor):
        return x[index]
    if hasattr(x, "points"):
        try:
            return x[index]
        except TypeError:  # not indexable: its points
            return torch.as_tensor(x.points)[index]
    return torch.as_tensor(x)[index]


def join(parts: list[Any]) -> Any:
    """One batch of the parts that :func:`take` kept: a LatentSamples without the encoder
    cache, an array, a tensor, or else the tensor of the parts' points (unlike
    :func:`concat`, which keeps a batch object's own type and cache)."""
    from mace.models.vae import LatentSamples

    first = parts[0]
    if isinstance(first, LatentSamples):
        return LatentSamples(torch.cat([p.points for p in parts]), torch.cat([p.z for p in parts]))
    if isinstance(first, np.ndarray):
        return np.concatenate(parts)
    if isinstance(first, Tensor):
        return torch.cat(parts)
    return torch.cat([torch.as_tensor(getattr(p, "points", p)) for p in parts])


def points_numpy(x: Any, dtype: Any = None) -> np.ndarray:
    """The points of ``x`` (its ``.points`` or itself) as a numpy array, detached and on the
    CPU; as ``dtype`` when one is given."""
    pts = getattr(x, "points", x)
    if hasattr(pts, "detach"):
        pts = pts.detach().cpu().numpy()
    return np.asarray(pts) if dtype is None else np.asarray(pts, dtype=dtype)


def cpu_points(x: Any) -> Tensor:
    """The points of ``x`` (its ``.points`` or itself: a tensor, an array or nested lists) as a
    contiguous float32 CPU tensor, detached."""
    pts = getattr(x, "points", x)
    if isinstance(pts, np.ndarray):
        pts = torch.from_numpy(np.require(pts, np.float32, ["C", "W"]))
    return torch.as_tensor(pts).detach().to("cpu", torch.float32).contiguous()


def float64_numpy(x: Any) -> np.ndarray:
    """Samples that are vectors (a tensor, an array or nested lists; e.g. joint
    configurations) as a float64 numpy array, detached and on the CPU."""
    return np.asarray(torch.as_tensor(x).detach().cpu().double())

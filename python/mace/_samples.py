"""Sample batches as the engine handles them: a tensor ``(n, ...)`` or an indexable batch
object (see :class:`mace.Model`). Moving them to the CPU, concatenating them, and the device
their index tensors go to. A leaf module: torch only.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import Tensor

__all__ = ["concat", "index_device", "to_cpu"]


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

"""A model's tensors as a save holds them: its ``state_dict`` (or, without one, its
``tunable_parameters()`` by position), the entries that differ from a prior's (a campaign's
checkpoints and the models that travel back from workers), and the checks and the restore
that put saved tensors back into a freshly built model."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from mace.errors import FormatError, InputError

__all__ = ["check_model", "model_delta", "model_state", "restore_model"]


def model_state(model: Any) -> tuple[str, dict[str, Tensor]]:
    if callable(getattr(model, "state_dict", None)) and callable(
        getattr(model, "load_state_dict", None)
    ):
        state = model.state_dict()
        return "state_dict", {
            k: (v.detach().cpu().clone() if isinstance(v, Tensor) else v) for k, v in state.items()
        }
    params = list(model.tunable_parameters())
    return "tunable_parameters", {str(i): p.detach().cpu().clone() for i, p in enumerate(params)}


def model_delta(model: Any, base: Any) -> tuple[str, dict[str, Tensor], bool]:
    """``model``'s tensors as :func:`model_state` gives them, but for a ``state_dict`` only
    the entries that differ from ``base``'s (a tuned latent prior differs from its prior in
    a few small tensors, not in its frozen decoder); the flag says whether it is partial."""
    kind, tensors = model_state(model)
    if kind != "state_dict" or type(base) is not type(model):
        return kind, tensors, False
    own = base.state_dict()
    changed = {
        k: t
        for k, t in tensors.items()
        if not (
            isinstance(t, Tensor)
            and isinstance(own.get(k), Tensor)
            and own[k].shape == t.shape
            and own[k].dtype == t.dtype
            and torch.equal(own[k].detach().cpu(), t)
        )
    }
    return kind, changed, True


def _same_kind(own: Tensor, saved: Tensor) -> bool:
    """Whether ``saved`` can be copied into ``own`` without losing its meaning: floats into
    floats (any precision), complex into complex, anything else of the very same dtype."""
    if own.is_complex() or saved.is_complex():
        return own.is_complex() and saved.is_complex()
    if own.is_floating_point():
        return saved.is_floating_point()
    return own.dtype == saved.dtype


def check_model(model: Any, kind: str, tensors: dict[str, Tensor], partial: bool = False) -> None:
    """Raise :class:`InputError` unless ``restore_model`` would succeed (touches nothing).
    ``partial``: ``tensors`` holds only the entries that differ from the model's."""
    if kind == "state_dict":
        if not callable(getattr(model, "load_state_dict", None)):
            raise InputError(
                f"model: a {type(model).__name__} has no load_state_dict, but the run was saved "
                "from a state_dict"
            )
        own = model.state_dict()
        missing = [] if partial else sorted(set(own) - set(tensors))
        extra = sorted(set(tensors) - set(own))
        if missing or extra:
            raise InputError(
                f"model: does not match the saved state (missing {missing[:5]}, "
                f"unexpected {extra[:5]})"
            )
        for k, v in own.items():
            if k not in tensors:
                continue
            saved = tensors[k]
            if isinstance(v, Tensor) and (
                not isinstance(saved, Tensor) or tuple(v.shape) != tuple(saved.shape)
            ):
                got = tuple(saved.shape) if isinstance(saved, Tensor) else type(saved).__name__
                raise InputError(
                    f"model: does not match the saved state: {k} has shape "
                    f"{tuple(v.shape)}, the saved run has {got}"
                )
            if isinstance(v, Tensor) and not _same_kind(v, saved):
                raise InputError(
                    f"model: does not match the saved state: {k} is {v.dtype}, the saved run "
                    f"has {saved.dtype}"
                )
        return
    if kind != "tunable_parameters":
        raise FormatError(f"unknown model_state {kind!r} in the saved result")
    if not callable(getattr(model, "tunable_parameters", None)):
        raise InputError(f"model: a {type(model).__name__} has no tunable_parameters()")
    params = list(model.tunable_parameters())
    if len(params) != len(tensors):
        raise InputError(
            f"model: has {len(params)} tunable parameters, the saved run has {len(tensors)}"
        )
    for i, p in enumerate(params):
        saved = tensors.get(str(i))
        if not isinstance(saved, Tensor) or p.shape != saved.shape:
            got = tuple(saved.shape) if isinstance(saved, Tensor) else None
            raise InputError(
                f"model: tunable parameter {i} has shape {tuple(p.shape)}, saved {got}"
            )
        if not _same_kind(p, saved):
            raise InputError(f"model: tunable parameter {i} is {p.dtype}, saved {saved.dtype}")


def restore_model(model: Any, kind: str, tensors: dict[str, Tensor], partial: bool = False) -> None:
    check_model(model, kind, tensors, partial)
    if kind == "state_dict":
        try:
            model.load_state_dict(tensors, strict=not partial)
        except (RuntimeError, KeyError, ValueError) as e:
            raise InputError(f"model: does not match the saved state: {e}") from e
        return
    with torch.no_grad():
        for i, p in enumerate(model.tunable_parameters()):
            p.copy_(tensors[str(i)])

"""The checks of what :func:`mace.tune` is given: the model and the task (duck-typed, once
before the run), the tunable parameters, and what the model and task return (the protocol
once on the first real call of each method, cheap shapes on every call). Also the error for
a loss that stopped being finite."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from mace import _validate
from mace.errors import InputError, SimulationError, TuningError

__all__ = [
    "as_scores",
    "check_draw",
    "check_duck",
    "check_fused_loss",
    "check_graph",
    "check_length",
    "check_log_prob",
    "check_reached",
    "divergence",
    "qualname",
    "tunable",
]


def qualname(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


def check_duck(obj: Any, name: str, methods: tuple[str, ...]) -> None:
    missing = [m for m in methods if not callable(getattr(obj, m, None))]
    if missing:
        wanted = ", ".join(f"{m}()" for m in methods)
        raise InputError(
            f"{name}: expected an object with the methods {wanted}, got "
            f"{type(obj).__name__}, which lacks " + ", ".join(missing)
        )


def tunable(model: Any, *, require_grad: bool) -> list[Tensor]:
    """``model.tunable_parameters()`` as a list, checked once before the run: tensors, and
    (``require_grad``: every method but ``"best"``) at least one, all leaves with
    ``requires_grad=True`` on one device."""
    what = "model.tunable_parameters"
    expected = "an iterable of leaf tensors with requires_grad=True (e.g. a list)"
    try:
        raw = model.tunable_parameters()
        if isinstance(raw, Tensor):  # iterating it would give its rows, not the tensor
            if require_grad:
                raise InputError(
                    f"{what}: expected {expected}, got a single tensor of shape {tuple(raw.shape)}"
                )
            raw = [raw]
        params = list(raw)
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001 - report any failure as a bad model
        raise InputError(f"{what}: failed: {type(e).__name__}: {e}") from e
    for i, p in enumerate(params):
        if not isinstance(p, Tensor):
            raise InputError(f"{what}: expected {expected}, got item {i}: {_validate.describe(p)}")
    if not require_grad:
        return params
    if not params:
        raise InputError(f"{what}: expected {expected}, got no tensors: nothing to tune")
    for i, p in enumerate(params):
        if not p.requires_grad:
            raise InputError(
                f"{what}: expected {expected}, got item {i} with requires_grad=False "
                "(frozen: call requires_grad_(True) on the tensors to tune)"
            )
        if not p.is_leaf:
            raise InputError(
                f"{what}: expected {expected}, got item {i}, a tensor computed from others "
                "(not a leaf: return the parameters themselves)"
            )
    devices = {p.device for p in params}
    if len(devices) > 1:
        raise InputError(
            f"{what}: expected tensors on one device, got tensors on several: {devices}"
        )
    return params


def divergence(step: int, loss: float, params: list[Tensor], lr: float) -> TuningError:
    """The error for a non-finite ``loss`` at ``step``: it blames the Adam step when the
    parameters are no longer finite, the model's ``log_prob`` otherwise."""
    bad = [i for i, p in enumerate(params) if not bool(torch.isfinite(p.detach()).all())]
    if bad:
        return TuningError(
            f"the Adam step (lr={lr:g}) made tunable parameter(s) {bad} non-finite by step "
            f"{step} (loss {loss}); use a smaller lr"
        )
    size = max((float(p.detach().abs().max()) for p in params if p.numel()), default=0.0)
    hint = f" after steps with lr={lr:g}: a smaller lr may help" if size > 1e6 else ""
    return TuningError(
        f"log_prob: returned non-finite values on the minibatch of step {step} (loss {loss}); "
        f"the tunable parameters are finite, up to |θ| = {size:.3g}{hint}"
    )


# Protocol checks. The engine checks what a model returns once, on the first real call of
# each method (the first draw, the first log_prob): a probe that calls nothing extra, so a
# seeded run stays the same run. Later calls keep only the cheap per-call shape checks.

#: What ``sample(n)`` (and ``sample_from_noise``) may return, in the wording of the errors.
_SAMPLES = "a torch.Tensor of shape ({n}, ...) or an indexable batch object (see mace.Model)"
#: Containers that are not sample batches: indexing them with a tensor of indices fails.
_NOT_BATCHES = (np.ndarray, np.generic, list, tuple, dict, set, frozenset, str, bytes)


def check_draw(x: Any, n: int, what: str = "model.sample") -> None:
    """The first draw of a run: a dense tensor of ``n`` rows, or a batch object with
    ``len`` and ``[index]`` — not a list, a tuple or a numpy array (the engine indexes
    draws with tensors of indices, and hands them to ``log_prob`` and ``task.score``)."""
    expected = _SAMPLES.format(n=n)
    if isinstance(x, Tensor):
        if x.is_nested or x.is_meta or x.layout != torch.strided:
            kind = "nested" if x.is_nested else "meta" if x.is_meta else str(x.layout)
            raise InputError(f"{what}: expected {expected}, got a {kind} tensor")
        if x.ndim == 0:
            raise InputError(f"{what}: expected {expected}, got a 0-d tensor")
        return
    cls = type(x)
    if isinstance(x, _NOT_BATCHES) or x is None or isinstance(x, (bool, int, float, complex)):
        hint = (
            " (convert it with torch.as_tensor)"
            if isinstance(x, (np.ndarray, list))
            else " (return a dataclass of tensors for several fields)"
            if isinstance(x, (tuple, dict))
            else ""
        )
        raise InputError(f"{what}: expected {expected}, got {_validate.describe(x)}{hint}")
    if not (
        callable(getattr(cls, "__len__", None)) and callable(getattr(cls, "__getitem__", None))
    ):
        raise InputError(
            f"{what}: expected {expected}, got {cls.__name__}, which lacks __len__ or __getitem__"
        )


def check_length(x: Any, n: int, step: int, what: str = "model.sample") -> None:
    """Every draw: ``n`` samples."""
    try:
        length = int(x.shape[0]) if isinstance(x, Tensor) else len(x)
    except (TypeError, IndexError) as e:
        raise InputError(
            f"{what}: expected {_SAMPLES.format(n=n)}, got {_validate.describe(x)}"
        ) from e
    if length != n:
        raise InputError(
            f"{what}: expected {n} samples (a tensor of shape ({n}, ...)), got {length} at "
            f"step {step}"
        )


def check_log_prob(lp: Any, n: int, context: str = "") -> None:
    """Every call: a tensor of shape ``(n,)`` (``context``: where, e.g. "the frozen prior's")."""
    if not isinstance(lp, Tensor) or lp.shape != (n,):
        where = f" ({context})" if context else ""
        raise InputError(
            f"model.log_prob: expected a tensor of shape ({n},), got "
            f"{_validate.describe(lp)}{where}"
        )


#: What ``log_prob`` must return for a gradient step, in the wording of the errors.
_LOG_PROB = (
    "a floating-point tensor of shape ({n},) that depends on model.tunable_parameters() "
    "(requires grad)"
)


def check_graph(lp: Any, n: int) -> None:
    """The first ``log_prob`` of a gradient step: ``(n,)`` floats with an autograd graph."""
    expected = _LOG_PROB.format(n=n)
    if not isinstance(lp, Tensor) or lp.shape != (n,):
        raise InputError(f"model.log_prob: expected {expected}, got {_validate.describe(lp)}")
    if not lp.is_floating_point():
        raise InputError(f"model.log_prob: expected {expected}, got dtype {lp.dtype}")
    if not lp.requires_grad:
        raise InputError(
            f"model.log_prob: expected {expected}, got a tensor without a graph (detached, "
            "computed under no_grad, or from tensors that are not tunable)"
        )


def check_reached(params: list[Tensor], what: str = "model.log_prob") -> None:
    """After the first backward: the gradient reached at least one tunable parameter (a
    ``log_prob`` with a graph that misses them all would leave Adam nothing to do)."""
    if all(p.grad is None for p in params):
        expected = (
            "a loss whose gradient reaches model.tunable_parameters()"
            if what == "model.nll_backward_"
            else _LOG_PROB.format(n="n")
        )
        raise InputError(
            f"{what}: expected {expected}, got a graph that reaches none of the "
            f"{len(params)} tunable parameters (their .grad is None after the backward pass)"
        )


def check_fused_loss(loss: Any) -> None:
    """The first ``nll_backward_``: a one-element floating-point tensor (the loss)."""
    if not (isinstance(loss, Tensor) and loss.ndim == 0 and loss.is_floating_point()):
        got = _validate.describe(loss)
        if isinstance(loss, Tensor) and loss.ndim == 0:
            got = f"dtype {loss.dtype}"
        raise InputError(
            "model.nll_backward_: expected a floating-point tensor of shape () (the loss "
            f"−mean log_prob(x)), got {got}"
        )


def as_scores(raw: Any, n: int, step: int, nan_policy: str) -> tuple[Tensor, int]:
    """Validate ``task.score`` output; returns float64 scores and the number of bad ones."""
    if isinstance(raw, Tensor):
        s = raw.detach()
        if s.is_nested or s.is_meta:
            kind = "nested" if s.is_nested else "meta (data-less)"
            raise SimulationError(f"task.score returned a {kind} tensor at step {step}")
        if s.layout != torch.strided:  # sparse
            s = s.to_dense()
        s = s.resolve_conj().resolve_neg()
    else:
        try:
            arr = np.asarray(raw)
            if not arr.dtype.isnative:  # big-endian scores: numbers all the same
                arr = arr.astype(arr.dtype.newbyteorder("="))
            s = torch.as_tensor(arr)
        except (TypeError, ValueError, RuntimeError) as e:
            raise SimulationError(
                f"task.score must return a tensor or array of shape ({n},), got "
                f"{type(raw).__name__} at step {step} ({e})"
            ) from e
    if s.shape != (n,):
        raise SimulationError(
            f"task.score returned shape {tuple(s.shape)} at step {step}; expected ({n},), "
            "one score per sample"
        )
    if s.is_complex() or not (s.is_floating_point() or s.dtype == torch.bool or is_int(s)):
        raise SimulationError(f"task.score returned dtype {s.dtype} at step {step}")
    s = s.to(torch.float64)
    finite = torch.isfinite(s)
    bad = ~finite | (s < 0) | (s > 1)
    n_bad = int(bad.sum())
    if n_bad:
        if nan_policy == "raise":
            n_nan = int(torch.isnan(s).sum())
            n_inf = int(torch.isinf(s).sum())
            raise SimulationError(
                f"task.score returned {n_bad} bad scores of {n} at step {step}: {n_nan} NaN, "
                f"{n_inf} inf, {n_bad - n_nan - n_inf} outside [0, 1]; scores must be finite "
                "and in [0, 1] (pass nan_policy='zero' to count them as 0)"
            )
        s = s.masked_fill(bad, 0.0)
    return s, n_bad


def is_int(t: Tensor) -> bool:
    return not t.is_floating_point() and not t.is_complex() and t.dtype != torch.bool

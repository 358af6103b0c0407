"""Argument checks shared by every public function: one wording, the argument's name first.

Every check raises :class:`mace.InputError` (a :class:`ValueError`) with a message of the form
``"<name>: expected <what>, got <value>"``, so users (and tests) can rely on the message
starting with the argument's name. Checks return the value normalised (``int``, ``float``,
a float64 numpy array), so callers write ``steps = positive_int("steps", steps)``.
"""

from __future__ import annotations

import math
import numbers
import sys
from collections.abc import Iterable
from typing import Any

import numpy as np

from mace.errors import InputError

__all__ = [
    "bounded_int",
    "choice",
    "describe",
    "fail",
    "fail_dtype",
    "fail_shape",
    "finite_real",
    "int_at_least",
    "nonneg_int",
    "nonneg_real",
    "plain_tensor",
    "positive_int",
    "positive_int_at_most",
    "positive_real",
    "real_in",
    "seed",
    "vector",
]


def fail(name: str, expected: str, got: Any) -> InputError:
    """The error ``"<name>: expected <expected>, got <got!r>"`` (to ``raise``)."""
    return InputError(f"{name}: expected {expected}, got {got!r}")


def fail_shape(name: str, expected: str, shape: Any) -> InputError:
    """The error ``"<name>: expected <expected>, got shape <shape>"`` (to ``raise``).

    ``expected`` is the whole expectation, e.g. ``"shape (B, N, 3)"`` or ``"3 columns"``.
    """
    return InputError(f"{name}: expected {expected}, got shape {tuple(shape)}")


def fail_dtype(name: str, expected: str, dtype: Any) -> InputError:
    """The error ``"<name>: expected <expected>, got dtype <dtype>"`` (to ``raise``)."""
    return InputError(f"{name}: expected {expected}, got dtype {dtype}")


def describe(value: Any) -> str:
    """A short description of what a callback returned, for the "got …" of a message:
    ``"list of length 3"``, ``"numpy.ndarray of shape (4, 2)"``, ``"float 0.5"``,
    ``"tensor of shape (4,)"``, ``"None"``, or the type's name."""
    if value is None:
        return "None"
    if "torch" in sys.modules and isinstance(value, sys.modules["torch"].Tensor):
        return f"tensor of shape {tuple(value.shape)}"
    if isinstance(value, np.ndarray):
        return f"numpy.ndarray of shape {value.shape}"
    if isinstance(value, np.generic):
        return f"numpy.{type(value).__name__} {value!r}"
    if isinstance(value, (bool, numbers.Number)):
        return f"{type(value).__name__} {value!r}"
    if isinstance(value, (list, tuple, dict, set, frozenset, str, bytes)):
        return f"{type(value).__name__} of length {len(value)}"
    return type(value).__name__


def positive_int_at_most(name: str, value: Any, hi: int, what: str = "a positive int") -> int:
    """``value`` as an ``int`` in ``[1, hi]`` (any integral type; bools refused), refused as
    ``"<name>: expected <what> ≤ <hi>, got <value>"`` — one wording for both ends."""
    if not _is_int(value) or not 1 <= value <= hi:
        raise fail(name, f"{what} ≤ {hi}", value)
    return int(value)


def _is_int(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Integral)


def int_at_least(name: str, value: Any, minimum: int) -> int:
    """``value`` as an ``int`` ≥ ``minimum`` (bools are refused)."""
    if not _is_int(value) or value < minimum:
        raise fail(name, f"an integer ≥ {minimum}", value)
    return int(value)


def int_in(name: str, value: Any, lo: int, hi: int) -> int:
    """``value`` as an ``int`` in ``[lo, hi]`` (bools are refused)."""
    if not _is_int(value) or not lo <= value <= hi:
        raise fail(name, f"an integer in [{lo}, {hi}]", value)
    return int(value)


def positive_int(name: str, value: Any) -> int:
    """``value`` as an ``int`` ≥ 1."""
    return int_at_least(name, value, 1)


def nonneg_int(name: str, value: Any) -> int:
    """``value`` as an ``int`` ≥ 0."""
    return int_at_least(name, value, 0)


def finite_real(name: str, value: Any) -> float:
    """``value`` as a finite ``float`` (bools and non-numbers are refused)."""
    return _real_or_fail(name, value, "a finite number")


def positive_real(name: str, value: Any) -> float:
    """``value`` as a finite ``float`` > 0."""
    v = _real_or_fail(name, value, "a finite number > 0")
    if not v > 0:
        raise fail(name, "a finite number > 0", value)
    return v


def nonneg_real(name: str, value: Any) -> float:
    """``value`` as a finite ``float`` ≥ 0."""
    v = _real_or_fail(name, value, "a finite number ≥ 0")
    if not v >= 0:
        raise fail(name, "a finite number ≥ 0", value)
    return v


def real_in(
    name: str,
    value: Any,
    lo: float,
    hi: float,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """``value`` as a finite ``float`` in the interval ``lo .. hi`` (closed unless told)."""
    left, right = ("(" if lo_open else "["), (")" if hi_open else "]")
    what = f"a number in {left}{lo:g}, {hi:g}{right}"
    v = _real_or_fail(name, value, what)
    if (v <= lo if lo_open else v < lo) or (v >= hi if hi_open else v > hi):
        raise fail(name, what, value)
    return v


def _real_or_fail(name: str, value: Any, what: str) -> float:
    """A real number as a finite ``float``; bools, non-numbers, NaN, inf and integers too
    large for a float64 are refused as ``what``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise fail(name, what, value)
    try:
        v = float(value)
    except (OverflowError, ValueError, TypeError):  # e.g. an int beyond float64
        raise fail(name, what, value) from None
    if not math.isfinite(v):
        raise fail(name, what, value)
    return v


def bounded_int(name: str, value: Any, lo: int, hi: int, above: str) -> int:
    """``value`` as an ``int`` in ``[lo, hi]``, of any size on input (bools are refused).

    Below ``lo`` (or not an integer) it is refused as "an integer ≥ lo"; above ``hi`` with
    ``above`` as the expectation (e.g. "an integer no larger than the cloud (5 points)").
    """
    if not _is_int(value) or value < lo:
        raise fail(name, f"an integer ≥ {lo}", value)
    if value > hi:
        raise fail(name, above, value)
    return int(value)


def choice(name: str, value: Any, options: Iterable[Any]) -> Any:
    """``value`` if it is one of ``options``."""
    opts = tuple(options)
    if not isinstance(value, (str, int, float, type(None))) or value not in opts:
        listed = ", ".join(repr(o) for o in opts)
        raise fail(name, f"one of {listed}", value)
    return value


def seed(name: str, value: Any) -> int:
    """A seed: an integer in ``[-2**63, 2**64)``."""
    if not _is_int(value) or not -(2**63) <= value < 2**64:
        raise fail(name, "an integer seed in [-2**63, 2**64)", value)
    return int(value)


def vector(name: str, value: Any, size: int = 3) -> np.ndarray:
    """``value`` as a finite float64 array of shape ``(size,)`` (a point, a direction)."""
    if "torch" in sys.modules and isinstance(value, sys.modules["torch"].Tensor):
        value = plain_tensor(value, name).double().numpy()
    try:
        raw = np.asarray(value)
        if raw.dtype.kind not in "fiu":  # complex, bool, strings, objects: not coordinates
            raise TypeError
        arr = raw.astype(np.float64)
    except (TypeError, ValueError, OverflowError):
        raise fail(name, f"{size} finite numbers", value) from None
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise fail(name, f"{size} finite numbers", value)
    return arr


def rng(name: str, seed: Any) -> np.random.Generator:
    """A numpy Generator from ``seed``: a Generator (used as it is), None (fresh entropy) or
    a non-negative integer; anything else is refused, naming ``name``."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is not None and (not _is_int(seed) or seed < 0):
        raise fail(name, "a non-negative integer seed, a numpy Generator or None", seed)
    return np.random.default_rng(None if seed is None else int(seed))


#: The most points a generator makes in one call (all clouds together): 1.2 GB of float32.
MAX_POINTS = 10**8


def cloud_count(n: Any, points: Any) -> tuple[int, int]:
    """``(n, points)`` of a generator: ``n`` ≥ 0 clouds of ``points`` ≥ 1 points, at most
    :data:`MAX_POINTS` in all."""
    n = bounded_int("n", n, 0, MAX_POINTS, f"an integer ≤ {MAX_POINTS}")
    points = bounded_int("points", points, 1, MAX_POINTS, f"an integer ≤ {MAX_POINTS}")
    if n * points > MAX_POINTS:
        raise fail("points", f"n · points ≤ {MAX_POINTS} (n = {n})", points)
    return n, points


def plain_tensor(x: Any, arg: str, cpu: bool = True) -> Any:
    """A detached, dense, strided tensor (on the CPU unless ``cpu`` is False) with its
    negative/conjugate bits resolved (what ``.numpy()`` accepts); meta and nested tensors,
    which hold no plain data, are refused."""
    import torch

    if x.is_meta or x.device.type == "meta":
        raise fail(arg, "a tensor with data (not on the meta device)", "a meta tensor")
    if x.is_nested:
        raise fail(arg, "a regular tensor", "a nested tensor")
    t = x.detach()
    if t.layout != torch.strided:
        t = t.to_dense()
    if cpu and t.device.type != "cpu":
        t = t.cpu()
    return t.resolve_conj().resolve_neg()

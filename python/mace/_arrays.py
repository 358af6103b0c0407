"""Array conversion at the boundary between user data and the Rust core.

Every scorer accepts numpy arrays, CPU (or CUDA) torch tensors and array-likes. They are
converted at most once to a C-contiguous float32/float64 numpy array that the extension
borrows zero-copy; results are handed back in the kind the caller gave (torch in, torch
out, on the caller's device).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from mace import _validate
from mace._validate import plain_tensor as _plain_tensor
from mace.errors import InputError

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


@dataclass(frozen=True)
class Origin:
    """Where an input came from, so that results can go back the same way."""

    torch: bool
    device: Any = None

    def back(self, array: np.ndarray) -> Any:
        """Return ``array`` as the kind of object the caller passed in."""
        if not self.torch:
            return array
        import torch

        out = torch.from_numpy(array)
        if self.device is not None and self.device.type != "cpu":
            out = out.to(self.device)
        return out


def _is_tensor(x: Any) -> bool:
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def float_array(x: Any, arg: str, dtype: np.dtype | None = None) -> tuple[np.ndarray, Origin]:
    """``x`` as a C-contiguous float32/float64 numpy array (one conversion at most).

    float32 and float64 are kept, in native byte order (or cast to ``dtype`` when given);
    float16, bfloat16 and 8/16-bit integers become float32, 32/64-bit integers float64, so
    nothing is narrowed into a wrong answer. Sparse tensors are made dense and negative-bit
    views resolved; bool, complex, non-numeric data and meta or nested tensors raise
    :class:`~mace.InputError` naming ``arg``.
    """
    if _is_tensor(x):
        import torch

        origin = Origin(torch=True, device=x.device)
        t = _plain_tensor(x, arg)
        if t.dtype in (torch.bool, torch.complex64, torch.complex128) or t.is_complex():
            raise _validate.fail_dtype(arg, "a real-valued float tensor", t.dtype)
        if t.dtype not in (torch.float32, torch.float64):
            exact64 = t.dtype in (torch.int32, torch.int64, torch.uint32, torch.uint64)
            t = t.to(torch.float64 if exact64 else torch.float32)
        arr = t.numpy()
    else:
        origin = Origin(torch=False)
        try:
            arr = np.asarray(x)
        except (TypeError, ValueError) as e:
            raise InputError(
                f"{arg}: expected a numeric array, got a {type(x).__name__} numpy cannot "
                f"convert ({e})"
            ) from e
    kind = arr.dtype.kind
    if kind not in "fiu":
        raise _validate.fail_dtype(arg, "a real-valued numeric array", arr.dtype)
    want = dtype if dtype is not None else _float_for(arr.dtype)
    with np.errstate(over="ignore"):  # values beyond float32 become inf: refused as such
        return np.ascontiguousarray(arr, dtype=want), origin


def _float_for(dtype: np.dtype) -> np.dtype:
    """The float dtype an input of ``dtype`` is computed in, never narrowing: float32 and
    float64 in either byte order stay (in native order), float16 and small integers become
    float32, 32- and 64-bit integers float64 (exact up to 2**53)."""
    if dtype.kind == "f" and dtype.itemsize >= 8:
        return np.dtype(np.float64)
    if dtype.kind in "iu" and dtype.itemsize >= 4:
        return np.dtype(np.float64)
    return np.dtype(np.float32)


def bool_array(x: Any, arg: str) -> np.ndarray:
    """``x`` as a C-contiguous numpy bool array; other dtypes raise InputError."""
    if _is_tensor(x):
        x = _plain_tensor(x, arg).numpy()
    arr = np.asarray(x)
    if arr.dtype != np.bool_:
        raise _validate.fail_dtype(arg, "a bool array", arr.dtype)
    return np.ascontiguousarray(arr)


def clouds(x: Any, arg: str, dtype: np.dtype | None = None) -> tuple[np.ndarray, Origin, bool]:
    """A batch of 3-D point clouds ``(B, N, 3)``; a single cloud ``(N, 3)`` gets a batch axis.

    Returns the array, its origin and whether the input was a single cloud.
    """
    arr, origin = float_array(x, arg, dtype)
    if arr.ndim not in (2, 3):
        raise _validate.fail_shape(arg, "shape (B, N, 3) or (N, 3)", arr.shape)
    if arr.shape[-1] != 3:
        raise _validate.fail_shape(arg, "last dimension 3 (xyz)", arr.shape)
    single = arr.ndim == 2
    return (arr[None] if single else arr), origin, single


def cloud_pair(
    a: Any, a_name: str, b: Any, b_name: str
) -> tuple[np.ndarray, Origin, bool, np.ndarray]:
    """Two clouds for one kernel (:func:`clouds` each), in the wider of their float dtypes:
    float64 when either is float64, so that neither is narrowed. Returns ``a`` (with a batch
    axis), its origin, whether it was a single cloud, and ``b`` as given (2-D or 3-D)."""
    x, origin, single = clouds(a, a_name)
    y, _, _ = clouds(b, b_name)
    if y.shape[0] == 1 and np.ndim(b) == 2:
        y = y[0]
    if x.dtype != y.dtype:
        x, y = x.astype(np.float64), y.astype(np.float64)
    return x, origin, single, y

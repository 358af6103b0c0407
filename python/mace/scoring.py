"""Batched scorers backed by the Rust core.

Every function takes the whole batch in one call, runs multi-threaded with the GIL
released, and borrows float32/float64 C-contiguous numpy input without copying. Torch
tensors are accepted too (on any device; they are moved to the CPU once) and results come
back as tensors on the same device.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mace import _core
from mace._arrays import bool_array, clouds
from mace.collision import ArmCheck, ArmChecker, Box
from mace.errors import InputError

__all__ = ["ArmCheck", "ArmChecker", "Box", "chamfer_k", "knn", "simd_level"]


def chamfer_k(
    samples: Any,
    target: Any,
    k: int = 5,
    one_sided: bool = False,
    sample_mask: Any | None = None,
) -> Any:
    r"""k-wise Chamfer distance of each sample cloud to the target (MACE appendix C).

    .. math::

        CD_k(P, Q) = \frac1k \sum_{p\in P}\sum_{q\in kNN_Q(p)} \|p-q\|^2
                   + \frac1k \sum_{q\in Q}\sum_{p\in kNN_P(q)} \|q-p\|^2

    Squared distances, summed over points, averaged over the ``k`` nearest neighbours. Exact
    (a brute-force kernel; no approximate search).

    Args:
        samples: ``(B, N, 3)`` clouds, or one ``(N, 3)`` cloud.
        target: ``(M, 3)`` cloud shared by the batch, or ``(B, M, 3)``, one per sample.
        k: neighbours per point, ``1 ≤ k ≤ N`` (and ``k ≤ M`` unless ``one_sided``).
        one_sided: keep only the target→sample term — for partial observations: every
            observed point must be explained, unobserved parts of a sample cost nothing.
        sample_mask: optional ``(B, N)`` (or ``(N,)``) bool array; only masked-in points of
            each sample take part, as queries and as neighbours. A sample with fewer than
            ``k`` masked-in points gets ``+inf``.

    Returns:
        ``(B,)`` distances — ``(1,)`` for a single cloud — in the dtype of ``samples``
        (float32 or float64); a numpy array, or a torch tensor if ``samples`` was one.

    Raises:
        InputError: wrong shapes or dtypes, empty clouds, NaN/inf, ``k`` out of range, a
            mask of the wrong shape.
    """
    s, origin, single = clouds(samples, "samples")
    t, _, _ = clouds(target, "target", dtype=s.dtype)
    if t.shape[0] == 1 and np.ndim(target) == 2:
        t = t[0]
    mask = None
    if sample_mask is not None:
        mask = bool_array(sample_mask, "sample_mask")
        if single and mask.ndim == 1:
            mask = mask[None]
    _check_int(k, "k")
    out = _core.chamfer_k(s, t, int(k), bool(one_sided), mask)
    return origin.back(out)


def knn(query: Any, reference: Any, k: int) -> Any:
    """Indices of the ``k`` nearest reference points of every query point, nearest first.

    Exact, from the same kernel as :func:`chamfer_k`. Meant for training losses: find the
    neighbours here (no gradient needed), gather them in torch and differentiate the
    distances there.

    Args:
        query: ``(B, N, 3)`` clouds or one ``(N, 3)`` cloud.
        reference: ``(M, 3)`` shared by the batch, or ``(B, M, 3)``, one per query cloud.
        k: ``1 ≤ k ≤ M``.

    Returns:
        int64 indices into the reference cloud, ``(B, N, k)`` — ``(N, k)`` for a single
        query cloud; numpy, or a torch tensor (same device) if ``query`` was one.
    """
    q, origin, single = clouds(query, "query")
    r, _, _ = clouds(reference, "reference", dtype=q.dtype)
    if r.shape[0] == 1 and np.ndim(reference) == 2:
        r = r[0]
    _check_int(k, "k")
    out = _core.knn(q, r, int(k))
    return origin.back(out[0] if single else out)


def simd_level() -> str:
    """The instruction set the kernels run with on this CPU: avx512, avx2 or baseline."""
    return _core.simd_level()


def _check_int(value: Any, arg: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{arg}: expected an integer, got {value!r}")

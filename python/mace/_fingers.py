"""The finger layouts of the grasp experiment: unit directions ``(F, 3)`` along which the
fingers close. Shared by the contacts files (:mod:`mace.data.io`), the grasp task
(:mod:`mace.tasks.grasp`, which re-exports them) and the CVAE's training data.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mace import _validate
from mace._arrays import float_array

__all__ = ["DEFAULT_FINGERS", "OOD_FINGERS", "finger_layout"]

_S = 1.0 / math.sqrt(2.0)
_DIAGONALS = [[_S, _S, 0.0], [_S, -_S, 0.0], [-_S, _S, 0.0], [-_S, -_S, 0.0]]

#: The training layout: four horizontal diagonals and a finger onto the nose (moving −x).
DEFAULT_FINGERS: np.ndarray = np.array([*_DIAGONALS, [-1.0, 0.0, 0.0]])
#: The out-of-distribution layout: the same diagonals and a finger onto the tail (moving +x).
OOD_FINGERS: np.ndarray = np.array([*_DIAGONALS, [1.0, 0.0, 0.0]])


def finger_layout(fingers: str | Any) -> np.ndarray:
    """Unit finger directions ``(F, 3)`` float64 of ``"default"``, ``"ood"`` or an array."""
    if isinstance(fingers, str):
        if fingers == "default":
            return DEFAULT_FINGERS.copy()
        if fingers == "ood":
            return OOD_FINGERS.copy()
        raise _validate.fail("fingers", "'default', 'ood' or an (F, 3) array", fingers)
    d, _ = float_array(fingers, "fingers", dtype=np.dtype(np.float64))
    if d.ndim != 2 or d.shape[1] != 3 or d.shape[0] == 0:
        raise _validate.fail("fingers", "shape (F, 3) with F ≥ 1", tuple(d.shape))
    finite = np.isfinite(d).all(axis=1)
    top = np.abs(np.where(finite[:, None], d, 0.0)).max(axis=1)
    if not finite.all() or np.any(top == 0):
        raise _validate.fail(
            "fingers", "finite directions of nonzero length", d[~finite | (top == 0)].tolist()
        )
    with np.errstate(over="ignore", under="ignore"):
        norm = np.linalg.norm(d, axis=1)
    # a direction whose squares overflow (1e308) or underflow (1e-200) is scaled to unit
    # max-norm first; every other one is divided by its norm as it always was (bit for bit)
    odd = ~np.isfinite(norm) | (norm < 1e-150)
    if odd.any():
        d = d.copy()
        d[odd] /= top[odd, None]
        norm[odd] = np.linalg.norm(d[odd], axis=1)
    return d / norm[:, None]

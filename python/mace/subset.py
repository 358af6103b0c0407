"""Kept for one release: subset simulation lives in :mod:`mace.inference.subset` now."""

from __future__ import annotations

from mace.inference.subset import (
    MAX_NOISE,
    MAX_NOISE_DIM,
    STALL_TOL,
    TARGET_ACCEPTANCE,
    Subset,
    has_noise_map,
    noise_dim,
)

# fmt: off
__all__ = ["MAX_NOISE", "MAX_NOISE_DIM", "STALL_TOL", "TARGET_ACCEPTANCE", "Subset",
           "has_noise_map", "noise_dim"]
# fmt: on

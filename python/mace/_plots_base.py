"""What every figure of :mod:`mace.plots` shares: its colours, titles wrapped to a width,
the lazily imported pyplot (Agg where there is no display) and the finite points of a cloud.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

GREY = "#8c8c8c"
ORANGE = "#f28e2b"
RED = "#d62728"


def _wrap(text: str, width_in: float, fontsize: float) -> str:
    """``text`` broken into lines that fit ``width_in`` inches at ``fontsize`` points."""
    import textwrap

    chars = max(int(width_in * 72 / (0.55 * fontsize)), 20)
    return "\n".join(textwrap.fill(line, chars) for line in text.split("\n"))


def _pyplot() -> Any:
    import matplotlib

    if not os.environ.get("DISPLAY") and matplotlib.get_backend().lower() not in ("agg", "pdf"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finite(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return points[np.all(np.isfinite(points), axis=1)]

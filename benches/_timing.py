"""Timing helpers shared by the side-by-side benchmark scripts (run from this folder)."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    """Best wall time of ``repeat`` runs (after one warm-up) and the last result."""
    out = fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def row(name: str, secs: float, ref: float, err: float | None, digits: int = 1) -> str:
    """One markdown table row: time in ms, ratio to the reference, and an error column."""
    e = "" if err is None else f"{err:.1e}"
    return f"| {name:<34} | {secs * 1e3:>9.{digits}f} | {secs / ref:>8.1f}× | {e:>12} |"

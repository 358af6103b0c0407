"""Plain-text reports: aligned tables and timing lines, for every domain's demo and eval.

A table is ``{column: {row: value}}``; a value is a number or a ``(mean, std)`` pair, printed
``mean ± std``. Columns are methods (prior, MACE, ...), rows are metrics.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["format_table", "format_timing", "print_table", "tuning_timing"]

Cell = float | tuple[float, float]


def _cell(value: Any) -> str:
    if isinstance(value, tuple):
        mean, std = value
        return f"{mean:.3g} ± {std:.2g}"
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{value:.4g}"


def format_table(rows: Mapping[str, Mapping[str, Cell]], title: str = "") -> str:
    """``{column: {metric: value}}`` as an aligned text table under ``title``.

    Metrics are listed in the order they first appear in any column; a column without a
    metric shows ``—``.
    """
    cols = list(rows)
    metrics: list[str] = []
    for c in cols:
        metrics.extend(m for m in rows[c] if m not in metrics)
    cells = {c: {m: _cell(rows[c].get(m)) for m in metrics} for c in cols}
    width = max((len(m) for m in metrics), default=0) + 2
    colw = max(
        [12] + [len(c) + 2 for c in cols] + [len(s) + 2 for d in cells.values() for s in d.values()]
    )
    lines = [title] if title else []
    lines.append("".ljust(width) + "".join(c.rjust(colw) for c in cols))
    for m in metrics:
        lines.append(m.ljust(width) + "".join(cells[c][m].rjust(colw) for c in cols))
    return "\n".join(lines)


def print_table(rows: Mapping[str, Mapping[str, Cell]], title: str = "") -> None:
    """Print :func:`format_table` after a blank line."""
    print("\n" + format_table(rows, title), flush=True)


def format_timing(label: str, timings: Mapping[str, float]) -> str:
    """``"<label>: a 1.23 s, b 0.40 s"`` from ``{name: seconds}``."""
    return f"{label}: " + ", ".join(f"{k} {v:.2f} s" for k, v in timings.items())


def tuning_timing(result: Any, total_s: float | None = None) -> dict[str, float]:
    """Where a :class:`~mace.TuneResult`'s time went: the whole tuning, and in it sampling,
    scoring, the update (log-likelihood + optimiser) and the loop's own overhead; then
    ``total_s`` (e.g. the whole demo, with the other methods and the metrics) if given."""
    tm = result.timings
    out = {
        "tuning": tm["total"],
        "sample": tm["sample"],
        "score": tm["score"],
        "update": tm["log_prob"] + tm["optimizer"],
        "other": tm["overhead"],
    }
    if total_s is not None:
        out["total"] = total_s
    return out

"""Figures: point clouds (samples with an observation overlaid) and score curves.

Every function takes optional ``axes`` and returns ``(fig, axes)`` so that figures compose.
matplotlib is imported lazily (and with the non-interactive Agg backend when no display is
available), so importing :mod:`mace` never needs it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["draw_fingers", "plot_clouds", "save"]

GREY = "#9a9a9a"
ORANGE = "#f28e2b"


def _pyplot() -> Any:
    import matplotlib

    if not os.environ.get("DISPLAY") and matplotlib.get_backend().lower() not in ("agg", "pdf"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _numpy(x: Any) -> np.ndarray:
    points = getattr(x, "points", x)
    if hasattr(points, "detach"):
        points = points.detach().cpu().numpy()
    return np.asarray(points, dtype=np.float32)


def plot_clouds(
    clouds: Any,
    *,
    observation: Any | None = None,
    n: int = 8,
    cols: int = 4,
    titles: Sequence[str] | None = None,
    point_size: float = 0.6,
    elev: float = 25.0,
    azim: float = -60.0,
    suptitle: str | None = None,
    fingers: tuple[Any, Any, float] | None = None,
    axes: Any | None = None,
) -> tuple[Any, Any]:
    """3-D scatter of up to ``n`` clouds, samples in grey, ``observation`` in orange on each.

    Args:
        clouds: ``(B, N, 3)`` array/tensor (or an object with ``.points``), or one ``(N, 3)``.
        observation: an ``(M, 3)`` cloud drawn over every panel (e.g. the partial scan).
        fingers: ``(contacts (F, 3), directions (F, 3), radius)`` — the observed grasp, drawn
            on every panel as orange cylinders ending at the contacts (see
            :func:`draw_fingers`).
        n, cols: how many clouds, and panels per row.
        axes: existing 3-D axes to draw into (a sequence of at least ``min(n, B)``).

    Returns:
        ``(fig, axes)``.
    """
    plt = _pyplot()
    pts = _numpy(clouds)
    if pts.ndim == 2:
        pts = pts[None]
    pts = pts[:n]
    obs = None if observation is None else _numpy(observation)
    k = len(pts)
    if axes is None:
        rows = -(-k // cols)
        fig = plt.figure(figsize=(3.0 * min(cols, k), 3.0 * rows))
        axes = [fig.add_subplot(rows, min(cols, k), i + 1, projection="3d") for i in range(k)]
    else:
        axes = list(np.ravel(axes))
        fig = axes[0].figure
    everything = pts.reshape(-1, 3) if obs is None else np.concatenate([pts.reshape(-1, 3), obs])
    if fingers is not None:
        everything = np.concatenate([everything, _finger_ends(*fingers).reshape(-1, 3)])
    lo, hi = np.nanmin(everything, axis=0), np.nanmax(everything, axis=0)
    centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2 or 1.0
    for i, ax in enumerate(axes[:k]):
        c = pts[i]
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=point_size, c=GREY, depthshade=False)
        if obs is not None:
            o = obs
            ax.scatter(o[:, 0], o[:, 1], o[:, 2], s=point_size * 2, c=ORANGE, depthshade=False)
        if fingers is not None:
            draw_fingers(ax, *fingers)
        for set_lim, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            set_lim(m - half, m + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        if titles is not None and i < len(titles):
            ax.set_title(titles[i], fontsize=8)
    if suptitle:
        fig.suptitle(suptitle)
    return fig, axes


#: Drawn length of a finger cylinder, in units of the clouds (airplanes fit the unit sphere).
FINGER_LENGTH = 0.35


def _finger_ends(contacts: Any, directions: Any, radius: float) -> np.ndarray:
    c = np.asarray(_numpy(contacts), dtype=np.float64).reshape(-1, 3)
    d = np.asarray(_numpy(directions), dtype=np.float64).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    ok = np.all(np.isfinite(c), axis=1)
    return np.stack([c[ok], c[ok] - FINGER_LENGTH * d[ok]], axis=1)


def draw_fingers(ax: Any, contacts: Any, directions: Any, radius: float) -> Any:
    """Draw each finger that touched as an orange cylinder of ``radius`` on 3-D axes ``ax``:
    its end cap at the contact point, its body back along ``−direction`` (where the finger
    came from). Fingers with a NaN contact (a miss) are not drawn. Returns ``ax``."""
    ends = _finger_ends(contacts, directions, radius)
    theta = np.linspace(0, 2 * np.pi, 16)
    for tip, tail in ends:
        axis = tip - tail
        axis /= np.linalg.norm(axis)
        u = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        ring = radius * (np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v)
        t = np.array([0.0, 1.0])
        body = tail + t[:, None, None] * (tip - tail) + ring[None]  # (2, 16, 3)
        ax.plot_surface(
            body[..., 0], body[..., 1], body[..., 2], color=ORANGE, alpha=0.9, linewidth=0
        )
    return ax


def save(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> str:
    """Write ``fig`` to ``path`` (parent folders created) and close it; returns the path."""
    plt = _pyplot()
    path = os.fspath(path)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path

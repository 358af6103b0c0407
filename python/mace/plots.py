"""Figures: point clouds (samples with an observation overlaid), the arm in its scenes and
score curves — every figure mace draws.

Every function takes optional ``axes`` and returns ``(fig, axes)`` so that figures compose,
and every figure gets a title. matplotlib is imported lazily (and with the non-interactive
Agg backend when no display is available), so importing :mod:`mace` never needs it;
:func:`render_arms` also imports PyBullet only when called.

Point clouds are drawn with an orthographic camera, each panel zoomed so that its cloud (and
what is drawn over it) fills the panel, at the same scale along x, y and z.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from mace import _validate
from mace._plots_arm import (  # noqa: F401 (re-exported: mace.plots keeps every name)
    _CHUNK,
    _DRAW_SEED,
    _GREY_RGBA,
    _MAX_BRUTE_HULL,
    _OCTAHEDRON,
    _SEGMENTS,
    MAX_DRAWN_POINTS,
    MAX_DRAWN_TRIANGLES,
    MAX_RENDERED_POINTS,
    _arc,
    _box_faces,
    _configs,
    _hull_faces,
    _mesh_shapes,
    _obstacle_polygons,
    _revolution,
    _rotation,
    _subset,
    _triangles,
    _visual_shapes,
    draw_obstacle,
    obstacle_bounds,
    plot_arms,
    render_arms,
)
from mace._plots_base import GREY, ORANGE, RED, _finite, _pyplot, _wrap  # noqa: F401
from mace._samples import points_numpy
from mace.errors import InputError

__all__ = [
    "draw_fingers",
    "draw_obstacle",
    "obstacle_bounds",
    "plot_arms",
    "plot_clouds",
    "plot_scores",
    "plot_truth",
    "render_arms",
    "save",
]


#: Drawn length of a finger cylinder, in units of the clouds (airplanes fit the unit sphere).
FINGER_LENGTH = 0.35

_CELL_AREA = 9.0  # in², one panel of a grid of clouds
_SINGLE_AREA = 20.0  # in², a figure of a single cloud
_TOP_IN = 0.42  # suptitle band
_LINE_IN = 0.22  # each further line of a long suptitle
_LEGEND_IN = 0.28  # legend band under the suptitle
_TITLE_IN = 0.24  # band above a panel that has a title
_MAX_WIDTH_IN = 14.0  # a grid of clouds is at most this wide
_ELEV, _FLAT_ELEV = 25.0, 40.0  # default camera elevations (degrees)
_PAD = 0.05  # each side of a panel's content, as a fraction of the panel


# ---------------------------------------------------------------- point clouds


def _limits(parts: Sequence[np.ndarray], margin: float) -> tuple[np.ndarray, np.ndarray]:
    """``(centre, half)`` of the axis-aligned box around ``parts`` with ``margin`` (a fraction
    of the largest extent) on every side; a flat cloud keeps a thickness of 2 % of it."""
    pts = np.concatenate([_finite(p) for p in parts]) if parts else np.zeros((0, 3))
    if len(pts) == 0:
        return np.zeros(3), np.ones(3)
    lo, hi = pts.min(0), pts.max(0)
    size = float((hi - lo).max()) or 1.0
    half = np.maximum(hi - lo, 0.02 * size) / 2 + margin * size
    return (lo + hi) / 2, half


def _flat(clouds: np.ndarray) -> bool:
    """Whether the clouds ``(B, N, 3)`` are flat: (median) z extent < 40 % of x and y's."""
    ratios = []
    for c in clouds:
        c = _finite(c)
        if len(c):
            ext = np.ptp(c, axis=0)
            ratios.append(ext[2] / max(float(ext[:2].max()), 1e-12))
    return bool(ratios) and float(np.median(ratios)) < 0.4


def _set_view(ax: Any, centre: np.ndarray, half: np.ndarray, elev: float, azim: float) -> None:
    ax.set_proj_type("ortho")
    ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
    ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
    ax.set_zlim(centre[2] - half[2], centre[2] + half[2])
    ax.set_box_aspect(tuple(half), zoom=1.0)  # the same scale along x, y and z
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def _projected(ax: Any, points: np.ndarray) -> np.ndarray:
    """Display coordinates ``(len(points) + 1, 2)`` of ``points`` and, last, of the centre of
    the axes' box (the point a zoom scales about)."""
    from mpl_toolkits.mplot3d import proj3d

    centre = [np.mean(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    p = np.vstack([points, centre])
    xs, ys, _ = proj3d.proj_transform(p[:, 0], p[:, 1], p[:, 2], ax.get_proj())
    return np.asarray(ax.transData.transform(np.column_stack([xs, ys])))


def _zoom_to_fit(
    ax: Any, points: np.ndarray, cell: Any | None, zoom: float | None = None
) -> tuple[float, np.ndarray]:
    """The zoom at which the projection of ``points`` fills ``cell`` (a display ``Bbox``; None:
    the axes' own box, keeping the box's centre where it is) less :data:`_PAD`, and the
    display shift that then centres it in ``cell`` (zero for ``cell=None``); ``zoom``: use
    this zoom instead, only find the shift. Needs the axes at zoom 1 and its figure at its
    final size."""
    ax.apply_aspect()
    d = _projected(ax, points)
    c, d = d[-1], d[:-1]
    lo, hi = d.min(0), d.max(0)
    if cell is None:
        if zoom is None:
            box = ax.bbox
            room_lo = (c - [box.x0, box.y0]) * (1 - 2 * _PAD)
            room_hi = ([box.x1, box.y1] - c) * (1 - 2 * _PAD)
            need_lo, need_hi = np.maximum(c - lo, 1e-9), np.maximum(hi - c, 1e-9)
            zoom = float(min((room_lo / need_lo).min(), (room_hi / need_hi).min()))
        return zoom, np.zeros(2)
    if zoom is None:
        size = np.array([cell.width, cell.height]) * (1 - 2 * _PAD)
        zoom = float((size / np.maximum(hi - lo, 1e-9)).min())
    middle = c + zoom * ((lo + hi) / 2 - c)
    return zoom, np.array([(cell.x0 + cell.x1) / 2, (cell.y0 + cell.y1) / 2]) - middle


def _marker_size(area_in2: float, n_points: int) -> float:
    """Scatter size (pt²) at which ``n_points`` spread over ``area_in2`` read as a surface."""
    return float(np.clip(0.3 * area_in2 * 72.0**2 / max(n_points, 1), 0.5, 40.0))


def _shift(ax: Any, shift: np.ndarray) -> None:
    fig = ax.figure
    pos = ax.get_position(original=True)
    dx, dy = shift[0] / fig.bbox.width, shift[1] / fig.bbox.height
    ax.set_position([pos.x0 + dx, pos.y0 + dy, pos.width, pos.height])


def _panel_title(ax: Any, text: str, cell: Any | None) -> None:
    """``text`` over the panel: centred above ``cell`` (display; None: above the axes)."""
    if cell is None:
        ax.set_title(text, fontsize=9)
        return
    ax.apply_aspect()
    box = ax.bbox
    x = ((cell.x0 + cell.x1) / 2 - box.x0) / box.width
    y = (cell.y1 + 0.2 * _TITLE_IN * ax.figure.dpi - box.y0) / box.height
    ax.set_title(text, fontsize=9, x=x, y=y, pad=0)


def plot_clouds(
    clouds: Any,
    *,
    observation: Any | None = None,
    n: int = 8,
    cols: int = 4,
    titles: Sequence[str] | None = None,
    point_size: float | None = None,
    elev: float | None = None,
    azim: float = -60.0,
    suptitle: str | None = None,
    fingers: tuple[Any, Any, float] | None = None,
    axes: Any | None = None,
    title: str | None = None,
    shared_limits: bool = False,
    margin: float = 0.03,
    label: str | None = None,
    legend: bool = True,
) -> tuple[Any, Any]:
    """3-D scatter of up to ``n`` clouds, samples in grey, ``observation`` in orange on each.

    Each panel is zoomed to its own cloud plus what is drawn over it (orthographic camera,
    the same scale along x, y and z, ``margin`` of the largest extent around it), so every
    cloud fills its panel; with ``shared_limits`` all panels show the same box (and scale),
    so that sizes compare. A single cloud gets one larger panel.

    Args:
        clouds: ``(B, N, 3)`` array/tensor (or an object with ``.points``, e.g. a
            :class:`~mace.models.vae.LatentSamples`), or one ``(N, 3)``.
        observation: an ``(M, 3)`` cloud drawn over every panel (e.g. the partial scan).
        fingers: ``(contacts (F, 3), directions (F, 3), radius)`` — the observed grasp, drawn
            on every panel as orange cylinders ending at the contacts (see
            :func:`draw_fingers`).
        n, cols: how many clouds, and panels per row.
        titles: one title per panel.
        point_size: scatter size (pt²) of the clouds; None: from the number of points and
            the panel size, so that a 2048-point cloud reads as a surface.
        elev, azim: the camera (degrees); ``elev=None``: 25°, or 40° when the clouds are
            flat (thinner in z than 40 % of their extent in x and y, e.g. airplanes), so
            that their outline shows.
        suptitle, title: the figure's title (``title`` is an alias; by default a
            description of what is drawn; with ``axes``, by default left as it is).
        axes: existing 3-D axes to draw into (a sequence of at least ``min(n, B)``); each is
            zoomed to fit its cloud inside its own box and not moved.
        label: the clouds' name in the legend (default ``"samples"``, for one cloud
            ``"cloud"``); ``legend``: a legend under the title when something is overlaid.

    Returns:
        ``(fig, axes)``.
    """
    plt = _pyplot()
    pts = points_numpy(clouds, np.float32)
    if pts.ndim == 2:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise InputError(f"clouds: expected (B, N, 3) or (N, 3), got shape {pts.shape}")
    pts = pts[: max(int(n), 1)]
    if len(pts) == 0 or pts.shape[1] == 0:
        raise InputError(f"clouds: expected at least one cloud of points, got shape {pts.shape}")
    obs = None if observation is None else _finite(points_numpy(observation, np.float32))
    ends = None if fingers is None else _finger_ends(*fingers)
    k = len(pts)
    heading = suptitle if suptitle is not None else title
    own = axes is None
    if heading is None and own:
        heading = f"{'cloud' if k == 1 else f'{k} clouds'} of {pts.shape[1]} points"
    if own:
        fig = plt.figure(figsize=(4.0, 4.0))
        axes = [fig.add_axes((0.0, 0.0, 1.0, 1.0), projection="3d") for _ in range(k)]
    else:
        axes = list(np.ravel(np.asarray(axes, dtype=object)))
        if len(axes) < k:
            raise InputError(f"axes: need at least {k} axes, got {len(axes)}")
        fig = axes[0].figure

    # what each panel shows, and its box
    overlay = []
    if obs is not None:
        overlay.append(obs)
    if ends is not None:
        assert fingers is not None
        r = float(fingers[2])
        overlay.extend([ends.reshape(-1, 3) + r, ends.reshape(-1, 3) - r])
    contents = [np.concatenate([_finite(c), *overlay]) for c in pts]
    if shared_limits:
        box = _limits([np.concatenate(contents)], margin)
        boxes = [box] * k
    else:
        boxes = [_limits([c], margin) for c in contents]
    if elev is None:
        elev = _FLAT_ELEV if _flat(pts) else _ELEV
    for ax, (centre, half) in zip(axes, boxes, strict=False):
        _set_view(ax, centre, half, elev, azim)

    # our own figure: panels shaped like the clouds' projections, no space lost between them
    cells: list[Any | None] = [None] * k
    if own:
        aspects = []
        for ax, c in zip(axes, contents, strict=False):
            d = _projected(ax, c)[:-1]
            w, h = np.ptp(d, axis=0) if len(d) else (1.0, 1.0)
            aspects.append(w / max(h, 1e-9))
        aspect = float(np.clip(np.median(aspects), 0.75, 2.0))
        area = _SINGLE_AREA if k == 1 else _CELL_AREA
        cw, ch = math.sqrt(area * aspect), math.sqrt(area / aspect)
        ncols = min(cols, k)
        if ncols * cw > _MAX_WIDTH_IN:
            cw, ch = _MAX_WIDTH_IN / ncols, ch * _MAX_WIDTH_IN / (ncols * cw)
        nrows = -(-k // ncols)
        tb = _TITLE_IN if titles else 0.0
        fw = ncols * cw
        heading = _wrap(str(heading), fw, 12)
        head = _TOP_IN + _LINE_IN * heading.count("\n")
        top = head + (_LEGEND_IN if legend and (obs is not None or ends is not None) else 0)
        fh = nrows * (ch + tb) + top
        fig.set_size_inches(fw, fh)
        from matplotlib.transforms import Bbox

        for i, ax in enumerate(axes):
            row, col = divmod(i, ncols)
            y0 = fh - top - (row + 1) * (ch + tb)
            ax.set_position((col * cw / fw, y0 / fh, cw / fw, ch / fh))
            cells[i] = Bbox.from_bounds(col * cw, y0, cw, ch).transformed(fig.dpi_scale_trans)

    if point_size is None:
        b = cells[0] if cells[0] is not None else axes[0].bbox
        area_in2 = b.width * b.height / fig.dpi**2
        point_size = _marker_size(area_in2, pts.shape[1])
    obs_size = max(1.6 * point_size, 3.0)
    fits = [_zoom_to_fit(ax, contents[i], cells[i]) for i, ax in enumerate(axes[:k])]
    if shared_limits and fits:  # one scale for all panels
        z = min(f[0] for f in fits)
        fits = [_zoom_to_fit(ax, contents[i], cells[i], z) for i, ax in enumerate(axes[:k])]
    for i, ax in enumerate(axes[:k]):
        zoom, shift = fits[i]
        ax.set_box_aspect(tuple(boxes[i][1]), zoom=zoom)
        if own:
            _shift(ax, shift)
        ax.computed_zorder = False  # the overlay stays on top of the cloud
        c = pts[i]
        ax.scatter(
            c[:, 0], c[:, 1], c[:, 2], s=point_size, c=GREY, linewidths=0, depthshade=True,
            zorder=1,
        )  # fmt: skip
        if obs is not None:
            ax.scatter(
                obs[:, 0], obs[:, 1], obs[:, 2], s=obs_size, c=ORANGE, linewidths=0,
                depthshade=False, zorder=2,
            )  # fmt: skip
        if fingers is not None:
            draw_fingers(ax, *fingers)
        for coll in ax.collections:
            coll.set_clip_on(False)  # the content is fitted to the panel, not to the 3-D box
        if titles is not None and i < len(titles):
            _panel_title(ax, titles[i], cells[i])
    for ax in axes[k:]:
        ax.set_axis_off()

    if own:
        # the panels' content is not clipped to the (square) 3-D boxes, which is all that
        # bbox_inches="tight" sees: an invisible frame keeps the whole figure when saved
        from matplotlib.patches import Rectangle

        fig.add_artist(
            Rectangle((0, 0), 1, 1, transform=fig.transFigure, fill=False, edgecolor="none")
        )
        fig.suptitle(heading, y=1 - 0.08 / fh, va="top", fontsize=12)
    elif heading is not None:  # given axes: the figure's title is the caller's, unless told
        fig.suptitle(heading)
    if legend and own and (obs is not None or ends is not None):
        from matplotlib.lines import Line2D

        name = label or ("cloud" if k == 1 else "samples")
        handles = [Line2D([], [], ls="", marker="o", color=GREY, label=name)]
        if obs is not None:
            handles.append(
                Line2D([], [], ls="", marker="o", color=ORANGE, label=f"observation ({len(obs)})")
            )
        if ends is not None:
            handles.append(
                Line2D([], [], ls="-", lw=4, color=ORANGE, label=f"fingers ({len(ends)})")
            )
        fig.legend(
            handles=handles,
            loc="upper center",
            bbox_to_anchor=(0.5, 1 - (head - 0.08) / fh),
            ncol=len(handles),
            frameon=False,
            fontsize=9,
            handlelength=1.6,
            handletextpad=0.5,
            columnspacing=1.5,
        )
    return fig, axes


def plot_truth(
    truth: Any,
    observation: Any | None = None,
    fingers: tuple[Any, Any, float] | None = None,
    *,
    title: str = "ground truth",
    axes: Any | None = None,
    **kwargs: Any,
) -> tuple[Any, Any]:
    """The ground-truth cloud ``truth`` ``(N, 3)`` in one large panel with the observation
    (the partial scan, orange points) and/or the observed grasp (``fingers``, see
    :func:`plot_clouds`) drawn over it. ``axes``: one existing 3-D axes; other keyword
    arguments go to :func:`plot_clouds`. Returns ``(fig, axes)``."""
    kwargs.setdefault("label", "ground truth")
    if axes is not None:
        axes = list(np.ravel(np.asarray(axes, dtype=object)))[:1]
    return plot_clouds(
        points_numpy(truth, np.float32).reshape(-1, 3),
        observation=observation,
        fingers=fingers,
        n=1,
        suptitle=title,
        axes=axes,
        **kwargs,
    )


def _finger_ends(contacts: Any, directions: Any, radius: float) -> np.ndarray:
    c = np.asarray(points_numpy(contacts, np.float32), dtype=np.float64).reshape(-1, 3)
    d = np.asarray(points_numpy(directions, np.float32), dtype=np.float64).reshape(-1, 3)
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
            body[..., 0],
            body[..., 1],
            body[..., 2],
            color=ORANGE,
            alpha=0.9,
            linewidth=0,
            zorder=3,
        )
    return ax


# ---------------------------------------------------------------- score curves


def _column(history: Any, name: str) -> np.ndarray:
    value = history[name] if isinstance(history, dict) else getattr(history, name)
    return np.asarray(value, dtype=np.float64)


def plot_scores(history: Any, axes: Any | None = None, title: str | None = None) -> tuple[Any, Any]:
    """A tuning's score curves — the minibatch's mean and max score and the elite threshold
    against the step — and, in a second panel, the loss.

    Args:
        history: a :class:`~mace.TuneResult` (its ``.history`` and ``.method``), a
            :class:`~mace.inference.History` or a mapping with the columns ``step``, ``mean``,
            ``max``, ``threshold`` (and optionally ``loss``).
        axes: None (a new figure: scores, and loss when there is one), one ``Axes``
            (scores only) or a sequence of one or two.
        title: the figure's title (default: the method and the number of steps).

    Returns:
        ``(fig, axes)``: the figure and the axes that were drawn on (a list).
    """
    plt = _pyplot()
    method = getattr(history, "method", None)
    h = getattr(history, "history", history)
    step = _column(h, "step")
    has_loss = (isinstance(h, dict) and "loss" in h) or hasattr(h, "loss")
    loss = _column(h, "loss") if has_loss else np.full(len(step), np.nan)
    with_loss = bool(np.isfinite(loss).any())
    if axes is None:
        if with_loss:
            fig, grid = plt.subplots(1, 2, figsize=(10.0, 3.6), constrained_layout=True)
            ax_list = list(grid)
        else:
            fig, ax = plt.subplots(figsize=(6.0, 3.6), constrained_layout=True)
            ax_list = [ax]
    else:
        ax_list = list(np.ravel(np.asarray(axes, dtype=object)))
        if not 1 <= len(ax_list) <= 2:
            raise InputError(f"axes: expected one Axes or a sequence of 1 or 2, got {len(ax_list)}")
        fig = ax_list[0].figure
    ax = ax_list[0]
    ax.plot(step, _column(h, "max"), label="max", color="C2", lw=1.2)
    ax.plot(step, _column(h, "mean"), label="mean", color="C0", lw=1.5)
    ax.plot(step, _column(h, "threshold"), label="elite threshold", color="C1", lw=1.0, ls="--")
    ax.set_xlabel("step")
    ax.set_ylabel("score")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=9)
    ax.set_title("scores of the minibatch", fontsize=10)
    if len(ax_list) == 2:
        ax = ax_list[1]
        if with_loss:
            ax.plot(step, loss, color="C3", lw=1.2)
            ax.set_xlabel("step")
            ax.set_ylabel("loss")
            ax.grid(alpha=0.3)
            ax.set_title("loss", fontsize=10)
        else:
            ax.text(0.5, 0.5, "no loss", ha="center", va="center", transform=ax.transAxes)
            ax.set_axis_off()
    if title is None:
        title = "tuning" + (f" ({method})" if method else "") + f", {len(step)} steps"
    fig.suptitle(title)
    return fig, ax_list


def save(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> str:
    """Write ``fig`` to ``path`` (parent folders created) and close it; returns the path."""
    plt = _pyplot()
    path = os.fspath(path)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight", pad_inches=0.05)
    plt.close(fig)
    return path


def plot_run(result: Any, axes: Any = None) -> tuple[Any, Any]:
    """:meth:`mace.TuneResult.plot`: the run's curves against the step, one panel each
    (``TuneResult.PANELS``); see there."""
    import matplotlib.pyplot as plt

    n_panels = len(result.PANELS)
    if axes is None:
        fig, grid = plt.subplots(2, 4, figsize=(15.0, 6.4), constrained_layout=True)
        axes = list(grid.ravel()[:n_panels])
        grid.ravel()[-1].set_axis_off()
    ax_list = list(np.asarray(axes, dtype=object).ravel())
    if not ax_list or len(ax_list) > n_panels:
        raise _validate.fail(
            "axes", f"one Axes or a sequence of 1 to {n_panels} Axes", len(ax_list)
        )
    fig = ax_list[0].figure
    h = result.history
    d = h.resampled & ~np.isnan(h.level) if len(h) else np.zeros(0, bool)
    for name, ax in zip(result.PANELS, ax_list, strict=False):
        if name == "scores":
            ax.plot(h.step, h.mean, label="mean")
            ax.plot(h.step, h.max, label="max")
            ax.plot(h.step, h.threshold, label="elite threshold")
            ax.set_ylabel("score")
            ax.set_ylim(-0.02, 1.02)
            ax.set_title(f"method={result.method!r}")
            ax.legend(loc="lower right")
        elif name == "loss":
            if np.all(np.isnan(h.loss)):
                ax.text(0.5, 0.5, f"no loss (method={result.method!r})", ha="center")
                ax.set_axis_off()
                continue
            ax.plot(h.step, h.loss, color="C3")
            ax.set_ylabel("loss")
            ax.set_title("loss")
        elif name == "level":
            ax.plot(h.step[d], h.level[d], ".-", label="working level")
            if not np.all(np.isnan(h.above[d])):
                ax.plot(h.step[d], h.above[d], ".-", label="fraction ≥ level")
            ax.set_ylim(-0.02, 1.02)
            ax.set_title("levels")
            ax.legend(loc="lower right")
        elif name == "ess":
            ax.plot(h.step[d], h.ess[d], ".-", color="C4")
            ax.set_yscale("log")
            ax.set_title("ESS fraction (weights back to the prior)")
        elif name == "kl":
            ax.plot(h.step[d], h.kl[d], ".-", color="C5")
            ax.set_title("KL(current ‖ prior), nats")
        elif name == "diversity":
            ax.plot(h.step[d], h.diversity[d], ".-", color="C6")
            ax.set_title("diversity (task)")
        elif name == "pcn":
            if np.all(np.isnan(h.acceptance[d])):
                ax.text(0.5, 0.5, "no pCN moves (method='subset' only)", ha="center")
                ax.set_axis_off()
                continue
            ax.plot(h.step[d], h.acceptance[d], ".-", label="acceptance")
            ax.plot(h.step[d], h.beta[d], ".-", label="β")
            ax.set_ylim(0, 1.02)
            ax.set_title("pCN moves")
            ax.legend(loc="upper right")
        ax.set_xlabel("step")
    return fig, axes

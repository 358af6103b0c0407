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

GREY = "#8c8c8c"
ORANGE = "#f28e2b"
RED = "#d62728"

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


def _numpy(x: Any) -> np.ndarray:
    points = getattr(x, "points", x)
    if hasattr(points, "detach"):
        points = points.detach().cpu().numpy()
    return np.asarray(points, dtype=np.float32)


def _finite(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return points[np.all(np.isfinite(points), axis=1)]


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
    pts = _numpy(clouds)
    if pts.ndim == 2:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise InputError(f"clouds: expected (B, N, 3) or (N, 3), got shape {pts.shape}")
    pts = pts[: max(int(n), 1)]
    if len(pts) == 0 or pts.shape[1] == 0:
        raise InputError(f"clouds: expected at least one cloud of points, got shape {pts.shape}")
    obs = None if observation is None else _finite(_numpy(observation))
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
        _numpy(truth).reshape(-1, 3),
        observation=observation,
        fingers=fingers,
        n=1,
        suptitle=title,
        axes=axes,
        **kwargs,
    )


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
            body[..., 0],
            body[..., 1],
            body[..., 2],
            color=ORANGE,
            alpha=0.9,
            linewidth=0,
            zorder=3,
        )
    return ax


# ---------------------------------------------------------------- the arm (reach)


def _box_faces(box: Any) -> list[np.ndarray]:
    h = np.asarray(box.half_size)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    world = corners @ box.rotation().T + np.asarray(box.center)
    quads = [
        [0, 1, 3, 2],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 3, 7, 5],
    ]
    return [world[q] for q in quads]


#: At most this many points of a :class:`~mace.collision.PointCloud` are drawn (a seeded
#: random subset of a larger cloud), and at most this many triangles of a mesh.
MAX_DRAWN_POINTS = 20_000
MAX_DRAWN_TRIANGLES = 20_000
#: At most this many points of a cloud in :func:`render_arms` (each a small octahedron).
MAX_RENDERED_POINTS = 5_000
_SEGMENTS = 24  # around a sphere, cylinder or capsule
_DRAW_SEED = 0


def _rotation(quat_xyzw: Any) -> np.ndarray:
    from mace.collision import _rotation as rot

    return np.asarray(rot(tuple(quat_xyzw)), dtype=np.float64)


def _revolution(profile: np.ndarray, rotation: np.ndarray, centre: Any) -> np.ndarray:
    """Quads ``(m, 4, 3)`` of the surface swept by ``profile`` ``(k, 2)`` (rows ``(ρ, z)``,
    distance from and height along the local z axis) turned about that axis, placed by
    ``rotation`` and ``centre``."""
    phi = np.linspace(0.0, 2 * np.pi, _SEGMENTS + 1)
    rho, z = profile[:, 0], profile[:, 1]
    grid = np.stack(
        [rho[:, None] * np.cos(phi)[None], rho[:, None] * np.sin(phi)[None], z[:, None] + 0 * phi],
        axis=-1,
    )  # (k, S + 1, 3)
    quads = np.stack([grid[:-1, :-1], grid[:-1, 1:], grid[1:, 1:], grid[1:, :-1]], axis=2)
    quads = quads.reshape(-1, 4, 3)
    return quads @ rotation.T + np.asarray(centre, dtype=np.float64)


def _arc(radius: float, z0: float, a0: float, a1: float, k: int = 7) -> np.ndarray:
    """Profile points of a circle of ``radius`` about height ``z0``, polar angles a0 → a1
    (0: the +z pole)."""
    a = np.linspace(a0, a1, k)
    return np.column_stack([radius * np.sin(a), z0 + radius * np.cos(a)])


def _subset(n: int, k: int) -> np.ndarray:
    """Indices of a seeded random ``k``-subset of ``range(n)`` (all when ``n <= k``)."""
    if n <= k:
        return np.arange(n)
    return np.sort(np.random.default_rng(_DRAW_SEED).choice(n, size=k, replace=False))


#: Without scipy, a convex mesh is drawn as the hull of at most this many of its hull's
#: vertices (a seeded subset), found by brute force.
_MAX_BRUTE_HULL = 48


def _hull_faces(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, triangles)`` of the convex hull of ``v`` ``(n, 3)``: scipy's Qhull when
    scipy is installed; otherwise the hull's vertices (mace's core) and, among at most
    :data:`_MAX_BRUTE_HULL` of them, every triangle that has them all on one side."""
    try:
        from scipy.spatial import ConvexHull  # type: ignore[import-untyped]
    except ImportError:
        pass
    else:
        return v, np.asarray(ConvexHull(v).simplices)
    from mace import _core

    h = np.asarray(_core.hull_vertices(np.ascontiguousarray(v, dtype=np.float64))[0])
    h = h[_subset(len(h), _MAX_BRUTE_HULL)]
    r = np.arange(len(h))
    i, j, k = np.nonzero((r[:, None, None] < r[None, :, None]) & (r[None, :, None] < r[None, None]))
    n = np.cross(h[j] - h[i], h[k] - h[i])  # (t, 3): every triple's normal
    side = np.einsum("tnd,td->tn", h[None, :, :] - h[i][:, None, :], n)
    eps = 1e-9 * float(np.ptp(h, axis=0).max()) ** 3
    face = (np.linalg.norm(n, axis=1) > eps) & (
        np.all(side <= eps, axis=1) | np.all(side >= -eps, axis=1)
    )
    return h, np.column_stack([i, j, k])[face]


def _triangles(o: Any) -> np.ndarray | None:
    """``(m, 3, 3)`` world triangles of a mesh obstacle (a bounded subset: at most
    :data:`MAX_DRAWN_TRIANGLES`), None for other shapes."""
    from mace.collision import ConvexMesh, TriangleMesh

    if isinstance(o, ConvexMesh):
        v, f = _hull_faces(o.world_vertices())
    elif isinstance(o, TriangleMesh):
        v, f = o.world_vertices(), o.faces
    else:
        return None
    f = f[_subset(len(f), MAX_DRAWN_TRIANGLES)]
    return np.asarray(v[f], dtype=np.float64)


def _obstacle_polygons(o: Any) -> list[np.ndarray] | np.ndarray | None:
    """The polygons that draw obstacle ``o`` (boxes: their 6 faces; spheres, cylinders,
    capsules: quads of their surfaces; meshes: triangles); None for a point cloud."""
    from mace.collision import Box, Capsule, Cylinder, Sphere

    if isinstance(o, Box):
        return _box_faces(o)
    if isinstance(o, Sphere):
        return _revolution(_arc(o.radius, 0.0, np.pi, 0.0, 13), np.eye(3), o.center)
    if isinstance(o, Cylinder):
        h, r = o.length / 2, o.radius
        profile = np.array([[0.0, -h], [r, -h], [r, h], [0.0, h]])
        return _revolution(profile, o.rotation(), o.center)
    if isinstance(o, Capsule):
        h, r = o.length / 2, o.radius
        profile = np.vstack([_arc(r, -h, np.pi, np.pi / 2), _arc(r, h, np.pi / 2, 0.0)])
        return _revolution(profile, _rotation(o.quat_xyzw), o.center)
    return _triangles(o)


def obstacle_bounds(o: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the world axis-aligned bounding box of obstacle ``o`` (any shape of
    :mod:`mace.collision`), exact for every shape."""
    from mace.collision import (
        Box,
        Capsule,
        ConvexMesh,
        Cylinder,
        PointCloud,
        Sphere,
        TriangleMesh,
    )

    if isinstance(o, Box):
        c, e = np.asarray(o.center), np.abs(o.rotation()) @ np.asarray(o.half_size)
        return c - e, c + e
    if isinstance(o, Sphere):
        c = np.asarray(o.center)
        return c - o.radius, c + o.radius
    if isinstance(o, Cylinder):
        a = o.axis()
        c, h = np.asarray(o.center), np.abs(a) * o.length / 2
        disc = o.radius * np.sqrt(np.clip(1.0 - a**2, 0.0, 1.0))
        return c - h - disc, c + h + disc
    if isinstance(o, Capsule):
        p, q = o.endpoints()
        return np.minimum(p, q) - o.radius, np.maximum(p, q) + o.radius
    if isinstance(o, PointCloud):
        return o.points.min(0) - o.radius, o.points.max(0) + o.radius
    if not isinstance(o, (ConvexMesh, TriangleMesh)):
        raise InputError(f"obstacle: expected a shape of mace.collision, got {type(o).__name__}")
    v = o.world_vertices()
    if isinstance(o, TriangleMesh):
        v = v[np.unique(o.faces)]  # a triangle mesh: the vertices its faces use
    return v.min(0), v.max(0)


def draw_obstacle(ax: Any, o: Any, points_per_m: float | None = None, **style: Any) -> Any:
    """Draw obstacle ``o`` (any shape of :mod:`mace.collision`) on 3-D axes ``ax``, grey:
    a box as its faces (black edges), a sphere, cylinder or capsule as its surface, a
    convex mesh as its hull's triangles, a triangle mesh as its triangles (at most
    :data:`MAX_DRAWN_TRIANGLES`, a seeded subset), a point cloud as a scatter of at most
    :data:`MAX_DRAWN_POINTS` of its points (a seeded subset), each dot as wide as its
    sphere when ``points_per_m`` (display points per metre) is given. ``style`` overrides
    the collection's keyword arguments. Returns the artist."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from mace.collision import Box, PointCloud

    if isinstance(o, PointCloud):
        pts = o.points[_subset(len(o.points), MAX_DRAWN_POINTS)]
        size = 4.0 if points_per_m is None else float(np.clip(2 * o.radius * points_per_m, 1, 30))
        kw: dict[str, Any] = {"s": size**2, "c": "#6f6f6f", "linewidths": 0, "alpha": 0.3}
        kw.update(style)
        return ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], depthshade=True, **kw)
    polys = _obstacle_polygons(o)
    if polys is None:
        raise InputError(f"obstacle: expected a shape of mace.collision, got {type(o).__name__}")
    if isinstance(o, Box):
        kw = {"facecolor": "#9a9a9a", "alpha": 0.35, "edgecolor": "k"}
    else:
        kw = {"facecolor": "#9a9a9a", "alpha": 0.35, "edgecolor": "#5a5a5a", "linewidths": 0.2}
    kw.update(style)
    coll = Poly3DCollection(polys, **kw)
    ax.add_collection3d(coll)
    return coll


def _configs(configs: Any, dof: int) -> np.ndarray:
    q = configs.detach().cpu().numpy() if hasattr(configs, "detach") else np.asarray(configs)
    return np.asarray(q, dtype=np.float64).reshape(-1, dof)


def plot_arms(
    checker: Any,
    configs: Any,
    target: Any = None,
    title: str = "",
    ncols: int = 2,
    view: tuple[float, float] = (20.0, -110.0),
    *,
    axes: Any | None = None,
) -> tuple[Any, Any]:
    """The arm in each configuration of ``configs`` ``(n, dof)`` as its collision capsules
    (segments drawn as thick lines, width ∝ radius), the checker's obstacles (grey, every
    shape: see :func:`draw_obstacle`), the target
    (a red star), one panel per configuration, all in the same box around the base, the
    obstacles, the target and the arms (the floor ``z = 0`` at the bottom). ``axes``:
    existing 3-D axes (at least ``n``). Returns ``(fig, axes)``."""
    plt = _pyplot()
    q = _configs(configs, checker.robot.dof)
    n = max(len(q), 1)
    capsules = [checker.world_capsules(qi) for qi in q]
    # a box around the base, the obstacles, the target and the arms
    pts = [np.asarray(checker.robot.base_position, dtype=np.float64)]
    for o in checker.obstacles:
        pts.extend(obstacle_bounds(o))
    if target is not None:
        pts.append(np.asarray(target, dtype=np.float64))
    for a, b, r in capsules:
        rr = np.asarray(r, dtype=np.float64)[:, None]
        pts.extend([np.asarray(a) + rr, np.asarray(a) - rr, np.asarray(b) + rr, np.asarray(b) - rr])
    allp = _finite(np.vstack([np.reshape(p, (-1, 3)) for p in pts]))
    lo, hi = allp.min(0), allp.max(0)
    lo[2] = min(lo[2], 0.0)  # the floor at the bottom
    center = (lo + hi) / 2
    half = max(float((hi - lo).max()) / 2 + 0.05, 0.4)
    center[2] = max(center[2], lo[2] + half)
    if axes is None:
        nrows = math.ceil(n / ncols)
        fh = 4.0 * nrows + 0.5
        fig = plt.figure(figsize=(4.2 * min(n, ncols), fh))
        axes = [fig.add_subplot(nrows, min(n, ncols), i + 1, projection="3d") for i in range(n)]
        fig.subplots_adjust(
            left=0.02, right=0.98, bottom=0.02, top=1 - 0.6 / fh, wspace=0.08, hspace=0.12
        )
    else:
        axes = list(np.ravel(np.asarray(axes, dtype=object)))
        if len(axes) < n:
            raise InputError(f"axes: need at least {n} axes, got {len(axes)}")
        fig = axes[0].figure
    pos = axes[0].get_position()
    side_in = min(pos.width * fig.get_figwidth(), pos.height * fig.get_figheight())
    points_per_m = 0.55 * 72 * side_in / (2 * half)  # the cube's edge, shrunk by the 3D view
    for i, ax in enumerate(axes[:n]):
        for o in checker.obstacles:
            draw_obstacle(ax, o, points_per_m)
        if i < len(q):
            a, b, r = capsules[i]
            for j in range(len(r)):
                ax.plot(
                    [a[j, 0], b[j, 0]],
                    [a[j, 1], b[j, 1]],
                    [a[j, 2], b[j, 2]],
                    color=ORANGE,
                    linewidth=max(1.0, 2 * r[j] * points_per_m),
                    alpha=0.6,
                    solid_capstyle="round",
                )
            if len(q) > 1:
                ax.set_title(f"configuration {i + 1}", fontsize=9, pad=0)
        if target is not None:
            t = np.asarray(target, dtype=np.float64)
            ax.plot(
                [t[0]],
                [t[1]],
                [t[2]],
                ls="",
                marker="*",
                markersize=13,
                color=RED,
                markeredgecolor="k",
                markeredgewidth=0.6,
                zorder=100,
            )  # fmt: skip; a line, not a collection: drawn over the (depth-sorted) boxes
        ax.set_xlim(center[0] - half, center[0] + half)
        ax.set_ylim(center[1] - half, center[1] + half)
        ax.set_zlim(center[2] - half, center[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(*view)
        ax.set_xlabel("x (m)", fontsize=8, labelpad=0)
        ax.set_ylabel("y (m)", fontsize=8, labelpad=0)
        ax.set_zlabel("z (m)", fontsize=8, labelpad=0)
        ax.tick_params(labelsize=7, pad=0)
    heading = title or f"the arm in {len(q)} configuration{'s' * (len(q) != 1)}"
    fig.suptitle(_wrap(heading, fig.get_figwidth(), 12), fontsize=12)
    return fig, axes


_GREY_RGBA = [0.62, 0.62, 0.62, 1.0]
#: Triangles per PyBullet visual mesh, each drawn both ways (PyBullet refuses meshes of
#: some 10⁵ vertices).
_CHUNK = 5_000
_OCTAHEDRON = (
    np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float),
    np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    ),
)


def _mesh_shapes(pb: Any, tri: np.ndarray, cid: int) -> list[tuple[int, list[float], list[float]]]:
    """PyBullet visual meshes of world triangles ``tri`` ``(m, 3, 3)``, in chunks."""
    out = []
    ident = [0.0, 0.0, 0.0, 1.0]
    for k in range(0, len(tri), _CHUNK):
        part = tri[k : k + _CHUNK]
        v = np.concatenate([part, part[:, ::-1]]).reshape(-1, 3)  # both sides show
        shape = pb.createVisualShape(
            pb.GEOM_MESH,
            vertices=v.tolist(),
            indices=np.arange(len(v)).tolist(),
            rgbaColor=_GREY_RGBA,
            physicsClientId=cid,
        )
        out.append((shape, [0.0, 0.0, 0.0], ident))
    return out


def _visual_shapes(pb: Any, o: Any, cid: int) -> list[tuple[int, list[float], list[float]]]:
    """``(visual shape, position, xyzw)`` of the PyBullet bodies that show obstacle ``o``:
    primitives for boxes, spheres, cylinders and capsules, meshes for the meshes (at most
    :data:`MAX_DRAWN_TRIANGLES` triangles) and a cloud's points (at most
    :data:`MAX_RENDERED_POINTS`, each an octahedron of its radius)."""
    from mace.collision import Box, Capsule, Cylinder, PointCloud, Sphere

    ident = [0.0, 0.0, 0.0, 1.0]
    if isinstance(o, Box):
        s = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=list(o.half_size), rgbaColor=_GREY_RGBA, physicsClientId=cid
        )
        return [(s, list(o.center), list(o.quat_xyzw))]
    if isinstance(o, Sphere):
        s = pb.createVisualShape(
            pb.GEOM_SPHERE, radius=o.radius, rgbaColor=_GREY_RGBA, physicsClientId=cid
        )
        return [(s, list(o.center), ident)]
    if isinstance(o, (Cylinder, Capsule)):
        kind = pb.GEOM_CYLINDER if isinstance(o, Cylinder) else pb.GEOM_CAPSULE
        s = pb.createVisualShape(
            kind, radius=o.radius, length=o.length, rgbaColor=_GREY_RGBA, physicsClientId=cid
        )
        return [(s, list(o.center), list(o.quat_xyzw))]
    if isinstance(o, PointCloud):
        pts = o.points[_subset(len(o.points), MAX_RENDERED_POINTS)]
        v, f = _OCTAHEDRON
        tri = (pts[:, None, None, :] + o.radius * v[f][None]).reshape(-1, 3, 3)
        return _mesh_shapes(pb, tri, cid)
    tri = _triangles(o)
    if tri is None:
        raise InputError(f"obstacles: not an obstacle: {type(o).__name__}")
    return _mesh_shapes(pb, tri, cid)


def render_arms(
    robot: Any,
    obstacles: Sequence[Any],
    configs: Any,
    target: Any = None,
    title: str = "",
    ncols: int = 2,
    size: tuple[int, int] = (480, 400),
    camera: tuple[float, float, float] = (1.6, 35.0, -25.0),
    *,
    axes: Any | None = None,
) -> tuple[Any, Any]:
    """The arm in each configuration of ``configs`` ``(n, dof)`` as PyBullet draws it — its
    visual meshes, the obstacles (grey, every shape: see :func:`_visual_shapes`) and the
    target (a small red sphere) — rendered with
    PyBullet's software renderer (``getCameraImage`` in DIRECT mode, no display needed), one
    panel per configuration. ``camera`` is ``(distance, yaw, pitch)`` in degrees, looking at
    the middle of the obstacles and the target. ``axes``: existing 2-D axes (at least ``n``).
    Returns ``(fig, axes)``."""
    import pybullet as pb

    from mace._bullet import BulletWorld

    plt = _pyplot()
    q = _configs(configs, robot.dof)
    with BulletWorld(robot) as world:
        cid = world.cid
        look = [np.mean(obstacle_bounds(o), axis=0) for o in obstacles]
        for o in obstacles:
            for shape, pos, quat in _visual_shapes(pb, o, cid):
                pb.createMultiBody(
                    0,
                    baseVisualShapeIndex=shape,
                    basePosition=pos,
                    baseOrientation=quat,
                    physicsClientId=cid,
                )
        if target is not None:
            t = np.asarray(target, dtype=np.float64)
            look.append(t)
            dot = pb.createVisualShape(
                pb.GEOM_SPHERE, radius=0.015, rgbaColor=[0.9, 0.1, 0.1, 1], physicsClientId=cid
            )
            pb.createMultiBody(
                0, baseVisualShapeIndex=dot, basePosition=list(t), physicsClientId=cid
            )
        # between the base and the obstacles, at the arm's height
        base = np.asarray(robot.base_position, dtype=np.float64)
        focus = (np.mean(look, axis=0) + base) / 2 if look else base + [0.3, 0.0, 0.0]
        focus[2] = base[2] + 0.4
        dist, yaw, pitch = camera
        w, h = size
        view = pb.computeViewMatrixFromYawPitchRoll(
            list(focus), dist, yaw, pitch, 0.0, 2, physicsClientId=cid
        )
        proj = pb.computeProjectionMatrixFOV(50.0, w / h, 0.05, 10.0, physicsClientId=cid)
        images = []
        for k in range(len(q)):
            world.set(q[k])
            img = pb.getCameraImage(
                w, h, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid
            )[2]
            images.append(np.reshape(np.asarray(img, dtype=np.uint8), (h, w, 4))[..., :3])
    n = max(len(images), 1)
    own = axes is None
    if own:
        nrows = math.ceil(n / ncols)
        fig, grid = plt.subplots(
            nrows, min(n, ncols), figsize=(4.2 * min(n, ncols), 3.6 * nrows), squeeze=False
        )
        flat = list(grid.ravel())
    else:
        flat = list(np.ravel(np.asarray(axes, dtype=object)))
        if len(flat) < len(images):
            raise InputError(f"axes: need at least {len(images)} axes, got {len(flat)}")
        fig = flat[0].figure
    for i, (ax, img) in enumerate(zip(flat, images, strict=False)):
        ax.imshow(img)
        ax.set_xticks([])
        ax.set_yticks([])
        for spine in ax.spines.values():
            spine.set_color("#c8c8c8")  # a thin frame: where one render ends
        if len(images) > 1:
            ax.set_title(f"configuration {i + 1}", fontsize=9)
    for ax in flat[len(images) :]:
        ax.set_axis_off()
    heading = title or f"the arm in {len(q)} configuration{'s' * (len(q) != 1)}"
    fig.suptitle(_wrap(heading, fig.get_figwidth(), 12), fontsize=12)
    if own:
        fig.tight_layout(
            pad=0.3, h_pad=0.6, w_pad=0.3, rect=(0, 0, 1, 1 - 0.35 / fig.get_figheight())
        )
    return fig, flat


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

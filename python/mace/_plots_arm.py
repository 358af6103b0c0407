"""The arm in its scenes (the reach domain's figures): :func:`plot_arms` draws arm
configurations with matplotlib, :func:`render_arms` renders them with PyBullet, and
:func:`draw_obstacle` / :func:`obstacle_bounds` draw and bound one obstacle of
:mod:`mace.collision`. Re-exported by :mod:`mace.plots`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from mace._plots_base import ORANGE, RED, _finite, _pyplot, _wrap
from mace.errors import InputError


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

"""Obstacles of any shape for :class:`mace.collision.ArmChecker` (world frame):
:class:`Box`, :class:`Sphere`, :class:`Cylinder`, :class:`Capsule`, :class:`ConvexMesh`,
:class:`TriangleMesh` (a surface) and :class:`PointCloud` (a ball on every point) — the
:data:`Obstacle` union — and the arrays the Rust checker takes of them. Re-exported by
:mod:`mace.collision` (where they are documented) and :mod:`mace.scoring`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mace import _validate


def _vector(value: Any, n: int, arg: str) -> tuple[float, ...]:
    return tuple(float(v) for v in _validate.vector(arg, value, n))


@dataclass(frozen=True, init=False)
class Box:
    """An oriented box obstacle.

    Args:
        center: ``(x, y, z)`` of its centre, world frame (m).
        size: full edge lengths ``(lx, ly, lz)`` along its own axes, each > 0 (m).
        quat_xyzw: its orientation as a quaternion ``(x, y, z, w)``. Any finite non-zero
            quaternion is accepted and normalised; a zero or non-finite one raises
            :class:`~mace.InputError`.

    Raises:
        InputError: wrong lengths, non-finite values, sizes ≤ 0, a zero quaternion.
    """

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]

    def __init__(
        self,
        center: Sequence[float],
        size: Sequence[float],
        quat_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        c = _vector(center, 3, "center")
        s = _vector(size, 3, "size")
        if min(s) <= 0.0:
            raise _validate.fail("size", "3 edge lengths > 0", s)
        q = _quat(quat_xyzw)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", s)
        object.__setattr__(self, "quat_xyzw", q)

    @property
    def half_size(self) -> tuple[float, float, float]:
        """Half edge lengths."""
        return (self.size[0] / 2, self.size[1] / 2, self.size[2] / 2)

    def rotation(self) -> np.ndarray:
        """``(3, 3)`` rotation matrix (box frame → world)."""
        x, y, z, w = self.quat_xyzw
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )


#: A point or quaternion argument: a sequence of floats or a numpy array.
_Vector = Sequence[float] | np.ndarray

#: The most vertices, faces or points one obstacle may have.
MAX_ELEMENTS = 10_000_000
#: The largest mesh file :func:`obstacle_from_dict` reads (bytes).
MAX_MESH_BYTES = 1 << 28


def _quat(value: Any, arg: str = "quat_xyzw") -> tuple[float, float, float, float]:
    q = _vector(value, 4, arg)
    norm = math.sqrt(sum(v * v for v in q))
    if math.isinf(norm):  # the squares overflow: scale first (others stay bit-identical)
        big = max(abs(v) for v in q)
        q = tuple(v / big for v in q)
        norm = math.sqrt(sum(v * v for v in q))
    if norm < 1e-12:
        raise _validate.fail(arg, "a non-zero quaternion", q)
    if abs(norm - 1.0) <= 1e-15:  # already normalised: kept as it is (round trips)
        return (q[0], q[1], q[2], q[3])
    return (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm)


def _positive(value: Any, arg: str) -> float:
    out = _validate.positive_real(arg, value)
    if not math.isfinite(out):
        raise _validate.fail(arg, "a finite number > 0", value)
    return float(out)


def _rotation(q: tuple[float, float, float, float]) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _points(value: Any, arg: str, what: str = "vertices") -> np.ndarray:
    """A read-only ``(n, 3)`` float64 array of finite values, 1 ≤ n ≤ MAX_ELEMENTS."""
    if "torch" in sys.modules and isinstance(value, sys.modules["torch"].Tensor):
        value = value.detach().cpu().double().numpy()
    try:
        raw = np.asarray(value)
        if raw.dtype.kind not in "fiu":
            raise TypeError
    except (TypeError, ValueError, OverflowError):
        raise _validate.fail(arg, f"an (n, 3) array of finite {what}", type(value)) from None
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise _validate.fail_shape(arg, "shape (n, 3)", raw.shape)
    if raw.shape[0] == 0:
        raise _validate.fail_shape(arg, f"at least one of the {what}", raw.shape)
    if raw.shape[0] > MAX_ELEMENTS:
        raise _validate.fail_shape(arg, f"at most {MAX_ELEMENTS:,} {what}", raw.shape)
    with np.errstate(over="ignore", invalid="ignore"):
        arr = np.array(raw, dtype=np.float64, order="C")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _validate.fail(f"{arg}[{i}]", "3 finite numbers", raw[i].tolist())
    arr.setflags(write=False)
    return arr


def _faces(value: Any, n_vertices: int) -> np.ndarray:
    if "torch" in sys.modules and isinstance(value, sys.modules["torch"].Tensor):
        value = value.detach().cpu().numpy()
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise _validate.fail("faces", "an (m, 3) array of vertex indices", type(value)) from None
    if raw.dtype.kind not in "iu" and not (raw.dtype.kind == "f" and raw.size == 0):
        if raw.dtype.kind == "f" and np.all(np.isfinite(raw)) and np.all(raw == np.round(raw)):
            pass  # whole floats (e.g. from JSON "1.0") are accepted as indices
        else:
            raise _validate.fail_dtype("faces", "integer vertex indices", raw.dtype)
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise _validate.fail_shape("faces", "shape (m, 3)", raw.shape)
    if raw.shape[0] == 0:
        raise _validate.fail_shape("faces", "at least one triangle", raw.shape)
    if raw.shape[0] > MAX_ELEMENTS:
        raise _validate.fail_shape("faces", f"at most {MAX_ELEMENTS:,} triangles", raw.shape)
    lo, hi = raw.min(), raw.max()
    if lo < 0 or hi >= n_vertices:
        bad = np.flatnonzero(((raw < 0) | (raw >= n_vertices)).any(axis=1))[0]
        raise _validate.fail(
            f"faces[{int(bad)}]", f"indices in [0, {n_vertices})", raw[bad].tolist()
        )
    arr = np.array(raw, dtype=np.int64, order="C")
    arr.setflags(write=False)
    return arr


def _array_key(a: np.ndarray) -> tuple[Any, ...]:
    return (a.shape, a.tobytes())


class _ArrayShape:
    """Equality and hashing by value for the obstacles that hold arrays."""

    _fields: tuple[str, ...] = ()

    def _key(self) -> tuple[Any, ...]:
        out = []
        for f in self._fields:
            v = getattr(self, f)
            out.append(_array_key(v) if isinstance(v, np.ndarray) else v)
        return tuple(out)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self._key() == other._key()  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._key()))


class _Mesh(_ArrayShape):
    """What :class:`ConvexMesh` and :class:`TriangleMesh` share: vertices in their own frame,
    placed by ``position`` and ``quat_xyzw``."""

    vertices: np.ndarray
    position: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]

    def _place(self, position: _Vector, quat_xyzw: _Vector) -> None:
        object.__setattr__(self, "position", _vector(position, 3, "position"))
        object.__setattr__(self, "quat_xyzw", _quat(quat_xyzw))

    def world_vertices(self) -> np.ndarray:
        """``(n, 3)`` vertices in the world frame."""
        return self.vertices @ _rotation(self.quat_xyzw).T + np.asarray(self.position)


@dataclass(frozen=True, init=False)
class Sphere:
    """A sphere obstacle.

    Args:
        center: ``(x, y, z)`` of its centre, world frame (m).
        radius: its radius, > 0 (m).

    Raises:
        InputError: a wrong length, non-finite values, a radius ≤ 0.
    """

    center: tuple[float, float, float]
    radius: float

    def __init__(self, center: _Vector, radius: float) -> None:
        object.__setattr__(self, "center", _vector(center, 3, "center"))
        object.__setattr__(self, "radius", _positive(radius, "radius"))


@dataclass(frozen=True, init=False)
class _Axial:
    """A shape of a ``radius`` around a ``length`` along its own ``z`` axis, centred on
    ``center``: the fields and checks :class:`Cylinder` and :class:`Capsule` share."""

    center: tuple[float, float, float]
    radius: float
    length: float
    quat_xyzw: tuple[float, float, float, float]

    def __init__(
        self,
        center: _Vector,
        radius: float,
        length: float,
        quat_xyzw: _Vector = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        object.__setattr__(self, "center", _vector(center, 3, "center"))
        object.__setattr__(self, "radius", _positive(radius, "radius"))
        object.__setattr__(self, "length", _positive(length, "length"))
        object.__setattr__(self, "quat_xyzw", _quat(quat_xyzw))

    def rotation(self) -> np.ndarray:
        """``(3, 3)`` rotation matrix (the shape's frame → world)."""
        return _rotation(self.quat_xyzw)


@dataclass(frozen=True, init=False)
class Cylinder(_Axial):
    """A solid cylinder obstacle, its axis along its own ``z`` axis (the URDF, MoveIt and
    PyBullet convention).

    Args:
        center: ``(x, y, z)`` of its centre (the middle of its axis), world frame (m).
        radius: its radius, > 0 (m).
        length: its full height along the axis, > 0 (m).
        quat_xyzw: its orientation, as for :class:`Box`.

    Raises:
        InputError: wrong lengths, non-finite values, radius or length ≤ 0, a zero
            quaternion.
    """

    def axis(self) -> np.ndarray:
        """The unit axis (world frame)."""
        return _rotation(self.quat_xyzw)[:, 2]


@dataclass(frozen=True, init=False)
class Capsule(_Axial):
    """A capsule obstacle: the points within ``radius`` of a segment of ``length`` along
    its own ``z`` axis, centred on ``center`` (PyBullet's ``GEOM_CAPSULE``, ``height`` =
    ``length``: the distance between the centres of its two caps).

    Args:
        center: ``(x, y, z)`` of the segment's middle, world frame (m).
        radius: its radius, > 0 (m).
        length: the segment's length, > 0 (m); the capsule is ``length + 2 radius`` long.
        quat_xyzw: its orientation, as for :class:`Box`.

    Raises:
        InputError: wrong lengths, non-finite values, radius or length ≤ 0, a zero
            quaternion.
    """

    def endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """The segment's two ends (world frame)."""
        c = np.asarray(self.center)
        half = _rotation(self.quat_xyzw)[:, 2] * (self.length / 2)
        return c - half, c + half


@dataclass(frozen=True, init=False, eq=False)
class ConvexMesh(_Mesh):
    """A convex obstacle: the convex hull of ``vertices`` (its own frame), placed by
    ``position`` and ``quat_xyzw`` (PyBullet's ``GEOM_MESH``, which collides the hull).

    Args:
        vertices: ``(n, 3)`` points, n ≥ 4, not all in one plane (m).
        position: where its frame's origin is, world frame (m).
        quat_xyzw: its orientation, as for :class:`Box`.

    Raises:
        InputError: a wrong shape, non-finite values, fewer than 4 vertices or all in one
            plane, more than :data:`MAX_ELEMENTS`, a zero quaternion.
    """

    _fields = ("vertices", "position", "quat_xyzw")
    vertices: np.ndarray
    position: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]

    def __init__(
        self,
        vertices: Any,
        position: _Vector = (0.0, 0.0, 0.0),
        quat_xyzw: _Vector = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        v = _points(vertices, "vertices")
        if v.shape[0] < 4 or not _solid(v):
            raise _validate.fail(
                "vertices", "at least 4 points not all in one plane", f"{v.shape[0]} points"
            )
        object.__setattr__(self, "vertices", v)
        self._place(position, quat_xyzw)

    def __repr__(self) -> str:
        return (
            f"ConvexMesh({self.vertices.shape[0]} vertices, position={self.position}, "
            f"quat_xyzw={self.quat_xyzw})"
        )


@dataclass(frozen=True, init=False, eq=False)
class TriangleMesh(_Mesh):
    """A triangle surface obstacle (not a solid: the arm collides where it touches a
    triangle, not inside a closed mesh), placed by ``position`` and ``quat_xyzw``
    (PyBullet's ``GEOM_MESH`` with ``flags=GEOM_FORCE_CONCAVE_TRIMESH``).

    Args:
        vertices: ``(n, 3)`` points (its own frame, m).
        faces: ``(m, 3)`` integer indices into ``vertices``, one triangle a row.
        position: where its frame's origin is, world frame (m).
        quat_xyzw: its orientation, as for :class:`Box`.

    Raises:
        InputError: wrong shapes, non-finite values, no faces, an index out of range, all
            triangles of zero area, more than :data:`MAX_ELEMENTS` vertices or faces, a zero
            quaternion.
    """

    _fields = ("vertices", "faces", "position", "quat_xyzw")
    vertices: np.ndarray
    faces: np.ndarray
    position: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]

    def __init__(
        self,
        vertices: Any,
        faces: Any,
        position: _Vector = (0.0, 0.0, 0.0),
        quat_xyzw: _Vector = (0.0, 0.0, 0.0, 1.0),
    ) -> None:
        v = _points(vertices, "vertices")
        f = _faces(faces, v.shape[0])
        tri = v[f]
        area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        if not np.any(area > 0.0):
            raise _validate.fail("faces", "at least one triangle of non-zero area", "none")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        self._place(position, quat_xyzw)

    def __repr__(self) -> str:
        return (
            f"TriangleMesh({self.vertices.shape[0]} vertices, {self.faces.shape[0]} faces, "
            f"position={self.position}, quat_xyzw={self.quat_xyzw})"
        )


@dataclass(frozen=True, init=False, eq=False)
class PointCloud(_ArrayShape):
    """A point-cloud obstacle (e.g. a depth camera's): a sphere of ``radius`` on every
    point.

    Args:
        points: ``(n, 3)`` points, world frame (m), 1 ≤ n ≤ :data:`MAX_ELEMENTS`.
        radius: the spheres' radius, > 0 (m).

    Raises:
        InputError: a wrong shape, non-finite values, no points or too many, radius ≤ 0.
    """

    _fields = ("points", "radius")
    points: np.ndarray
    radius: float

    def __init__(self, points: Any, radius: float) -> None:
        object.__setattr__(self, "points", _points(points, "points", "points"))
        object.__setattr__(self, "radius", _positive(radius, "radius"))

    def __repr__(self) -> str:
        return f"PointCloud({self.points.shape[0]} points, radius={self.radius})"


def _solid(v: np.ndarray) -> bool:
    """Whether points span 3 dimensions (not all on one plane or line)."""
    c = v - v.mean(axis=0)
    scale = float(np.abs(c).max())
    if scale == 0.0:
        return False
    s = np.linalg.svd(c / scale, compute_uv=False)
    return bool(s[2] > 1e-9 * s[0])


#: Any obstacle :class:`ArmChecker` takes.
Obstacle = Box | Sphere | Cylinder | Capsule | ConvexMesh | TriangleMesh | PointCloud
#: The obstacle classes (for ``isinstance``).
OBSTACLE_TYPES = (Box, Sphere, Cylinder, Capsule, ConvexMesh, TriangleMesh, PointCloud)


#: What convex and triangle meshes are grown by (m): PyBullet's collision margin of a
#: mesh shape (1 mm) with 0.1 mm to spare, as for the links' hulls.
MESH_PAD = 0.0011


def _shape_args(shapes: Sequence[Obstacle]) -> dict[str, np.ndarray]:
    """The non-box obstacles as the Rust checker takes them, in world coordinates (one
    array per kind; no Python loop over points or triangles)."""
    out: dict[str, np.ndarray] = {}
    spheres = [(*o.center, o.radius) for o in shapes if isinstance(o, Sphere)]
    if spheres:
        out["spheres"] = np.array(spheres, dtype=np.float64).reshape(-1, 4)
    caps = []
    for o in shapes:
        if isinstance(o, Capsule):
            a, b = o.endpoints()
            caps.append((*a, *b, o.radius))
    if caps:
        out["capsules"] = np.array(caps, dtype=np.float64).reshape(-1, 7)
    cyl = [
        (*o.center, *o.axis(), o.radius, o.length / 2) for o in shapes if isinstance(o, Cylinder)
    ]
    if cyl:
        out["cylinders"] = np.array(cyl, dtype=np.float64).reshape(-1, 8)
    convex = [o for o in shapes if isinstance(o, ConvexMesh)]
    if convex:
        out["convex_sizes"] = np.array([o.vertices.shape[0] for o in convex], dtype=np.int64)
        out["convex_vertices"] = np.ascontiguousarray(
            np.concatenate([o.world_vertices() for o in convex]), dtype=np.float64
        )
        out["convex_pads"] = np.full(len(convex), MESH_PAD)
    meshes = [o for o in shapes if isinstance(o, TriangleMesh)]
    if meshes:
        out["mesh_sizes"] = np.array([o.faces.shape[0] for o in meshes], dtype=np.int64)
        out["mesh_triangles"] = np.ascontiguousarray(
            np.concatenate([o.world_vertices()[o.faces].reshape(-1, 9) for o in meshes]),
            dtype=np.float64,
        )
        out["mesh_pads"] = np.full(len(meshes), MESH_PAD)
    clouds = [o for o in shapes if isinstance(o, PointCloud)]
    if clouds:
        out["balls"] = np.ascontiguousarray(
            np.concatenate(
                [np.column_stack([o.points, np.full(len(o.points), o.radius)]) for o in clouds]
            ),
            dtype=np.float64,
        )
    return out


# named by mace.collision, which re-exports them (where they were first defined): pickles
# and digests of them stay the same
for _cls in (Box, Sphere, Cylinder, Capsule, ConvexMesh, TriangleMesh, PointCloud):
    _cls.__module__ = "mace.collision"

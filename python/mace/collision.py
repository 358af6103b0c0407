"""Arm collision checking against boxes, the floor and the arm itself (Rust core).

Public names are re-exported by :mod:`mace.scoring`: :class:`Box`, :class:`ArmChecker`,
:class:`ArmCheck` and the verdict codes.

Geometry (``geometry=``): each link is the convex hull of its collision mesh grown by
PyBullet's 1 mm margin (``"hull"``, the default: the shape PyBullet collides), behind a broad
phase of capsules fitted around it; or the capsules alone (``"capsules"``: faster, looser —
the hand's capsule has a 5 cm radius). See :mod:`mace.robots`. Obstacles are oriented
boxes; the floor is the plane ``z = 0``. Every test is an exact distance computation in
float64 — segment–box and segment–segment for the capsules (after bounding spheres), GJK
on the hull vertices for the hulls — conservative with respect to PyBullet. One call checks
a whole batch, multi-threaded, with the GIL released.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from mace import _core, _validate
from mace._arrays import float_array
from mace.robots import UrdfRobot

__all__ = [
    "FLOOR",
    "FREE",
    "GEOMETRIES",
    "OBSTACLE",
    "OUT_OF_LIMITS",
    "SELF_COLLISION",
    "ArmCheck",
    "ArmChecker",
    "Box",
]

#: Verdict codes of :meth:`ArmChecker.check_detailed` (the first problem found, in this order).
FREE, OUT_OF_LIMITS, FLOOR, OBSTACLE, SELF_COLLISION = 0, 1, 2, 3, 4

#: The collision models :class:`ArmChecker` offers (``geometry=``).
GEOMETRIES = ("hull", "capsules")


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
        q = _vector(quat_xyzw, 4, "quat_xyzw")
        norm = math.sqrt(sum(v * v for v in q))
        if math.isinf(norm):  # the squares overflow: scale first (others stay bit-identical)
            big = max(abs(v) for v in q)
            q = tuple(v / big for v in q)
            norm = math.sqrt(sum(v * v for v in q))
        if norm < 1e-12:
            raise _validate.fail("quat_xyzw", "a non-zero quaternion", q)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", s)
        object.__setattr__(self, "quat_xyzw", tuple(v / norm for v in q))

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


class ArmCheck(NamedTuple):
    """Result of :meth:`ArmChecker.check_detailed`."""

    #: ``(B,)`` bool: in collision, or outside the joint limits.
    collides: Any
    #: ``(B, 3)`` end-effector positions.
    ee: Any
    #: ``(B,)`` uint8 verdict codes: FREE, OUT_OF_LIMITS, FLOOR, OBSTACLE, SELF_COLLISION.
    verdict: Any


class ArmChecker:
    """Batched collision checker of a robot arm in a scene of boxes.

    Args:
        robot: the arm (e.g. :class:`mace.robots.Panda`), placed by its ``base_position``.
        obstacles: :class:`Box` obstacles (world frame).
        floor: check the floor plane ``z = 0`` (every link but the base, which stands on it).
        self_collision: check pairs of non-adjacent links
            (:attr:`~mace.robots.UrdfRobot.self_collision_pairs`).
        margin: clearance (m, ≥ 0) the arm must keep from obstacles and the floor.
        geometry: the links' collision shapes. ``"hull"`` (default): the convex hull of each
            link's collision mesh grown by :data:`~mace.robots.HULL_MARGIN` (PyBullet's
            shape and margin, with 0.1 mm to spare), every capsule contact confirmed on the
            hulls by an exact GJK test. ``"capsules"``: the fitted capsules alone
            (:attr:`~mace.robots.UrdfRobot.capsules`) — 1.4–2.3× faster (random to
            near-target configurations), but they report contact where the hulls are
            centimetres apart (the hand's capsule has a 5 cm radius). Neither reports free
            where PyBullet's ``getClosestPoints`` finds contact.

    Configurations outside the joint limits are reported as colliding (``collides`` is
    ``True``; :meth:`check_detailed` tells them apart with the ``OUT_OF_LIMITS`` verdict).
    Non-finite joint values raise :class:`~mace.InputError`.
    """

    def __init__(
        self,
        robot: UrdfRobot,
        obstacles: Iterable[Box] | Box | None = (),
        floor: bool = True,
        self_collision: bool = True,
        margin: float = 0.0,
        geometry: str = "hull",
    ) -> None:
        if not isinstance(robot, UrdfRobot):
            raise _validate.fail("robot", "a mace.robots robot", type(robot))
        if obstacles is None:
            obstacles = ()
        elif isinstance(obstacles, Box):
            obstacles = (obstacles,)
        try:
            boxes = list(obstacles)
        except TypeError:
            raise _validate.fail(
                "obstacles", "Boxes (an iterable, one Box or None)", obstacles
            ) from None
        for i, b in enumerate(boxes):
            if not isinstance(b, Box):
                raise _validate.fail("obstacles", f"a Box as item {i}", b)
        margin = _validate.nonneg_real("margin", margin)
        geometry = _validate.choice("geometry", geometry, GEOMETRIES)
        self.robot = robot
        self.geometry = geometry
        self.obstacles: tuple[Box, ...] = tuple(boxes)
        self.floor = bool(floor)
        self.self_collision = bool(self_collision)
        self.margin = float(margin)
        caps = robot.capsules
        index = {n: i for i, n in enumerate(robot.link_names)}
        pairs = np.array(
            [(index[a], index[b]) for a, b in robot.self_collision_pairs], dtype=np.int64
        ).reshape(-1, 2)
        floor_links = np.ones(robot.num_links, dtype=bool)
        floor_links[0] = False  # the base stands on the floor
        n = len(boxes)
        centers = np.array([b.center for b in boxes], dtype=np.float64).reshape(n, 3)
        halves = np.array([b.half_size for b in boxes], dtype=np.float64).reshape(n, 3)
        quats = np.array([b.quat_xyzw for b in boxes], dtype=np.float64).reshape(n, 4)
        hull_args: tuple[np.ndarray, ...] = ()
        if geometry == "hull":
            h = robot.hulls
            hull_args = (h.link, np.diff(h.offsets), h.vertices, h.pad)
        self._core = _core.ArmCollisionChecker(
            robot._chain,
            caps.link,
            caps.a,
            caps.b,
            caps.radius,
            floor_links,
            pairs,
            robot._ee_index,
            centers,
            halves,
            quats,
            0.0 if self.floor else None,
            self.self_collision,
            self.margin,
            *hull_args,
        )

    def check_detailed(self, q: Any) -> ArmCheck:
        """Checks configurations ``q`` ``(B, dof)`` (or one ``(dof,)``: then the outputs have
        no batch axis).

        Returns:
            :class:`ArmCheck` ``(collides (B,) bool, ee (B, 3), verdict (B,) uint8)``. numpy
            arrays, or torch tensors on ``q``'s device if ``q`` is a tensor; ``ee`` has
            ``q``'s float dtype (float32 stays float32, anything else float64).

        Raises:
            InputError: wrong shape, non-numeric or non-finite joint values.
        """
        arr, origin = float_array(q, "q")
        dtype = arr.dtype
        single = arr.ndim == 1
        if single:
            arr = arr[None]
        dof = self.robot.dof
        if arr.ndim != 2 or arr.shape[1] != dof:
            raise _validate.fail_shape("q", f"shape (B, {dof}) or ({dof},)", np.shape(q))
        arr = np.ascontiguousarray(arr, dtype=np.float64)
        collides, ee, verdict = self._core.check(arr)
        ee = ee.astype(dtype, copy=False)
        if single:
            collides, ee, verdict = np.asarray(collides[0]), ee[0], np.asarray(verdict[0])
        return ArmCheck(origin.back(collides), origin.back(ee), origin.back(verdict))

    def check(self, q: Any) -> tuple[Any, Any]:
        """``(collides (B,) bool, ee (B, 3))`` for configurations ``q`` ``(B, dof)``; see
        :meth:`check_detailed`. Out-of-limit configurations count as colliding."""
        r = self.check_detailed(q)
        return r.collides, r.ee

    def world_capsules(self, q: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arm's capsules in world coordinates for one configuration ``(dof,)``:
        ``(a (C, 3), b (C, 3), radius (C,))`` — for plots and debugging (with
        ``geometry="hull"`` they are the broad phase, not the collision shape)."""
        arr, _ = float_array(q, "q", dtype=np.dtype(np.float64))
        if arr.shape != (self.robot.dof,):
            raise _validate.fail_shape("q", f"shape ({self.robot.dof},)", arr.shape)
        return self._core.world_capsules(arr)

    def __repr__(self) -> str:
        return (
            f"ArmChecker({self.robot!r}, {len(self.obstacles)} boxes, floor={self.floor}, "
            f"self_collision={self.self_collision}, margin={self.margin}, "
            f"geometry={self.geometry!r})"
        )

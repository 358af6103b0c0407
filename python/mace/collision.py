"""Arm collision checking against obstacles of any shape, the floor and the arm itself
(Rust core).

Obstacles: :class:`Box`, :class:`Sphere`, :class:`Cylinder`, :class:`Capsule`,
:class:`ConvexMesh`, :class:`TriangleMesh` (a surface) and :class:`PointCloud` (a ball on
every point) — the :data:`Obstacle` union; :func:`obstacle_to_dict` /
:func:`obstacle_from_dict` are their scene-file form (``docs/obstacles.md``). Public names
are re-exported by :mod:`mace.scoring`.

Geometry (``geometry=``): each link is the convex hull of its collision mesh grown by
PyBullet's 1 mm margin (``"hull"``, the default: the shape PyBullet collides), behind a broad
phase of capsules fitted around it; or the capsules alone (``"capsules"``: faster, looser —
the hand's capsule has a 5 cm radius). See :mod:`mace.robots`. The floor is the plane
``z = 0``. Every test is an exact distance computation in float64 — segment–box,
segment–segment, segment–point for the capsules (after bounding spheres or an AABB tree
over triangles and cloud points), GJK on support maps (hull vertices, exact cylinders,
triangles) for the hulls — conservative with respect to PyBullet. One call checks
a whole batch, multi-threaded, with the GIL released.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np

from mace import _validate
from mace._arm_core import FLOOR, FREE, OBSTACLE, OUT_OF_LIMITS, SELF_COLLISION, arm_core
from mace._arrays import float_array
from mace._rebuilt import Rebuilt
from mace.obstacle_files import obstacle_from_dict, obstacle_to_dict, read_mesh
from mace.obstacles import (
    MAX_ELEMENTS,
    MAX_MESH_BYTES,
    MESH_PAD,
    OBSTACLE_TYPES,
    Box,
    Capsule,
    ConvexMesh,
    Cylinder,
    Obstacle,
    PointCloud,
    Sphere,
    TriangleMesh,
    _rotation,  # noqa: F401 (mace.plots reads it here)
    _shape_args,
)
from mace.robots import UrdfRobot

__all__ = [
    "FLOOR",
    "FREE",
    "GEOMETRIES",
    "MAX_ELEMENTS",
    "MAX_MESH_BYTES",
    "MESH_PAD",
    "OBSTACLE",
    "OBSTACLE_TYPES",
    "OUT_OF_LIMITS",
    "SELF_COLLISION",
    "ArmCheck",
    "ArmChecker",
    "Box",
    "Capsule",
    "ConvexMesh",
    "Cylinder",
    "Obstacle",
    "PointCloud",
    "Sphere",
    "TriangleMesh",
    "obstacle_from_dict",
    "obstacle_to_dict",
    "read_mesh",
]

# FREE, OUT_OF_LIMITS, FLOOR, OBSTACLE, SELF_COLLISION (from mace._arm_core): the verdict
# codes of :meth:`ArmChecker.check_detailed` (the first problem found, in this order).

#: The collision models :class:`ArmChecker` offers (``geometry=``).
GEOMETRIES = ("hull", "capsules")


class ArmCheck(NamedTuple):
    """Result of :meth:`ArmChecker.check_detailed`."""

    #: ``(B,)`` bool: in collision, or outside the joint limits.
    collides: Any
    #: ``(B, 3)`` end-effector positions.
    ee: Any
    #: ``(B,)`` uint8 verdict codes: FREE, OUT_OF_LIMITS, FLOOR, OBSTACLE, SELF_COLLISION.
    verdict: Any


class ArmChecker(Rebuilt):
    """Batched collision checker of a robot arm among obstacles.

    Args:
        robot: the arm (e.g. :class:`mace.robots.Panda`), placed by its ``base_position``.
        obstacles: obstacles of any shape, mixed (world frame): :class:`Box`,
            :class:`Sphere`, :class:`Cylinder`, :class:`Capsule`, :class:`ConvexMesh`
            (grown by PyBullet's 1 mm mesh margin, :data:`MESH_PAD`), :class:`TriangleMesh`
            (a surface, its triangles grown so too) and :class:`PointCloud`; one obstacle,
            an iterable of them or None. A contact with any is the ``OBSTACLE`` verdict.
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
        obstacles: Iterable[Obstacle] | Obstacle | None = (),
        floor: bool = True,
        self_collision: bool = True,
        margin: float = 0.0,
        geometry: str = "hull",
    ) -> None:
        if not isinstance(robot, UrdfRobot):
            raise _validate.fail("robot", "a mace.robots robot", type(robot))
        if obstacles is None:
            obstacles = ()
        elif isinstance(obstacles, OBSTACLE_TYPES):
            obstacles = (obstacles,)
        try:
            shapes = list(obstacles)
        except TypeError:
            raise _validate.fail(
                "obstacles", "obstacles (an iterable, one obstacle or None)", obstacles
            ) from None
        for i, b in enumerate(shapes):
            if not isinstance(b, OBSTACLE_TYPES):
                raise _validate.fail(
                    "obstacles",
                    f"a Box as item {i} (or a Sphere, Cylinder, Capsule, ConvexMesh, ...)",
                    b,
                )
        boxes = [b for b in shapes if isinstance(b, Box)]
        margin = _validate.nonneg_real("margin", margin)
        geometry = _validate.choice("geometry", geometry, GEOMETRIES)
        self.robot = robot
        self.geometry = geometry
        self.obstacles: tuple[Obstacle, ...] = tuple(shapes)
        self.floor = bool(floor)
        self.self_collision = bool(self_collision)
        self.margin = float(margin)
        n = len(boxes)
        centers = np.array([b.center for b in boxes], dtype=np.float64).reshape(n, 3)
        halves = np.array([b.half_size for b in boxes], dtype=np.float64).reshape(n, 3)
        quats = np.array([b.quat_xyzw for b in boxes], dtype=np.float64).reshape(n, 4)
        self._core = arm_core(
            robot,
            self.floor,
            self.self_collision,
            self.margin,
            geometry,
            (centers, halves, quats),
            _shape_args(shapes),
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
            f"ArmChecker({self.robot!r}, {len(self.obstacles)} obstacles, floor={self.floor}, "
            f"self_collision={self.self_collision}, margin={self.margin}, "
            f"geometry={self.geometry!r})"
        )

"""A PyBullet world (DIRECT mode) holding a robot and box obstacles: the reference the parity
tests, ``benches/arm.py`` and the feasibility scripts compare mace's checker against.

PyBullet collides the convex hulls of the URDF's collision meshes; contact means
``getClosestPoints(distance=0)`` returns a point.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pybullet as p


class BulletWorld:
    """``robot`` (a :class:`mace.robots.UrdfRobot`) at its base position with its fingers
    held at ``robot.finger_opening``, the ``obstacles`` (:class:`mace.scoring.Box`) and, with
    ``floor``, a slab whose top is the plane ``z = 0``. ``cid``: an existing PyBullet client
    to add the bodies to (removed again by :meth:`close`); by default a new DIRECT client
    (disconnected by :meth:`close`). Usable as a context manager."""

    def __init__(
        self, robot: Any, obstacles: Iterable[Any] = (), floor: bool = False, cid: int | None = None
    ) -> None:
        self._own = cid is None
        self.cid = p.connect(p.DIRECT) if cid is None else cid
        self.robot = robot
        self.body = p.loadURDF(
            str(robot.urdf_path),
            basePosition=list(robot.base_position),
            useFixedBase=True,
            physicsClientId=self.cid,
        )
        kinds = [
            p.getJointInfo(self.body, j, physicsClientId=self.cid)[2]
            for j in range(p.getNumJoints(self.body, physicsClientId=self.cid))
        ]
        self._link = {n: i - 1 for i, n in enumerate(robot.link_names)}  # PyBullet link ids
        self.arm_joints = [j for j, k in enumerate(kinds) if k == p.JOINT_REVOLUTE]
        self.finger_joints = [j for j, k in enumerate(kinds) if k == p.JOINT_PRISMATIC]
        self.boxes = [self._box(b.half_size, b.center, b.quat_xyzw) for b in obstacles]
        self.floor = self._box((3.0, 3.0, 0.5), (0.0, 0.0, -0.5)) if floor else None

    def _box(
        self,
        half: Sequence[float],
        center: Sequence[float],
        quat: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    ) -> int:
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(half), physicsClientId=self.cid)
        return p.createMultiBody(
            0,
            shape,
            basePosition=list(center),
            baseOrientation=list(quat),
            physicsClientId=self.cid,
        )

    def set(self, q: np.ndarray) -> None:
        """Put the arm in configuration ``q`` ``(dof,)``, fingers held open."""
        for j, v in zip(self.arm_joints, q, strict=True):
            p.resetJointState(self.body, j, float(v), physicsClientId=self.cid)
        for j in self.finger_joints:
            p.resetJointState(self.body, j, self.robot.finger_opening, physicsClientId=self.cid)

    def _touches(self, other: int) -> list[Any]:
        return list(p.getClosestPoints(self.body, other, 0.0, physicsClientId=self.cid))

    def hits_boxes(self) -> bool:
        """Whether the arm, as last :meth:`set`, touches any box."""
        return any(self._touches(o) for o in self.boxes)

    def hits_floor(self) -> bool:
        """Whether a link other than the base (which stands on it) touches the floor."""
        return self.floor is not None and any(pt[3] != -1 for pt in self._touches(self.floor))

    def hits_itself(self, pairs: Iterable[tuple[str, str]]) -> bool:
        """Whether any of the link pairs (by name) touch."""
        return any(
            p.getClosestPoints(
                self.body, self.body, 0.0, self._link[a], self._link[b], physicsClientId=self.cid
            )
            for a, b in pairs
        )

    def close(self) -> None:
        """Remove the bodies (a shared client) or disconnect (an own one)."""
        if self._own:
            p.disconnect(self.cid)
            return
        for o in [*self.boxes, *([self.floor] if self.floor is not None else []), self.body]:
            p.removeBody(o, physicsClientId=self.cid)

    def __enter__(self) -> BulletWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

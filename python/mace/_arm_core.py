"""The Rust core's arm checker built from a robot: its capsules, hulls, self-collision pairs
and the links that may touch the floor, with the obstacles' arrays. Shared by
:class:`mace.collision.ArmChecker` and the self-collision matrix
(:func:`mace.collision_matrix.collision_matrix`), which takes any
:class:`mace.robots.UrdfRobot` (the robot is a parameter: nothing here imports it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mace import _core

#: Verdict codes of :meth:`mace.collision.ArmChecker.check_detailed` (the first problem
#: found, in this order).
FREE, OUT_OF_LIMITS, FLOOR, OBSTACLE, SELF_COLLISION = 0, 1, 2, 3, 4


def arm_core(
    robot: Any,
    floor: bool,
    self_collision: bool,
    margin: float,
    geometry: str,
    boxes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    shapes: dict[str, np.ndarray] | None = None,
) -> Any:
    """A ``mace._core.ArmCollisionChecker`` of ``robot`` (a :class:`mace.robots.UrdfRobot`)
    among ``boxes`` ``(centers (n, 3), half sizes (n, 3), quats (n, 4))`` and the other
    obstacles' ``shapes`` (the keyword arrays of the core), the floor ``z = 0`` if ``floor``;
    ``geometry`` ``"hull"`` or ``"capsules"``."""
    caps = robot.capsules
    index = {n: i for i, n in enumerate(robot.link_names)}
    pairs = np.array(
        [(index[a], index[b]) for a, b in robot.self_collision_pairs], dtype=np.int64
    ).reshape(-1, 2)
    floor_links = np.ones(robot.num_links, dtype=bool)
    # the base stands on the floor: the root and every link rigidly attached to it (a
    # URDF's `world` link fixed to the arm's base, say)
    group = getattr(robot, "_group", None)
    if group is not None and len(group) == robot.num_links:
        floor_links[np.asarray(group) == group[0]] = False
    floor_links[0] = False
    if boxes is None:
        boxes = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)))
    centers, halves, quats = boxes
    hull_args: tuple[np.ndarray, ...] = ()
    if geometry == "hull":
        h = robot.hulls
        hull_args = (h.link, np.diff(h.offsets), h.vertices, h.pad)
    return _core.ArmCollisionChecker(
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
        0.0 if floor else None,
        self_collision,
        margin,
        *hull_args,
        **(shapes or {}),
    )

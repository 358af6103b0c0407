"""What the IK prior is conditioned on and trained with: the condition kinds, quaternions as
rotation matrices, the continuous 6-D representation of a rotation and the pose condition,
and :func:`ik_training_data` — uniform, collision-free configurations with their hand
positions (or poses). Re-exported by :mod:`mace.models.autoregressive`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from mace import _validate
from mace.errors import InputError

if TYPE_CHECKING:
    from mace.robots import UrdfRobot

__all__ = ["CONDITIONS", "ik_training_data", "pose_condition", "quaternion_matrix", "rotation_6d"]

#: The condition kinds of :class:`AutoregressiveIK` and the numbers each feeds the nets.
CONDITIONS = {"position": 3, "pose": 9}


def quaternion_matrix(quaternion: Any, name: str = "orientation") -> np.ndarray:
    """The rotation matrix ``(3, 3)`` (float64) of an xyzw quaternion, normalised first.

    Raises:
        InputError: not 4 finite numbers, or of norm 0 (no rotation), naming ``name``.
    """
    qv = _validate.vector(name, quaternion, 4)
    scale = float(np.abs(qv).max(initial=0.0))
    if scale == 0.0:
        raise _validate.fail(name, "a non-zero xyzw quaternion", qv.tolist())
    qv = qv / scale  # no overflow in the squares
    x, y, z, w = qv / np.linalg.norm(qv)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_6d(rotation: Any) -> np.ndarray:
    """The continuous 6-D representation (Zhou et al. 2019) of rotation matrices
    ``(..., 3, 3)``: their first column then their second, ``(..., 6)``."""
    r = np.asarray(rotation)
    return np.concatenate([r[..., :, 0], r[..., :, 1]], axis=-1)


def pose_condition(positions: Any, rotations: Any) -> np.ndarray:
    """The raw condition of a pose prior, ``(n, 9)`` float32: the hand positions ``(n, 3)``
    (world frame) and the 6-D representation of its rotation matrices ``(n, 3, 3)``."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    return np.concatenate([p, rotation_6d(rotations).reshape(-1, 6)], axis=1).astype(np.float32)


def ik_training_data(
    robot: UrdfRobot,
    n: int,
    seed: int = 0,
    collision_free: bool = True,
    condition: str = "position",
    geometry: str = "capsules",
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` pairs ``(q, ee(q))`` with ``q`` uniform within the joint limits and, when
    ``collision_free``, free of self-collision and of the floor by mace's (conservative)
    capsule check (``geometry="capsules"``, which the shipped prior was trained with; the
    default hull check would also keep the configurations whose capsules overlap but
    whose meshes do not) — no obstacles: the prior's data. The self-collision pairs are the
    robot's (:attr:`~mace.robots.UrdfRobot.self_collision_pairs`, which leave out the pairs
    its collision matrix disables); ``geometry="hull"`` checks the capsules' contacts on the
    convex hulls (as PyBullet and :func:`mace.robots.collision_matrix` do). Returns float32
    arrays ``(n, dof)`` and ``(n, 3)`` — or, with ``condition="pose"``, ``(n, 9)``: the hand
    position and the 6-D representation of its orientation (:func:`pose_condition`).

    Raises:
        InputError: not one configuration of the first batch (at least 1024) is free.
    """
    from mace.collision import ArmChecker

    condition = _validate.choice("condition", condition, tuple(CONDITIONS))
    geometry = _validate.choice("geometry", geometry, ("capsules", "hull"))
    checker = ArmChecker(
        robot, floor=collision_free, self_collision=collision_free, geometry=geometry
    )
    rng_seed = seed
    qs, ees, have = [], [], 0
    while have < n:
        q = robot.random_configurations(max(2 * (n - have), 1024), seed=rng_seed)
        rng_seed += 1_000_003
        collides, ee = checker.check(q)
        keep = ~collides if collision_free else np.ones(len(q), dtype=bool)
        if not keep.any() and not have:
            floor_only = ArmChecker(robot, floor=True, self_collision=False, geometry=geometry)
            if bool(floor_only.check(q[:256])[0].all()):
                why = (
                    "every one touches the floor (z = 0; only the root and the links fixed to "
                    "it may): does the arm stand on the floor at its base_position? (choose "
                    "the base with base_link, mace train ik --base-link NAME)"
                )
            else:
                why = "a link pair that always collides is tested (see the collision matrix)"
            raise InputError(
                f"robot: {robot.urdf_path}: none of {len(q)} random configurations is free of "
                f"self-collision and the floor: {why}"
            )
        qs.append(q[keep])
        ees.append(ee[keep])
        have += int(keep.sum())
    q_all = np.concatenate(qs)[:n]
    ee_all = np.concatenate(ees)[:n]
    if condition == "pose":
        ee_index = robot.link_index(robot.ee_link)
        rot = np.empty((len(q_all), 3, 3))
        for i in range(0, len(q_all), 65536):
            rot[i : i + 65536] = robot.fk(q_all[i : i + 65536])[:, ee_index, :3, :3]
        return q_all.astype(np.float32), pose_condition(ee_all, rot)
    return q_all.astype(np.float32), ee_all.astype(np.float32)

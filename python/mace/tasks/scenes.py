"""The obstacle scenes of the paper's inverse-kinematics experiments (wall, window, box).

World frame: the robot's base (``panda_link0``) stands at ``(−0.6, 0, 0)``; the floor is
``z = 0``. Box sizes are full edge lengths. Each function returns a fresh :class:`Scene`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mace import _validate
from mace.collision import Box
from mace.errors import InputError
from mace.robots import BASE_POSITION, Panda

__all__ = [
    "BASE_POSITION",
    "NAMES",
    "WALL_FEASIBLE_TARGET",
    "WALL_REFERENCE_TARGET",
    "Scene",
    "box",
    "get",
    "wall",
    "window",
]

#: The scenes by name: the CLI's ``--scene``, the functions below and ``Scene.name`` agree.
NAMES = ("wall", "window", "box")


@dataclass(frozen=True)
class Scene:
    """Obstacles, an end-effector target and the robot placed for them."""

    name: str
    obstacles: list[Box]
    target: np.ndarray  # (3,) float64
    robot: Panda = field(repr=False)


def _scene(name: str, obstacles: list[Box], target: tuple[float, float, float]) -> Scene:
    t = np.array(target, dtype=np.float64)
    t.setflags(write=False)
    return Scene(name=name, obstacles=obstacles, target=t, robot=Panda(base_position=BASE_POSITION))


#: The wall scene's target as the seed specifies it, ``scenes.wall(target="reference")``: it
#: has no collision-free solution (see :func:`wall`).
WALL_REFERENCE_TARGET = (-0.17, 0.0, 0.56)
#: The wall scene's default target, ``scenes.wall()``: the point nearest to
#: :data:`WALL_REFERENCE_TARGET` where ≥ 1 % of the IK solutions are collision-free per
#: PyBullet (``scripts/wall_target_search.py``, see :func:`wall`); 8 cm below it.
WALL_FEASIBLE_TARGET = (-0.17, 0.0, 0.48)
_WALL_TARGETS = {"feasible": WALL_FEASIBLE_TARGET, "reference": WALL_REFERENCE_TARGET}


def wall(target: str | Sequence[float] | np.ndarray = "feasible") -> Scene:
    """A shelf-like wall: a thin horizontal plate (x −0.2…0, z 0.495…0.505, y ±0.4) with a
    block standing on its near edge (x −0.305…−0.195, z 0.5…1.1, y ±0.4), between the
    robot's base and the plate; the obstacles are the same for every ``target``.

    Args:
        target: ``"feasible"`` (default) — :data:`WALL_FEASIBLE_TARGET` (−0.17, 0, 0.48),
            1.5 cm under the plate's underside; ``"reference"`` — the seed's target
            :data:`WALL_REFERENCE_TARGET` (−0.17, 0, 0.56), above the plate, 2.5 cm from the
            block's face; or any ``(3,)`` point (world frame, m).

    The reference target has no collision-free solution: of 4000 damped-least-squares solves
    from random starts (``scripts/reach_feasibility.py``), 3607 end within 1 mm of it and all
    3607 touch the block or the plate per PyBullet (per mace's hulls and capsules too), and
    449 full-pose solutions into its pocket (``scripts/wall_pose_feasibility.py``) all hit
    them. The feasible target is the nearest to it, on a 5 mm grid in the plane y = 0 searched
    outward by distance (``scripts/wall_target_search.py``), where at least 1 % of ≥ 1000 DLS
    solutions within 1 mm are collision-free per PyBullet (boxes, floor, self-collision):
    80 mm straight down, 17 of 1024 = 1.66 % free per PyBullet and the same 17 per mace's
    hull checker; none of the 796 nearer candidates, those above the plate included, reaches
    1 %. ``Scene.name`` is ``"wall"`` whatever the target.

    Raises:
        InputError: ``target`` is neither name nor 3 finite numbers.
    """
    if isinstance(target, str):
        if target not in _WALL_TARGETS:
            raise _validate.fail("target", _WALL_TARGET_WHAT, target)
        point = _WALL_TARGETS[target]
    else:
        try:
            xyz = _validate.vector("target", target)
        except InputError:
            raise _validate.fail("target", _WALL_TARGET_WHAT, target) from None
        point = (float(xyz[0]), float(xyz[1]), float(xyz[2]))
    return _scene(
        "wall",
        [
            Box((-0.1, 0.0, 0.5), (0.2, 0.8, 0.01)),
            Box((-0.25, 0.0, 0.8), (0.11, 0.8, 0.6)),
        ],
        point,
    )


_WALL_TARGET_WHAT = "'feasible', 'reference' or 3 finite numbers (x, y, z)"


def window() -> Scene:
    """A window frame of four bars in the plane x = −0.2; the target is just beyond it."""
    return _scene(
        "window",
        [
            Box((-0.2, 0.0, 0.4), (0.02, 0.5, 0.1)),
            Box((-0.2, 0.0, 0.8), (0.02, 0.5, 0.1)),
            Box((-0.2, 0.2, 0.6), (0.02, 0.1, 0.3)),
            Box((-0.2, -0.2, 0.6), (0.02, 0.1, 0.3)),
        ],
        (0.015, 0.0, 0.558),
    )


def box(
    length: float = 0.26, width: float = 0.2, thickness: float = 0.0025, yaw: float = -math.pi / 4
) -> Scene:
    """A thin-walled box open on its local −x side, standing on the floor, rotated by
    ``yaw`` about z around its centre ``(−0.1, −0.1, t + w/2)``; the target is its centre.

    Inner length ``l``, width ``w`` and height ``w``, walls ``t`` thick: plates of size
    ``(l, w, t)`` at local ``(0, 0, ±(w/2 + t/2))`` (bottom, top), ``(t, w, w)`` at
    ``(l/2, 0, 0)`` (the closed end) and ``(l, t, w)`` at ``(0, ±w/2, 0)`` (the sides).
    """
    ln, w, t = length, width, thickness
    center = np.array([-0.1, -0.1, t + w / 2])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    quat = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    plates = [
        ((0.0, 0.0, w / 2 + t / 2), (ln, w, t)),
        ((0.0, 0.0, -(w / 2 + t / 2)), (ln, w, t)),
        ((ln / 2, 0.0, 0.0), (t, w, w)),
        ((0.0, w / 2, 0.0), (ln, t, w)),
        ((0.0, -w / 2, 0.0), (ln, t, w)),
    ]
    boxes = [Box(center + rot @ np.array(p), size, quat) for p, size in plates]
    return _scene("box", boxes, (float(center[0]), float(center[1]), float(center[2])))


def get(name: str) -> Scene:
    """The scene ``name``, one of :data:`NAMES` (a fresh :class:`Scene`)."""
    _validate.choice("scene", name, NAMES)
    return {"wall": wall, "window": window, "box": box}[name]()

"""The obstacle scenes of the paper's inverse-kinematics experiments (wall, window, box).

World frame: the robot's base (``panda_link0``) stands at ``(−0.6, 0, 0)``; the floor is
``z = 0``. Box sizes are full edge lengths. Each function returns a fresh :class:`Scene`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mace import _validate
from mace.collision import Box
from mace.robots import BASE_POSITION, Panda

__all__ = ["BASE_POSITION", "NAMES", "Scene", "box", "get", "wall", "window"]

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


def wall() -> Scene:
    """A shelf-like wall: a thin horizontal plate with a block above it; the target sits
    just above the plate, under the block."""
    return _scene(
        "wall",
        [
            Box((-0.1, 0.0, 0.5), (0.2, 0.8, 0.01)),
            Box((-0.25, 0.0, 0.8), (0.11, 0.8, 0.6)),
        ],
        (-0.17, 0.0, 0.56),
    )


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

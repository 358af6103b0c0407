"""Reaching a target with a robot arm around obstacles: the inverse-kinematics task."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from mace import _validate
from mace._arrays import _plain_tensor
from mace.collision import ArmCheck, ArmChecker, Box
from mace.robots import BASE_POSITION, Panda, UrdfRobot

if TYPE_CHECKING:
    from mace.tasks.scenes import Scene

__all__ = ["ReachTask"]


class ReachTask:
    """Score joint configurations by collision and distance to a target.

    ``score(q) = 1[collision-free and within the joint limits] · exp(−‖ee(q) − target‖)``
    with distances in metres: 1 at the target, ``e^{-0.1} ≈ 0.905`` 10 cm away.

    Args:
        target: ``(3,)`` end-effector target (world frame, m).
        obstacles: :class:`~mace.scoring.Box` obstacles.
        robot: the arm; default ``Panda(base_position=mace.robots.BASE_POSITION)``, the scenes'.
        floor, self_collision, margin, geometry: as for :class:`~mace.scoring.ArmChecker`
            (``geometry="hull"``, the default, collides the links' convex hulls).
    """

    def __init__(
        self,
        target: Sequence[float] | np.ndarray,
        obstacles: Iterable[Box] = (),
        robot: UrdfRobot | None = None,
        floor: bool = True,
        self_collision: bool = True,
        margin: float = 0.0,
        geometry: str = "hull",
    ) -> None:
        self.target = _validate.vector("target", target)
        self.robot = robot if robot is not None else Panda(base_position=BASE_POSITION)
        self.checker = ArmChecker(
            self.robot,
            obstacles,
            floor=floor,
            self_collision=self_collision,
            margin=margin,
            geometry=geometry,
        )

    @classmethod
    def from_scene(cls, scene: Scene, **kwargs: Any) -> ReachTask:
        """The task of a :class:`~mace.tasks.scenes.Scene` (its target, obstacles, robot)."""
        return cls(scene.target, scene.obstacles, scene.robot, **kwargs)

    @property
    def obstacles(self) -> tuple[Box, ...]:
        return self.checker.obstacles

    def check(self, x: Any) -> ArmCheck:
        """The checker's detailed result for configurations ``x`` ``(n, dof)`` (numpy)."""
        if isinstance(x, torch.Tensor):
            q: Any = _plain_tensor(x, "x")
            if q.dtype not in (torch.float32, torch.float64):  # bfloat16 has no numpy dtype
                q = q.to(torch.float64)
            q = q.numpy()
        else:
            q = x
        if np.ndim(q) != 2:
            dof = self.robot.dof
            raise _validate.fail_shape("x", f"configurations of shape (n, {dof})", np.shape(q))
        return self.checker.check_detailed(q)

    def score(self, x: Any) -> torch.Tensor:
        """``(n,)`` scores in [0, 1] of configurations ``x`` ``(n, dof)`` (tensor or array).

        Returns a torch tensor on ``x``'s device (the CPU for arrays), in ``x``'s float
        dtype (float32 for anything that is not float32/float64).
        """
        if isinstance(x, torch.Tensor):
            device = x.device
            dtype = x.dtype if x.dtype in (torch.float32, torch.float64) else torch.float32
        else:
            device, dtype = torch.device("cpu"), torch.float32
        r = self.check(x)
        dist = np.linalg.norm(np.asarray(r.ee, dtype=np.float64) - self.target, axis=1)
        s = np.where(np.asarray(r.collides), 0.0, np.exp(-dist))
        return torch.from_numpy(s).to(device=device, dtype=dtype)

    def diversity(self, x: Any) -> float:
        """The mean pairwise joint-space distance (rad) between the configurations ``x``
        ``(n, dof)``: the optional per-task diversity figure of :class:`mace.Task`."""
        q = torch.as_tensor(np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x))
        q = q.double().reshape(len(q), -1)
        if len(q) < 2:
            return 0.0
        d = torch.cdist(q, q)
        return float(d.sum() / (len(q) * (len(q) - 1)))

    def __repr__(self) -> str:
        return f"ReachTask(target={self.target.tolist()}, {len(self.obstacles)} boxes)"

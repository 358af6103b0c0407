"""Tasks: a simulator plus a score in [0, 1] (see :class:`mace.Task`).

:class:`ReachTask` — inverse kinematics around obstacles (the paper's §4.2); the scenes of
its experiments are in :mod:`mace.tasks.scenes`.
"""

from mace.tasks import scenes
from mace.tasks.reach import ReachTask
from mace.tasks.scenes import Scene

__all__ = ["ReachTask", "Scene", "scenes"]

"""Tasks: a simulator plus a score in [0, 1] against an observation (``task.score(x)``)."""

from __future__ import annotations

from mace.tasks.grasp import GraspTask

__all__ = ["GraspTask"]

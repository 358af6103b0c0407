"""Tasks: a simulator plus a score in [0, 1] against an observation (``task.score(x)``)."""

from __future__ import annotations

from mace.tasks.completion import CompletionTask

__all__ = ["CompletionTask"]

"""Kept for one release: the engine lives in :mod:`mace.inference` now."""

from __future__ import annotations

from mace.inference.arguments import resolve_arguments
from mace.inference.history import History
from mace.inference.protocols import MAX_SAMPLES, MAX_STEPS, Model, Task
from mace.inference.result import TuneResult
from mace.inference.runtime import warm_up
from mace.inference.saves import FORMAT_VERSION
from mace.inference.tune import tune

# fmt: off
__all__ = ["FORMAT_VERSION", "MAX_SAMPLES", "MAX_STEPS", "History", "Model", "Task", "TuneResult",
           "resolve_arguments", "tune", "warm_up"]
# fmt: on

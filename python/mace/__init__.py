"""mace: fine-tune a generative prior into an approximate posterior with the cross-entropy method.

See the README for a tour; the main entry points are :func:`mace.tune` and the modules
:mod:`mace.scoring`, :mod:`mace.models`, :mod:`mace.tasks` and :mod:`mace.priors`.
"""

from __future__ import annotations

from mace import data, models, priors, robots, scoring, tasks
from mace._core import __version__
from mace.errors import InputError, SimulationError
from mace.tuning import Model, Task, TuneResult, tune

__all__ = [
    "InputError",
    "Model",
    "SimulationError",
    "Task",
    "TuneResult",
    "__version__",
    "data",
    "models",
    "priors",
    "robots",
    "scoring",
    "tasks",
    "tune",
]

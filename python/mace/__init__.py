"""mace: fine-tune a generative prior into an approximate posterior with the cross-entropy method.

See the README for a tour. The library layer: :func:`mace.tune` (with a :class:`Schedule`),
:mod:`mace.scoring`, :mod:`mace.models`, :mod:`mace.tasks`, :mod:`mace.data`,
:mod:`mace.robots`, :mod:`mace.priors`, :mod:`mace.baselines`. On top of it,
:mod:`mace.domains` holds the paper's three experiments (completion, grasp, reach).
"""

from __future__ import annotations

from mace import baselines, data, domains, models, priors, robots, scoring, tasks
from mace._core import __version__
from mace.errors import InputError, ObservationError, SimulationError
from mace.schedule import Schedule
from mace.tuning import Model, Task, TuneResult, tune

__all__ = [
    "InputError",
    "Model",
    "Schedule",
    "ObservationError",
    "SimulationError",
    "Task",
    "TuneResult",
    "__version__",
    "baselines",
    "data",
    "domains",
    "models",
    "priors",
    "robots",
    "scoring",
    "tasks",
    "tune",
]

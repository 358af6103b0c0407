"""mace: fine-tune a generative prior into an approximate posterior with the cross-entropy method.

See the README for a tour. The library layer: :func:`mace.tune` (with a :class:`Schedule`),
:func:`mace.tune_many` (many observations, serial or on Ray: :mod:`mace.executors`),
:mod:`mace.scoring`, :mod:`mace.models`, :mod:`mace.tasks`, :mod:`mace.data`,
:mod:`mace.robots`, :mod:`mace.priors`, :mod:`mace.baselines`. On top of it,
:mod:`mace.domains` holds the paper's three experiments (completion, grasp, reach).
"""

from __future__ import annotations

from mace import (
    baselines,
    campaign,
    data,
    domains,
    executors,
    inference,
    models,
    priors,
    robots,
    scoring,
    tasks,
    tuning,
)
from mace._core import __version__
from mace.campaign import Campaign, tune_many
from mace.errors import (
    FormatError,
    InputError,
    ObservationError,
    SimulationError,
    TuningError,
)
from mace.inference.protocols import Model, Task
from mace.inference.result import TuneResult
from mace.inference.saves import register_sample_type
from mace.inference.tune import tune
from mace.schedule import Schedule
from mace.scoring import num_threads, set_num_threads

__all__ = [
    "FormatError",
    "InputError",
    "Model",
    "Campaign",
    "Schedule",
    "ObservationError",
    "SimulationError",
    "Task",
    "TuneResult",
    "TuningError",
    "__version__",
    "baselines",
    "campaign",
    "data",
    "domains",
    "executors",
    "inference",
    "models",
    "num_threads",
    "priors",
    "register_sample_type",
    "robots",
    "scoring",
    "set_num_threads",
    "tasks",
    "tune",
    "tune_many",
    "tuning",
]

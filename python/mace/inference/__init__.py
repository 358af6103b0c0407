"""The inference engine: :func:`tune` and what it returns, one module per concern.

Layers, each importing only the ones below it (``scripts/import_graph.py`` checks that no
module imports back up):

* :mod:`~mace.inference.protocols` (:class:`Model`, :class:`Task`, limits),
  :mod:`~mace.inference.runtime` (seeding, threads, the Ctrl-C guard, Adam),
  :mod:`~mace.inference.checks` (the model's and the task's answers),
  :mod:`~mace.inference.history`, :mod:`~mace.inference.best` (the best samples),
  :mod:`~mace.inference.diagnostics`;
* :mod:`~mace.inference.saves` (the save format), :mod:`~mace.inference.result`
  (:class:`TuneResult`);
* the methods: :mod:`~mace.inference.cem` (MACE, IS, best-of-N),
  :mod:`~mace.inference.subset` (subset simulation), and their registry
  :mod:`~mace.inference.methods` (each method's settings and defaults);
* :mod:`~mace.inference.arguments`, :mod:`~mace.inference.restarts`, and
  :mod:`~mace.inference.tune` on top.
"""

from __future__ import annotations

from mace.inference.history import History
from mace.inference.protocols import Model, Task
from mace.inference.result import SubsetOutcome, TuneResult
from mace.inference.runtime import warm_up
from mace.inference.saves import FORMAT_VERSION
from mace.inference.tune import tune

__all__ = [
    "FORMAT_VERSION",
    "History",
    "Model",
    "SubsetOutcome",
    "Task",
    "TuneResult",
    "tune",
    "warm_up",
]

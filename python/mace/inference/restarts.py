"""Independent runs of one tuning, and the one kept: ``mace.tune(..., restarts=R)`` and the
units that :func:`mace.tune_many` hands to an executor.

The unit itself (:func:`mace.inference.tune.tune_unit`) calls :func:`mace.tune`, which
sits above this module: :func:`run_restarts` is given it, so nothing here imports back up.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

from torch import Tensor

from mace.executors import WorkerLost, get_executor
from mace.inference.model_state import model_delta, restore_model
from mace.inference.runtime import derived_seed

__all__ = [
    "Delta",
    "Failed",
    "arrived",
    "combine_restarts",
    "restart_seeds",
    "run_restarts",
    "slimmed",
]


@dataclasses.dataclass(frozen=True)
class Failed:
    """A unit whose task raised its own bad input or scores (``tune_many`` goes on)."""

    error: BaseException


@dataclasses.dataclass(frozen=True)
class Delta:
    """A tuned model on its way back from a worker: the ``state_dict`` entries that differ
    from the prior's (the prior's frozen parts are not sent back)."""

    kind: str
    tensors: dict[str, Tensor]


def slimmed(result: Any, prior: Any) -> Any:
    """``result`` with its tuned model replaced by a :class:`Delta` against ``prior`` (when
    the model has a ``state_dict`` that can be split)."""
    kind, tensors, partial = model_delta(result.model, prior)
    if partial:
        result.model = Delta(kind, tensors)
    return result


def arrived(result: Any, prior: Any) -> Any:
    """A result from a unit with its tuned model rebuilt on a copy of ``prior``."""
    if isinstance(result.model, Delta):
        model = copy.deepcopy(prior)
        restore_model(model, result.model.kind, result.model.tensors, partial=True)
        result.model = model
    return result


def restart_seeds(seed: int, restarts: int) -> list[int]:
    """The seeds of ``restarts`` independent runs: ``seed`` first, then derived ones."""
    return [seed] + [derived_seed(seed, 1000 + r) for r in range(1, restarts)]


def combine_restarts(runs: Sequence[Any], seeds: Sequence[int]) -> Any:
    """The run whose last draw has the highest working level (ties: the earliest), with
    ``restarts`` listing every run."""
    levels = [r.history.last("level") for r in runs]
    pick = max(
        range(len(runs)), key=lambda i: (-math.inf if math.isnan(levels[i]) else levels[i], -i)
    )
    chosen = runs[pick]
    chosen.config["restarts"] = len(runs)
    chosen.restarts = [
        {"seed": sd, "level": lv, "time_s": r.timings["total"], "kept": i == pick}
        for i, (sd, lv, r) in enumerate(zip(seeds, levels, runs, strict=True))
    ]
    chosen.timings = dict(chosen.timings, restarts_total=sum(r.timings["total"] for r in runs))
    return chosen


def run_restarts(
    model: Any,
    task: Any,
    seed: int,
    restarts: int,
    kwargs: dict[str, Any],
    executor: Any,
    unit: Callable[[Any, tuple[Any, int, dict[str, Any], bool, bool]], Any],
) -> Any:
    """``mace.tune(..., restarts=R, executor=...)``: the R runs of ``unit`` (one tuning) on
    the executor."""
    seeds = restart_seeds(seed, restarts)
    ex = get_executor(executor)
    items = [(task, sd, kwargs, False, ex.name != "serial") for sd in seeds]
    runs: list[Any] = [None] * restarts
    for i, run in ex.map(unit, items, shared=model):
        if isinstance(run, WorkerLost):
            raise run
        runs[i] = arrived(run, model)
    return combine_restarts(runs, seeds)

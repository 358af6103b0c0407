"""The methods of :func:`mace.tune`, one :class:`MethodSpec` each in :data:`METHODS`: its
name, the settings it uses, the documented defaults of the settings it can do without, and
the runner that carries it out.

======== ======================================== ==========================================
method   its own settings (required)              defaults of the others
======== ======================================== ==========================================
mace     steps, samples, resample_every, quantile, batch = samples // 2
         lr
is       as mace                                  as mace
best     steps (draws), samples, quantile          resample_every 1, lr 1e-3 (both unused),
         (the threshold column)                    batch = samples // 2 (unused)
subset   level                                    samples 1000, p0 0.1, moves 5,
                                                  simulations (see below); the fit that
                                                  follows: steps 500, quantile 0.5,
                                                  batch = samples // 2, lr 1e-3
                                                  (resample_every 1, unused); the check
                                                  of the fit: acceptance 0.95,
                                                  check_samples = samples
======== ======================================== ==========================================

Subset simulation's budget, ``simulations``, defaults to the MACE schedule's,
``samples · ⌈steps / resample_every⌉``, when ``steps`` and ``resample_every`` are given (or
come from a schedule), so that the two methods compare at the same cost; otherwise to
:data:`SUBSET_SIMULATIONS` · ``samples``.

A new method is one more entry: a runner class with ``run()``, ``history()``,
``timings()``, ``best`` (a :class:`~mace.inference.best.BestBuffer`), ``interrupted``,
``stopped_early`` and ``guard`` (and ``outcome()`` for a method that has one).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import torch
from torch import Tensor

from mace import _validate
from mace.inference.best import BestBuffer
from mace.inference.cem import CemLoop
from mace.inference.diagnostics import Diagnostics
from mace.inference.history import History
from mace.inference.protocols import MAX_SAMPLES
from mace.inference.subset import Subset

__all__ = ["METHODS", "SUBSET_SIMULATIONS", "MethodSpec", "Runner", "Setup"]

#: ``method="subset"`` without a MACE schedule: the default budget is this many simulations
#: per population member.
SUBSET_SIMULATIONS = 100


class Runner(Protocol):
    """What a method's runner offers :func:`mace.tune` (see the module doc)."""

    guard: dict[str, bool]
    best: BestBuffer
    interrupted: bool
    stopped_early: bool

    def run(self) -> None: ...

    def history(self) -> History: ...

    def timings(self) -> dict[str, float]: ...


@dataclasses.dataclass(frozen=True)
class Setup:
    """What every runner starts from: the tuned copy, the task, the frozen copy of the model
    as given (None for ``"best"``), the tunable parameters and their device, the run's
    diagnostics."""

    tuned: Any
    task: Any
    frozen: Any
    params: list[Tensor]
    device: torch.device
    diagnostics: Diagnostics


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One method of :func:`mace.tune`.

    Attributes:
        name: the ``method=`` string.
        build: ``build(setup, arguments)``, the runner of one run (``arguments``: those of
            :func:`~mace.inference.arguments.resolve_arguments`).
        defaults: the settings the method can do without, with their defaults (a setting
            not here and not given is refused).
        tunes: whether it updates the model (its tunable parameters must require grad).
        keeps_prior: whether it keeps a frozen copy of the model as given (the diagnostics'
            ESS and KL, the IS weights).
        config: the method's own settings recorded in ``TuneResult.config`` beyond the
            common ones.
        complete: ``complete(arguments, given)``: checks and fills in the method's own
            settings (``given``: the values before the defaults were filled in).
    """

    name: str
    build: Callable[[Setup, dict[str, Any]], Any]
    defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    tunes: bool = True
    keeps_prior: bool = True
    config: tuple[str, ...] = ()
    complete: Callable[[dict[str, Any], dict[str, Any]], None] | None = None


def elites(quantile: float, batch: int) -> int:
    """⌊quantile · batch⌋, at least 1."""
    return max(1, math.floor(quantile * batch + 1e-9))


def _cem(method: str) -> Callable[[Setup, dict[str, Any]], CemLoop]:
    def build(s: Setup, a: dict[str, Any]) -> CemLoop:
        return CemLoop(
            s.tuned, s.task, s.frozen if method == "is" else None, s.params, s.device,
            steps=a["steps"], samples=a["samples"], period=a["resample_every"],
            batch=a["batch"], quantile=a["quantile"], lr=a["lr"], method=method,
            seed=a["seed"], progress=bool(a["progress"]), callback=a["callback"],
            nan_policy=a["nan_policy"], update_threads=a["update_threads"],
            diagnostics=s.diagnostics,
        )  # fmt: skip

    return build


def _subset(s: Setup, a: dict[str, Any]) -> Subset:
    return Subset(
        s.tuned, s.task, s.params, s.device, s.diagnostics,
        samples=a["samples"], level=a["level"], p0=a["p0"], moves=a["moves"],
        simulations=a["simulations"], steps=a["steps"],
        fit_batch=elites(a["quantile"], a["batch"]), lr=a["lr"], seed=a["seed"],
        progress=bool(a["progress"]), callback=a["callback"], nan_policy=a["nan_policy"],
        update_threads=a["update_threads"], acceptance=a["acceptance"],
        check_samples=a["check_samples"],
    )  # fmt: skip


def _complete_subset(a: dict[str, Any], given: dict[str, Any]) -> None:
    if a["level"] is None:
        raise _validate.fail("level", "a level in [0, 1] for method='subset'", a["level"])
    a["p0"] = _validate.real_in("p0", a["p0"], 0.0, 1.0, lo_open=True, hi_open=True)
    a["moves"] = _validate.positive_int("moves", a["moves"])
    a["acceptance"] = _validate.real_in("acceptance", a["acceptance"], 0.0, 1.0)
    check = a["samples"] if a["check_samples"] is None else a["check_samples"]
    a["check_samples"] = _validate.bounded_int(
        "check_samples", check, 0, MAX_SAMPLES, f"an integer in [0, {MAX_SAMPLES}]"
    )
    samples, simulations = a["samples"], a["simulations"]
    if simulations is None:
        if given["steps"] is not None and given["resample_every"] is not None:
            simulations = samples * -(-a["steps"] // a["resample_every"])
        else:
            simulations = SUBSET_SIMULATIONS * samples
    simulations = _validate.positive_int("simulations", simulations)
    if simulations < samples:
        raise _validate.fail("simulations", f"at least samples ({samples})", simulations)
    a["simulations"] = simulations


#: The methods, by name, in the order of :data:`mace.inference.protocols.Method`.
METHODS: dict[str, MethodSpec] = {
    "mace": MethodSpec("mace", _cem("mace")),
    "is": MethodSpec("is", _cem("is")),
    "best": MethodSpec(
        "best", _cem("best"), {"resample_every": 1, "lr": 1e-3}, tunes=False, keeps_prior=False
    ),
    "subset": MethodSpec(
        "subset",
        _subset,
        {"samples": 1000, "steps": 500, "resample_every": 1, "quantile": 0.5, "lr": 1e-3},
        config=("p0", "moves", "simulations", "acceptance", "check_samples"),
        complete=_complete_subset,
    ),
}

"""The arguments of :func:`mace.tune`: :data:`DEFAULTS` (its keyword parameters and their
defaults) and :func:`resolve_arguments`, which checks them, fills in the schedule's values
and the method's own defaults (:mod:`mace.inference.methods`), and names the argument a
bad value came in."""

from __future__ import annotations

from typing import Any

from mace import _validate
from mace.inference.methods import METHODS
from mace.inference.protocols import MAX_SAMPLES, MAX_STEPS
from mace.schedule import Schedule

__all__ = ["DEFAULTS", "INT_ARGUMENTS", "NAN_POLICIES", "resolve_arguments"]

#: :func:`mace.tune`'s keyword parameters but ``executor``, with their defaults (its
#: signature says the same; a test checks it).
DEFAULTS: dict[str, Any] = {
    "schedule": None,
    "steps": None,
    "samples": None,
    "resample_every": None,
    "batch": None,
    "quantile": None,
    "lr": None,
    "method": "mace",
    "level": None,
    "seed": 0,
    "progress": True,
    "callback": None,
    "nan_policy": "raise",
    "update_threads": 1,
    "p0": 0.1,
    "moves": 5,
    "simulations": None,
    "acceptance": 0.95,
    "check_samples": None,
    "restarts": 1,
}
#: The integer run lengths, in the order :func:`resolve_arguments` checks them.
INT_ARGUMENTS = ("steps", "samples", "resample_every", "batch")
NAN_POLICIES: tuple[str, ...] = ("raise", "zero")
#: The settings a schedule supplies (and that a method without a default for them needs).
_SCHEDULED = ("steps", "samples", "resample_every", "quantile", "lr")


def resolve_arguments(**given: Any) -> dict[str, Any]:
    """:func:`mace.tune`'s keyword arguments checked and completed (the schedule's values
    filled in, then the method's own defaults), as a dict of the same names without
    ``schedule``.

    Raises:
        InputError: a bad argument (the message names it).
        TypeError: a name that is not one of :func:`mace.tune`'s keyword arguments.
    """
    for name in given:
        if name not in DEFAULTS:
            raise TypeError(f"resolve_arguments() got an unexpected keyword argument {name!r}")
    a = {**DEFAULTS, **given}
    schedule = a.pop("schedule")
    batch, level = a["batch"], a["level"]
    if schedule is not None:
        if not isinstance(schedule, Schedule):
            raise _validate.fail("schedule", "a mace.Schedule or None", schedule)
        if batch is None and a["samples"] is None:
            a["batch"] = schedule.batch
        for name in _SCHEDULED:
            if a[name] is None:
                a[name] = getattr(schedule, name)
        if level is None:
            a["level"] = schedule.level
    a["method"] = method = _validate.choice("method", a["method"], tuple(METHODS))
    spec = METHODS[method]
    before = dict(a)  # the values given (or scheduled), before the method's defaults
    for name in _SCHEDULED:
        if a[name] is None:
            if name not in spec.defaults:
                raise _validate.fail(name, "a value (or a schedule=)", a[name])
            a[name] = spec.defaults[name]
    a["steps"] = _validate.bounded_int(
        "steps", a["steps"], 1, MAX_STEPS, f"an integer ≤ {MAX_STEPS}"
    )
    a["samples"] = samples = _validate.bounded_int(
        "samples", a["samples"], 1, MAX_SAMPLES, f"an integer ≤ {MAX_SAMPLES}"
    )
    a["resample_every"] = _validate.positive_int("resample_every", a["resample_every"])
    batch = max(1, samples // 2) if a["batch"] is None else a["batch"]
    a["batch"] = batch = _validate.positive_int("batch", batch)
    if batch > samples:
        raise _validate.fail("batch", f"an integer ≤ samples ({samples})", batch)
    a["quantile"] = _validate.real_in("quantile", a["quantile"], 0.0, 1.0, lo_open=True)
    a["lr"] = _validate.positive_real("lr", a["lr"])
    a["seed"] = _validate.seed("seed", a["seed"])
    if a["callback"] is not None and not callable(a["callback"]):
        raise _validate.fail("callback", "a callable or None", a["callback"])
    if a["update_threads"] is not None:
        a["update_threads"] = _validate.bounded_int(
            "update_threads", a["update_threads"], 1, 1024, "an integer ≤ 1024"
        )
    a["nan_policy"] = _validate.choice("nan_policy", a["nan_policy"], NAN_POLICIES)
    if a["level"] is not None:
        a["level"] = _validate.real_in("level", a["level"], 0.0, 1.0)
    a["restarts"] = _validate.bounded_int(
        "restarts", a["restarts"], 1, MAX_STEPS, f"an integer ≤ {MAX_STEPS}"
    )
    a["progress"] = bool(a["progress"])
    if spec.complete is not None:
        spec.complete(a, before)
    return a

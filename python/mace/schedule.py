"""A tuning schedule: the hyper-parameters of one :func:`mace.tune` run as a frozen value.

Each domain (:mod:`mace.domains`) carries the seed's schedule for its experiment::

    import mace
    d = mace.domains.get("completion")
    d.schedule                     # Schedule(steps=4000, samples=256, resample_every=128, ...)
    mace.tune(model, task, schedule=d.schedule)            # or **d.schedule.kwargs()
    mace.tune(model, task, schedule=d.schedule, steps=500)  # keyword arguments override it
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from mace import _validate as v

__all__ = ["Schedule"]


@dataclass(frozen=True)
class Schedule:
    """The hyper-parameters of a :func:`mace.tune` run (SPEC §1).

    Attributes:
        steps: gradient steps T.
        samples: samples per draw N.
        resample_every: gradient steps per draw K.
        quantile: elite fraction q in (0, 1].
        lr: Adam learning rate.
        batch: minibatch size B (None: N // 2, the paper's B = N/2).
        level: the level γ of the event S(x) ≥ γ that ``method="subset"`` conditions on
            (the other methods only report the fraction of each draw above it); None: none.
    """

    steps: int
    samples: int
    resample_every: int
    quantile: float
    lr: float
    batch: int | None = None
    level: float | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`mace.InputError` (naming the field) on a value that cannot work."""
        v.positive_int("steps", self.steps)
        v.positive_int("samples", self.samples)
        v.positive_int("resample_every", self.resample_every)
        v.real_in("quantile", self.quantile, 0.0, 1.0, lo_open=True)
        v.positive_real("lr", self.lr)
        if self.batch is not None:
            v.int_at_least("batch", self.batch, 1)
            if self.batch > self.samples:
                raise v.fail("batch", f"an integer ≤ samples ({self.samples})", self.batch)
        if self.level is not None:
            v.real_in("level", self.level, 0.0, 1.0)

    @property
    def minibatch(self) -> int:
        """The minibatch size B actually used (``batch`` or N // 2)."""
        return self.batch if self.batch is not None else max(1, self.samples // 2)

    @property
    def elites(self) -> int:
        """Elites per gradient step: ⌊q·B⌋, at least 1."""
        return max(1, int(self.quantile * self.minibatch))

    @property
    def simulations(self) -> int:
        """Simulator calls of the whole run: N per draw, one draw every K steps."""
        return self.samples * -(-self.steps // self.resample_every)

    def kwargs(self) -> dict[str, Any]:
        """The :func:`mace.tune` keyword arguments of this schedule (``level`` only when
        set)."""
        out: dict[str, Any] = {
            "steps": self.steps,
            "samples": self.samples,
            "resample_every": self.resample_every,
            "batch": self.minibatch,
            "quantile": self.quantile,
            "lr": self.lr,
        }
        if self.level is not None:
            out["level"] = self.level
        return out

    def replace(self, **changes: Any) -> Schedule:
        """A copy with some fields changed (``None`` values are ignored, so CLI options
        that were not given leave the schedule alone)."""
        return dataclasses.replace(self, **{k: x for k, x in changes.items() if x is not None})

    def describe(self) -> str:
        """One line, the paper's notation: ``T=4000, N=256, K=128, B=128, Adam 0.001, q=1/32``."""
        q = 1 / self.quantile
        qs = f"1/{round(q)}" if abs(q - round(q)) < 1e-9 else f"{self.quantile:g}"
        text = (
            f"T={self.steps}, N={self.samples}, K={self.resample_every}, B={self.minibatch}, "
            f"Adam {self.lr:g}, q={qs}"
        )
        return text if self.level is None else f"{text}, level {self.level:.3g}"

"""The per-step record of a run, :class:`History` (one numpy array per column)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

from mace import _validate

__all__ = ["History"]


@dataclasses.dataclass(frozen=True, eq=False)
class History:
    """Per-step record of a run, one numpy array per column, all of length ``len(history)``.

    Attributes:
        step: step index (int64), 0-based.
        mean: mean score of the step's minibatch (for ``"best"``: of the step's draw).
        max: best score of the minibatch.
        threshold: elite threshold, the ⌊quantile·batch⌋-th best score of the minibatch
            (the lowest elite score; for ``"is"`` a diagnostic only, no cut is made).
        loss: the loss that was minimised (NaN for ``"best"``).
        elapsed: wall-clock seconds since the start of the run, at the end of the step.
        n_bad: NaN / inf / out-of-range scores set to 0 by ``nan_policy="zero"`` (int64),
            counted at the step that drew them (a resampling step).
        resampled: whether new samples were drawn at this step (bool).

    Diagnostics, recorded on every draw (NaN on the steps between draws, and where a figure
    does not apply):

    Attributes:
        level: the working level of the draw: MACE / IS / best-of-N: its elite threshold,
            the (1 − quantile) quantile of the draw's scores; subset simulation: γ_t.
        above: the fraction of the draw scoring ≥ the user's ``level`` (NaN without one).
        ess: the effective sample size, as a fraction of the draw, of the importance weights
            p(x; θ0) / p(x; θ) that carry the draw back to the prior (1: the model is still
            the prior; small: it has moved far from it). Subset simulation's draws follow
            the prior restricted to the current level, so its weights are constant (1).
        kl: KL(current ‖ prior), nats: analytic where the model offers ``kl_to`` (the
            latent Gaussian), otherwise a Monte Carlo mean of log p(x; θ) − log p(x; θ0) over
            the draw; subset simulation: −log P(S ≥ γ_t), the estimated probability of the
            current level under the prior.
        acceptance: the pCN acceptance rate of the draw (subset simulation only).
        beta: the pCN step β of the draw (subset simulation only).
        diversity: ``task.diversity(samples)`` of the draw's first samples, when the task
            has that optional method (e.g. the mean pairwise Chamfer distance of clouds).
    """

    step: np.ndarray
    mean: np.ndarray
    max: np.ndarray
    threshold: np.ndarray
    loss: np.ndarray
    elapsed: np.ndarray
    n_bad: np.ndarray
    resampled: np.ndarray
    level: np.ndarray | None = None
    above: np.ndarray | None = None
    ess: np.ndarray | None = None
    kl: np.ndarray | None = None
    acceptance: np.ndarray | None = None
    beta: np.ndarray | None = None
    diversity: np.ndarray | None = None

    COLUMNS: ClassVar[tuple[str, ...]] = (
        "step",
        "mean",
        "max",
        "threshold",
        "loss",
        "elapsed",
        "n_bad",
        "resampled",
        "level",
        "above",
        "ess",
        "kl",
        "acceptance",
        "beta",
        "diversity",
    )
    #: Columns that runs saved before they existed lack (read back as NaN).
    DIAGNOSTICS: ClassVar[tuple[str, ...]] = (
        "level",
        "above",
        "ess",
        "kl",
        "acceptance",
        "beta",
        "diversity",
    )
    _DTYPES: ClassVar[dict[str, Any]] = {
        "step": np.int64,
        "n_bad": np.int64,
        "resampled": np.bool_,
    }

    def __post_init__(self) -> None:
        for name in self.DIAGNOSTICS:
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full(np.shape(self.step), np.nan))
        for name in self.COLUMNS:
            arr = np.asarray(getattr(self, name), dtype=self._DTYPES.get(name, np.float64))
            object.__setattr__(self, name, arr)
            if arr.ndim != 1:
                raise _validate.fail_shape(name, "a 1-D array", arr.shape)
            if arr.shape != self.step.shape:
                raise _validate.fail_shape(name, f"shape {self.step.shape} like step", arr.shape)

    def __len__(self) -> int:
        return int(self.step.shape[0])

    @classmethod
    def empty(cls) -> History:
        """A history of no steps (a run interrupted before its first step)."""
        return cls(**{name: np.zeros(0) for name in cls.COLUMNS[:8]})

    def to_dict(self) -> dict[str, np.ndarray]:
        """The columns as a ``{name: array}`` dict (e.g. for ``pandas.DataFrame``)."""
        return {name: getattr(self, name) for name in self.COLUMNS}

    def last(self, name: str) -> float:
        """The last recorded (non-NaN) value of column ``name`` (NaN if none)."""
        col = getattr(self, _validate.choice("name", name, self.COLUMNS))
        ok = np.flatnonzero(~np.isnan(col.astype(np.float64)))
        return float(col[ok[-1]]) if ok.size else math.nan

    def __repr__(self) -> str:
        if len(self) == 0:
            return "History(0 steps)"
        return (
            f"History({len(self)} steps, mean {self.mean[0]:.3f} -> {self.mean[-1]:.3f}, "
            f"max {self.max.max():.3f})"
        )

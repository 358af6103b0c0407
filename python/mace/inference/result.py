"""What :func:`mace.tune` returns: :class:`TuneResult`, and :class:`SubsetOutcome`, how a
subset simulation ended."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from torch import Tensor

from mace import _validate
from mace.inference import saves
from mace.inference.best import BestBuffer
from mace.inference.history import History

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["SubsetOutcome", "TuneResult"]


@dataclasses.dataclass(frozen=True)
class SubsetOutcome:
    """How a ``method="subset"`` run ended (see the attributes of the same names on
    :class:`TuneResult`)."""

    population: tuple[Any, Tensor] | None
    levels: list[float]
    reached: bool
    message: str
    simulations: int
    probability: float
    model_check: dict[str, Any] | None = None


class TuneResult:
    """What :func:`tune` returns.

    Attributes:
        model: the tuned copy of the model (the model passed to :func:`tune` is untouched;
            for ``method="best"`` an unchanged copy).
        history: the per-step :class:`History`.
        interrupted: True when the run was stopped by Ctrl-C (``KeyboardInterrupt``); the
            result then holds everything up to the last completed step.
        stopped_early: True when ``callback`` returned False.
        method: ``"mace"``, ``"is"`` or ``"best"``.
        config: the arguments of the run (JSON-serialisable).
        timings: seconds spent in ``total``, ``sample`` (model.sample), ``score``
            (task.score), ``log_prob`` (model.log_prob, incl. the frozen prior for ``"is"``),
            ``optimizer`` (backward + Adam step) and ``overhead`` (the rest: the loop itself).
            On CUDA the split is approximate (kernels run asynchronously).
    """

    def __init__(
        self,
        *,
        model: Any,
        history: History,
        interrupted: bool,
        stopped_early: bool,
        method: str,
        config: dict[str, Any],
        timings: dict[str, float],
        best_buffer: BestBuffer,
        subset: SubsetOutcome | Mapping[str, Any] | None = None,
    ) -> None:
        self.model = model
        if isinstance(subset, SubsetOutcome):
            subset = {f.name: getattr(subset, f.name) for f in dataclasses.fields(subset)}
        sub = subset or {}
        #: ``method="subset"``: the final population ``(samples, scores)`` — samples from
        #: the prior conditioned on S ≥ the final level (None for the other methods).
        self.population: tuple[Any, Tensor] | None = sub.get("population")
        #: ``method="subset"``: the levels γ_t it climbed, in order.
        self.levels: list[float] = list(sub.get("levels", []))
        #: ``method="subset"``: whether the final level is the user's level.
        self.reached: bool | None = sub.get("reached")
        #: ``method="subset"``: how the run ended, e.g. "level not reached: final level …".
        self.message: str = str(sub.get("message", ""))
        #: ``method="subset"``: simulations spent; the estimate of P(S ≥ final level).
        self.simulations: int | None = sub.get("simulations")
        self.probability: float | None = sub.get("probability")
        #: ``method="subset"``: the check of the fitted model against the task
        #: (:meth:`mace.inference.subset.Subset.check`): ``fitted_acceptance`` (the
        #: fraction of a draw of the fit at or above ``level``), ``acceptance`` (the same
        #: for ``model``, after narrowing), ``spread`` (the factor its standard deviations
        #: were narrowed by; 1: none), ``target``, ``samples``, ``simulations`` (apart
        #: from :attr:`simulations`), ``rounds`` (``[spread, acceptance]`` per round) and
        #: ``narrowed`` (whether the model can narrow itself). None when it did not run.
        self.model_check: dict[str, Any] | None = sub.get("model_check")
        #: with ``restarts > 1``: every run's seed, final working level, time and whether it
        #: was kept.
        self.restarts: list[dict[str, Any]] = []
        self.history = history
        self.interrupted = interrupted
        self.stopped_early = stopped_early
        self.method = method
        self.config = config
        self.timings = timings
        self._best = best_buffer

    def __repr__(self) -> str:
        flags = " interrupted" if self.interrupted else ""
        flags += " stopped_early" if self.stopped_early else ""
        extra = ""
        if len(self.history):
            extra += f", mean score {self.history.mean[-1]:.3g}"
            kl = self.history.last("kl")
            if not math.isnan(kl):
                extra += f", KL to prior {kl:.3g}"
        if self.method == "subset":
            extra += ", level reached" if self.reached else ", level NOT reached"
        return (
            f"TuneResult(method={self.method!r}, steps={len(self.history)}, "
            f"time={self.timings.get('total', float('nan')):.2f}s{extra}{flags})"
        )

    def best(self, n: int = 1) -> tuple[Any, Tensor]:
        """The ``n`` best samples seen over the whole run and their scores, best first.

        Every drawn sample is a candidate (not only minibatches). At most ``config["samples"]``
        samples are kept (on the CPU), so ``n`` larger than that returns all kept samples.

        Returns:
            ``(samples, scores)``: samples as the model returned them (a Tensor
            ``(m, ...)`` or the model's batch object) and a float64 ``(m,)`` tensor,
            ``m = min(n, kept)``.
        """
        return self._best.top(_validate.positive_int("n", n))

    def summary(self) -> str:
        """The run in a few lines: method, steps, the last scores and the last value of every
        diagnostic (and, for subset simulation, its levels and how it ended)."""
        h = self.history
        lines = [repr(self)]
        if len(h):
            lines.append(
                f"  last draw: mean score {h.mean[-1]:.4g}, max {h.max[-1]:.4g}, "
                f"threshold {h.threshold[-1]:.4g}"
            )
        diag = ", ".join(
            f"{name} {h.last(name):.4g}"
            for name in History.DIAGNOSTICS
            if not math.isnan(h.last(name))
        )
        if diag:
            lines.append(f"  diagnostics (last draw): {diag}")
        if self.method == "subset":
            levels = ", ".join(f"{g:.3g}" for g in self.levels)
            lines.append(f"  levels: {levels}; P(S ≥ final level) ≈ {self.probability:.3g}")
            n = 0 if self.population is None else len(self.population[1])
            lines.append(f"  population: {n} samples, {self.simulations} simulations")
            lines.append(f"  {self.message}")
            c = self.model_check
            if c:
                lines.append(
                    f"  model: {c['acceptance']:.0%} of {c['samples']} samples at the level "
                    f"(the fit: {c['fitted_acceptance']:.0%}; spread × {c['spread']:.3g}, "
                    f"{c['simulations']} check simulations)"
                )
        return "\n".join(lines)

    #: The panels of :meth:`plot`, in order.
    PANELS: ClassVar[tuple[str, ...]] = (
        "scores",
        "loss",
        "level",
        "ess",
        "kl",
        "diversity",
        "pcn",
    )

    def plot(self, axes: Any = None) -> tuple[Figure, Any]:
        """The run's curves against the step, one panel each (:data:`PANELS`): scores (mean,
        max, elite threshold), loss, the working level and the fraction above the user's
        level, the ESS fraction, the KL to the prior, the task's diversity, and the pCN
        acceptance rate and β (subset simulation). Diagnostics are drawn at the draws.

        Args:
            axes: None (a new figure with every panel), a single matplotlib ``Axes``
                (scores only) or a sequence of up to 7 ``Axes`` (the first panels).

        Returns:
            ``(fig, axes)``: the figure and the axes that were drawn on.
        """
        from mace.plots import plot_run

        return plot_run(self, axes)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the run to the directory ``path`` (created if needed).

        The layout (format_version 1) is documented in :mod:`mace.inference.saves`:
        ``result.json`` (arguments, flags, timings, subset outcome, restarts, and the SHA-256
        of the other files), ``history.npz`` and ``state.pt`` (readable with
        ``torch.load(weights_only=True)``). The best samples are saved when they are tensors,
        mace's own sample types (:class:`~mace.models.LatentSamples`) or dataclasses of
        tensors registered with :func:`mace.register_sample_type` (in the loading process
        too); other samples are saved as their scores only. The model's tensors
        are its ``state_dict()`` when it has ``state_dict`` and ``load_state_dict``,
        otherwise its ``tunable_parameters()`` by position. No code is pickled:
        :meth:`load` needs a freshly built model of the same kind.

        The directory is written under a temporary name and renamed into place: an
        interrupted save leaves the previous one intact. An existing ``path`` is replaced
        only when it is empty or holds a previous save.

        Returns:
            the directory as a :class:`~pathlib.Path`.

        Raises:
            InputError: ``path`` is a file, or a non-empty directory that holds no save.
        """
        return saves.save_result(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str], model: Any) -> TuneResult:
        """Read a run written by :meth:`save`, restoring its tensors into ``model``.

        Every file is read and checked (checksums, keys, shapes) before ``model`` is
        touched.

        Args:
            path: the directory given to :meth:`save`.
            model: a freshly built model of the same kind (same architecture); its
                parameters are overwritten in place and it becomes ``result.model``.

        Raises:
            FormatError: no save there, an unknown format version, or a file that is
                missing, damaged or from another save (the message names the file).
            InputError: a model whose parameters do not match the saved ones.
        """
        return saves.load_result(cls, path, model)

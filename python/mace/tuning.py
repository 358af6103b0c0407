"""The tuning engine: fine-tune a generative prior with the cross-entropy method.

:func:`tune` runs the loop of SPEC §1 (MACE, CoRL 2023) and its two baselines,
importance sampling (``method="is"``) and best-of-N (``method="best"``), on any model and
task that satisfy the :class:`Model` and :class:`Task` protocols. It returns a
:class:`TuneResult` holding the tuned copy of the model, the per-step :class:`History`, the
best samples seen, and helpers to plot, save and load the run.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import inspect
import math
import os
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor

from mace import _saves, _validate
from mace._diagnostics import Diagnostics
from mace._saves import FORMAT_VERSION
from mace.errors import InputError, SimulationError, TuningError
from mace.schedule import Schedule

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FORMAT_VERSION", "History", "Model", "Task", "TuneResult", "tune", "warm_up"]


Method = Literal["mace", "is", "best", "subset"]
NanPolicy = Literal["raise", "zero"]
#: ``callback(step, record)``; returning ``False`` (exactly) stops the run after that step.
Callback = Callable[[int, dict[str, Any]], "bool | None"]

_METHODS: tuple[str, ...] = ("mace", "is", "best", "subset")
_NAN_POLICIES: tuple[str, ...] = ("raise", "zero")
_BAR_INTERVAL = 0.1  # seconds between progress-bar refreshes
#: The most steps (and restarts) of one run: its history is allocated up front.
MAX_STEPS = 10**7
#: The most samples per draw.
MAX_SAMPLES = 10**8


# --------------------------------------------------------------------------------------------
# Protocols
# --------------------------------------------------------------------------------------------


@runtime_checkable
class Model(Protocol):
    """A generative model :func:`tune` can fine-tune (duck-typed: no base class needed).

    ``sample(n)`` draws ``n`` samples. It is called under :func:`torch.no_grad` (not
    inference mode, so the samples can be fed to ``log_prob`` afterwards) and may return

    * a :class:`torch.Tensor` of any shape ``(n, ...)`` — joint vectors ``(n, 7)``, point
      clouds ``(n, 2048, 3)``, ...; or
    * any object that supports ``len(obj) == n`` and ``obj[index]`` with a 1-D
      ``torch.long`` index tensor, returning an object of the same kind — e.g. a dataclass
      holding the decoded samples *and* the latents that produced them, so that ``log_prob``
      can use a latent-space proxy. The engine never looks inside: it indexes the object to
      form minibatches and elites and hands the result to ``log_prob`` and ``task.score``.
      :meth:`TuneResult.best` additionally concatenates such objects: it uses a ``cat``
      class/static method of the type when there is one (``type(obj).cat(list_of_objs)``),
      concatenates the tensor fields of a dataclass otherwise, and moves them to the CPU
      with ``obj.cpu()`` when the type has that method.

    ``log_prob(x)`` returns the ``(len(x),)`` log-likelihoods (or a proxy) of samples ``x``
    (a result of ``sample`` indexed as above), differentiable in the tunable parameters.

    ``tunable_parameters()`` returns the leaf tensors (``requires_grad=True``) that Adam
    updates; everything else stays frozen. The parameters' device is where tuning runs.

    Optional: ``nll_backward_(x)``, a fused gradient step for ``method="mace"`` — set the
    ``.grad`` of every tunable parameter to the gradient of ``−mean log_prob(x)``
    (overwriting it) and return that loss. When the model has it, :func:`tune` calls it
    instead of ``log_prob`` + ``backward`` (:class:`mace.models.AutoregressiveIK` does it in
    one Rust call).

    Optional, for ``method="subset"``: the noise protocol, ``noise_dim`` (an int d,
    1 ≤ d ≤ :data:`mace.subset.MAX_NOISE_DIM`, with ``samples · d`` ≤
    :data:`mace.subset.MAX_NOISE`) and ``sample_from_noise(eps)``, which maps standard-normal
    noise ``eps`` ``(n, d)`` to ``n`` samples of the kind ``sample`` returns.

    The model must survive :func:`copy.deepcopy`: :func:`tune` tunes a copy.

    :func:`tune` checks the protocol once, on the first real call of each method (no extra
    calls: a seeded run is the same run): the first draw must be a tensor ``(n, ...)`` or a
    batch object — not a list, a tuple or a numpy array; the first ``log_prob`` a
    floating-point ``(n,)`` tensor whose graph reaches the tunable parameters. A model that
    breaks it gets a :class:`~mace.errors.InputError` naming the method, e.g.
    ``"model.sample: expected a torch.Tensor of shape (n, ...) …, got list of length n"``.
    Exceptions raised by the model's (or the task's, or the callback's) own code propagate
    unchanged.
    """

    def sample(self, n: int) -> Any:
        """Draw ``n`` samples (a Tensor ``(n, ...)`` or an indexable batch object)."""
        ...

    def log_prob(self, x: Any) -> Tensor:
        """Log-likelihood (or proxy) of each sample, shape ``(len(x),)``."""
        ...

    def tunable_parameters(self) -> Iterable[Tensor]:
        """The tensors to tune."""
        ...


@runtime_checkable
class Task(Protocol):
    """Simulator plus score: ``score(x)`` maps samples to scores in [0, 1] (1 = perfect).

    ``x`` is whatever the model's ``sample`` returned (all samples of a draw in one call).
    The result may be a Tensor or anything :func:`torch.as_tensor` accepts (e.g. a numpy
    array from the Rust scorers) of shape ``(len(x),)``.
    """

    def score(self, x: Any) -> Any:
        """Scores of shape ``(len(x),)`` in [0, 1]."""
        ...


# --------------------------------------------------------------------------------------------
# History and result
# --------------------------------------------------------------------------------------------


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
        best_buffer: _BestBuffer,
        subset: dict[str, Any] | None = None,
    ) -> None:
        self.model = model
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
        import matplotlib.pyplot as plt

        n_panels = len(self.PANELS)
        if axes is None:
            fig, grid = plt.subplots(2, 4, figsize=(15.0, 6.4), constrained_layout=True)
            axes = list(grid.ravel()[:n_panels])
            grid.ravel()[-1].set_axis_off()
        ax_list = list(np.asarray(axes, dtype=object).ravel())
        if not ax_list or len(ax_list) > n_panels:
            raise _validate.fail(
                "axes", f"one Axes or a sequence of 1 to {n_panels} Axes", len(ax_list)
            )
        fig = ax_list[0].figure
        h = self.history
        d = h.resampled & ~np.isnan(h.level) if len(h) else np.zeros(0, bool)
        for name, ax in zip(self.PANELS, ax_list, strict=False):
            if name == "scores":
                ax.plot(h.step, h.mean, label="mean")
                ax.plot(h.step, h.max, label="max")
                ax.plot(h.step, h.threshold, label="elite threshold")
                ax.set_ylabel("score")
                ax.set_ylim(-0.02, 1.02)
                ax.set_title(f"method={self.method!r}")
                ax.legend(loc="lower right")
            elif name == "loss":
                if np.all(np.isnan(h.loss)):
                    ax.text(0.5, 0.5, f"no loss (method={self.method!r})", ha="center")
                    ax.set_axis_off()
                    continue
                ax.plot(h.step, h.loss, color="C3")
                ax.set_ylabel("loss")
                ax.set_title("loss")
            elif name == "level":
                ax.plot(h.step[d], h.level[d], ".-", label="working level")
                if not np.all(np.isnan(h.above[d])):
                    ax.plot(h.step[d], h.above[d], ".-", label="fraction ≥ level")
                ax.set_ylim(-0.02, 1.02)
                ax.set_title("levels")
                ax.legend(loc="lower right")
            elif name == "ess":
                ax.plot(h.step[d], h.ess[d], ".-", color="C4")
                ax.set_yscale("log")
                ax.set_title("ESS fraction (weights back to the prior)")
            elif name == "kl":
                ax.plot(h.step[d], h.kl[d], ".-", color="C5")
                ax.set_title("KL(current ‖ prior), nats")
            elif name == "diversity":
                ax.plot(h.step[d], h.diversity[d], ".-", color="C6")
                ax.set_title("diversity (task)")
            elif name == "pcn":
                if np.all(np.isnan(h.acceptance[d])):
                    ax.text(0.5, 0.5, "no pCN moves (method='subset' only)", ha="center")
                    ax.set_axis_off()
                    continue
                ax.plot(h.step[d], h.acceptance[d], ".-", label="acceptance")
                ax.plot(h.step[d], h.beta[d], ".-", label="β")
                ax.set_ylim(0, 1.02)
                ax.set_title("pCN moves")
                ax.legend(loc="upper right")
            ax.set_xlabel("step")
        return fig, axes

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the run to the directory ``path`` (created if needed).

        The layout (format_version 1) is documented in :mod:`mace._saves`: ``result.json``
        (arguments, flags, timings, subset outcome, restarts, and the SHA-256 of the other
        files), ``history.npz`` and ``state.pt`` (readable with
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
        return _saves.save_result(self, path)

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
        return _saves.load_result(cls, path, model)


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------


def tune(
    model: Model,
    task: Task,
    *,
    schedule: Schedule | None = None,
    steps: int | None = None,
    samples: int | None = None,
    resample_every: int | None = None,
    batch: int | None = None,
    quantile: float | None = None,
    lr: float | None = None,
    method: Method = "mace",
    level: float | None = None,
    seed: int = 0,
    progress: bool = True,
    callback: Callback | None = None,
    nan_policy: NanPolicy = "raise",
    update_threads: int | None = 1,
    p0: float = 0.1,
    moves: int = 5,
    simulations: int | None = None,
    restarts: int = 1,
    executor: Any = None,
) -> TuneResult:
    """Fine-tune ``model`` so that its samples score high on ``task``.

    ``method="mace"`` (SPEC §1): every ``resample_every`` steps, draw ``samples`` samples
    from the current model (no grad) and score them in one ``task.score`` call. Each step
    takes the next minibatch of ``batch`` samples from a stream of fresh random permutations
    of that draw (a new permutation per draw; when one is used up before the next draw, the
    stream continues with another permutation of the same samples, so every sample is seen
    and minibatches always have ``batch`` samples), keeps its ⌊quantile·batch⌋ (at least 1)
    best as elites and makes one Adam step on ``−mean log p(elites)``.

    ``method="is"``: the importance-sampling baseline, no elite cut; the loss is
    ``−mean_i ŵ_i log p(x_i; θ)`` over the minibatch with the detached, *self-normalised*
    weights ``ŵ_i = w_i / mean_j w_j``, ``w_i = S_i p(x_i; θ0) / p(x_i; θ)`` (θ0: a frozen
    copy of the model as given), computed in log space with a softmax. Normalising makes the
    step size independent of the evidence's scale (Σ w can be astronomically small or large)
    and cannot overflow; it does not move the fixed point: at p(·; θ) = the posterior
    ∝ S·p0, all w_i are equal and the normalised weights are exactly 1. A minibatch whose
    scores are all 0 contributes a zero gradient. (The samples of a draw are weighted with
    the current θ, as in the formula above, also on the K−1 steps after the draw.)

    ``method="best"``: no tuning; ``steps`` draws of ``samples`` samples from the model as
    given, each scored, keeping the best (see :meth:`TuneResult.best` and ``timings``).
    ``batch``, ``resample_every``, ``lr`` are validated but unused; the threshold column
    uses ⌊quantile·samples⌋.

    ``method="subset"``: inference rather than optimisation — subset simulation
    (:mod:`mace.subset`). The model must map standard-normal noise to samples (the optional
    noise protocol: ``noise_dim`` and ``sample_from_noise(eps)``). A population of
    ``samples`` prior draws climbs intermediate levels γ_t = min(``level``, the (1 − p0)
    quantile of its scores); at each level the survivors seed ``samples`` chains that make
    ``moves`` preconditioned Crank–Nicolson moves ε' = √(1−β²)·ε + β·ξ in the noise, accepted
    when S(ε') ≥ γ_t (β adapted towards an acceptance of 0.3). The moves leave the prior
    restricted to {S ≥ γ_t} invariant, so the final population follows the prior conditioned
    on S ≥ ``level`` — not the score's mode. It stops at ``level``, when the levels stall
    (reported, never silently: ``result.reached`` is False and ``result.message`` says
    "level not reached: final level …"), or when ``simulations`` run out (default: as many
    as the MACE schedule, ``samples · ⌈steps / resample_every⌉``). The population is
    ``result.population``; the tuned model is then fitted to it by its own log-likelihood
    with the Adam steps MACE makes on elites: ``steps`` steps on minibatches of
    ⌊quantile · batch⌋ population members.

    Args:
        model: a :class:`Model`; never modified (a deep copy is tuned).
        task: a :class:`Task`.
        schedule: a :class:`~mace.Schedule` (e.g. a domain's ``schedule``) supplying
            ``steps``, ``samples``, ``resample_every``, ``batch``, ``quantile`` and ``lr``;
            any of them given as a keyword overrides it. Without a schedule, all but
            ``batch`` are required.
        steps: number of gradient steps (``"best"``: number of draws), >= 1.
        samples: samples per draw (N), >= 1.
        resample_every: gradient steps per draw (K), >= 1.
        batch: minibatch size (B), 1 <= B <= N; default ``max(1, N // 2)``.
        quantile: elite fraction q in (0, 1].
        lr: Adam learning rate, > 0.
        method: ``"mace"``, ``"is"``, ``"best"`` or ``"subset"``.
        level: the level γ of the event S(x) ≥ γ: required by ``"subset"``; for the other
            methods it only adds the ``history.above`` diagnostic. Default: the schedule's.
        seed: seeds torch's generators (CPU, and the model's CUDA device) inside a forked
            RNG context — the caller's global RNG state is left as it was — and a dedicated
            generator for the minibatch permutations. Same seed, same CPU run.
        progress: show a tqdm bar with the mean and elite-threshold scores.
        callback: ``callback(step, record)`` after every step, ``record`` a dict with the
            History columns of that step; returning ``False`` stops the run.
        nan_policy: ``"raise"``: a NaN / inf / out-of-[0, 1] score raises
            :class:`~mace.errors.SimulationError`; ``"zero"``: such scores count as 0 and
            are counted in ``history.n_bad``.
        update_threads: torch intra-op threads for the gradient steps (the draws keep the
            caller's setting). The default 1: an update touches a few elites, and on a
            2-core CPU splitting such tiny ops over threads costs more than it gives (the
            completion schedule ran 5.6× slower with 2 threads on a busy machine). ``None``
            leaves torch's setting alone.
        p0: ``"subset"``: the fraction of each level's population that survives to seed the
            next, in (0, 1) (default 0.1).
        moves: ``"subset"``: pCN moves per level (each one batch of ``samples``
            simulations; twice as many at the final level), ≥ 1.
        simulations: ``"subset"``: the simulation budget (default: the MACE schedule's).
        restarts: run the tuning this many times, independently (the first with ``seed``,
            the others with seeds derived from it), and keep the run whose last draw has the
            highest working level — the score its best ⌊quantile·samples⌋ samples reach,
            what MACE maximises (ties: the earliest). ``result.restarts`` lists every run's
            seed, level and time. The runs share nothing, so ``executor`` can spread them.
        executor: where the ``restarts`` run (:mod:`mace.executors`): ``None`` or
            ``"serial"`` (in this process, one after the other), ``"ray"``, or an executor
            object. Results are the same on every executor.

    Returns:
        a :class:`TuneResult`. Ctrl-C returns the partial result with ``interrupted=True``.

    Raises:
        InputError: a bad argument (the message names it), or a model that breaks the
            :class:`Model` protocol (the message names the method: ``"model.sample: …"``,
            ``"model.log_prob: …"``, ``"model.tunable_parameters: …"``,
            ``"model.noise_dim: …"``), found on its first draw and first ``log_prob``.
        SimulationError: bad scores (``nan_policy="raise"``) or scores of the wrong shape.
        Any exception raised by ``task.score``, ``callback`` or the model's own methods,
        unchanged.
    """
    _check_duck(model, "model", ("sample", "log_prob", "tunable_parameters"))
    _check_duck(task, "task", ("score",))
    given = dict(locals())  # exactly the parameters, nothing else is bound yet
    args = resolve_arguments(**{k: x for k, x in given.items() if k not in _NOT_ARGUMENTS})
    seed, restarts = args.pop("seed"), args.pop("restarts")
    if restarts > 1:
        from mace.campaign import run_restarts

        return run_restarts(model, task, seed, restarts, args, executor)
    method = args["method"]
    config: dict[str, Any] = {
        **{k: args[k] for k in (*_INT_ARGUMENTS, "quantile", "lr", "method", "level")},
        "seed": seed,
        "nan_policy": args["nan_policy"],
        "model_class": _qualname(model),
        "task_class": _qualname(task),
    }
    if method == "subset":
        config.update({k: args[k] for k in ("p0", "moves", "simulations")})
    copies: list[Any] = []
    t0 = time.perf_counter()
    with _interrupt_guard() as guard:
        try:
            warm_up()  # torch's lazy optimiser imports, before the run's clock starts
            return _run(model, task, guard, config, copies, dict(args, seed=seed))
        except KeyboardInterrupt:  # before the loop could catch it: the copies, the set-up
            return TuneResult(
                model=copies[0] if copies else copy.deepcopy(model),
                history=History.empty(),
                interrupted=True,
                stopped_early=False,
                method=method,
                config=config,
                timings={"total": time.perf_counter() - t0},
                best_buffer=_BestBuffer(args["samples"]),
            )


def _run(
    model: Any,
    task: Any,
    guard: dict[str, bool],
    config: dict[str, Any],
    copies: list[Any],
    a: dict[str, Any],
) -> TuneResult:
    """The body of :func:`tune` once its arguments are checked (``a``: those of
    :func:`resolve_arguments`); ``copies`` receives the tuned copy as soon as it exists."""
    steps, samples, resample_every, batch = (a[k] for k in _INT_ARGUMENTS)
    quantile, lr, method, level, seed = (
        a[k] for k in ("quantile", "lr", "method", "level", "seed")
    )
    progress, callback, nan_policy = a["progress"], a["callback"], a["nan_policy"]
    update_threads, p0, moves, simulations = (
        a[k] for k in ("update_threads", "p0", "moves", "simulations")
    )
    try:
        tuned = copy.deepcopy(model)
    except Exception as e:  # noqa: BLE001 - any failure means the model cannot be tuned
        raise InputError(f"model: must support copy.deepcopy ({type(e).__name__}: {e})") from e
    copies.append(tuned)
    params = _tunable(tuned, require_grad=method != "best")
    device = params[0].device if params else torch.device("cpu")
    # a frozen copy of the model as given: IS weights its samples with it, and every method
    # measures its ESS and KL to the prior against it
    frozen = copy.deepcopy(model) if method != "best" else None
    reference = frozen if method == "is" else None
    diagnostics = Diagnostics(tuned, frozen, task, level)

    runner: Any
    if method == "subset":
        from mace.subset import Subset

        runner = Subset(
            tuned, task, params, device, diagnostics,
            samples=samples, level=level, p0=p0, moves=moves, simulations=simulations,
            steps=steps, fit_batch=max(1, math.floor(quantile * batch + 1e-9)), lr=lr,
            seed=seed, progress=bool(progress),
            callback=callback, nan_policy=nan_policy, update_threads=update_threads,
        )  # fmt: skip
    else:
        runner = _Loop(
            tuned, task, reference, params, device,
            steps=steps, samples=samples, period=resample_every, batch=batch,
            quantile=quantile, lr=lr, method=method, seed=seed, progress=bool(progress),
            callback=callback, nan_policy=nan_policy, update_threads=update_threads,
            diagnostics=diagnostics,
        )  # fmt: skip
    runner.guard = guard
    runner.run()
    return TuneResult(
        model=tuned,
        history=runner.history(),
        interrupted=runner.interrupted,
        stopped_early=runner.stopped_early,
        method=method,
        config=config,
        timings=runner.timings(),
        best_buffer=runner.best,
        subset=runner.outcome() if method == "subset" else None,
    )


#: The integer run lengths of :func:`tune`, in the order :func:`resolve_arguments` checks.
_INT_ARGUMENTS = ("steps", "samples", "resample_every", "batch")
#: :func:`tune`'s parameters that :func:`resolve_arguments` does not take.
_NOT_ARGUMENTS = ("model", "task", "executor")


def resolve_arguments(**given: Any) -> dict[str, Any]:
    """:func:`tune`'s keyword arguments checked and completed (the schedule's values filled
    in, defaults resolved), as a dict of the same names without ``schedule``.

    Raises:
        InputError: a bad argument (the message names it).
        TypeError: a name that is not one of :func:`tune`'s keyword arguments.
    """
    for name in _NOT_ARGUMENTS:
        if name in given:
            raise TypeError(f"resolve_arguments() got an unexpected keyword argument {name!r}")
    bound = inspect.signature(tune).bind_partial(**given)
    bound.apply_defaults()
    a = bound.arguments
    schedule, steps, samples, resample_every, batch, quantile, lr, method, level = (
        a[k] for k in ("schedule", *_INT_ARGUMENTS, "quantile", "lr", "method", "level")
    )
    seed, progress, callback, nan_policy, update_threads, p0, moves, simulations, restarts = (
        a[k]
        for k in ("seed", "progress", "callback", "nan_policy", "update_threads", "p0", "moves",
                  "simulations", "restarts")
    )  # fmt: skip
    if schedule is not None:
        if not isinstance(schedule, Schedule):
            raise _validate.fail("schedule", "a mace.Schedule or None", schedule)
        given = {"steps": steps, "samples": samples, "resample_every": resample_every,
                 "quantile": quantile, "lr": lr}  # fmt: skip
        steps, samples, resample_every, quantile, lr = (
            getattr(schedule, k) if x is None else x for k, x in given.items()
        )
        if batch is None and given["samples"] is None:
            batch = schedule.batch
        if level is None:
            level = schedule.level
    for name, value in (
        ("steps", steps),
        ("samples", samples),
        ("resample_every", resample_every),
        ("quantile", quantile),
        ("lr", lr),
    ):
        if value is None:
            raise _validate.fail(name, "a value (or a schedule=)", value)
    steps = _validate.bounded_int("steps", steps, 1, MAX_STEPS, f"an integer ≤ {MAX_STEPS}")
    samples = _validate.bounded_int(
        "samples", samples, 1, MAX_SAMPLES, f"an integer ≤ {MAX_SAMPLES}"
    )
    resample_every = _validate.positive_int("resample_every", resample_every)
    if batch is None:
        batch = max(1, samples // 2)
    batch = _validate.positive_int("batch", batch)
    if batch > samples:
        raise _validate.fail("batch", f"an integer ≤ samples ({samples})", batch)
    quantile = _validate.real_in("quantile", quantile, 0.0, 1.0, lo_open=True)
    lr = _validate.positive_real("lr", lr)
    method = _validate.choice("method", method, _METHODS)
    seed = _validate.seed("seed", seed)
    if callback is not None and not callable(callback):
        raise _validate.fail("callback", "a callable or None", callback)
    if update_threads is not None:
        update_threads = _validate.bounded_int(
            "update_threads", update_threads, 1, 1024, "an integer ≤ 1024"
        )
    nan_policy = _validate.choice("nan_policy", nan_policy, _NAN_POLICIES)
    if level is not None:
        level = _validate.real_in("level", level, 0.0, 1.0)
    restarts = _validate.bounded_int(
        "restarts", restarts, 1, MAX_STEPS, f"an integer ≤ {MAX_STEPS}"
    )
    if method == "subset":
        if level is None:
            raise _validate.fail("level", "a level in [0, 1] for method='subset'", level)
        p0 = _validate.real_in("p0", p0, 0.0, 1.0, lo_open=True, hi_open=True)
        moves = _validate.positive_int("moves", moves)
        budget = samples * -(-steps // resample_every)
        simulations = _validate.positive_int(
            "simulations", budget if simulations is None else simulations
        )
        if simulations < samples:
            raise _validate.fail("simulations", f"at least samples ({samples})", simulations)

    return {
        "steps": steps, "samples": samples, "resample_every": resample_every, "batch": batch,
        "quantile": quantile, "lr": lr, "method": method, "level": level, "seed": seed,
        "progress": bool(progress), "callback": callback, "nan_policy": nan_policy,
        "update_threads": update_threads, "p0": p0, "moves": moves,
        "simulations": simulations, "restarts": restarts,
    }  # fmt: skip


class _Loop:
    """State of one run; :meth:`run` is the only loop over steps."""

    def __init__(
        self,
        model: Any,
        task: Any,
        reference: Any,
        params: list[Tensor],
        device: torch.device,
        *,
        steps: int,
        samples: int,
        period: int,
        batch: int,
        quantile: float,
        lr: float,
        method: str,
        seed: int,
        progress: bool,
        callback: Callback | None,
        nan_policy: str,
        update_threads: int | None,
        diagnostics: Diagnostics,
    ) -> None:
        self.model = model
        self.diag = diagnostics
        self.update_threads = update_threads
        self.task = task
        self.reference = reference
        self.params = params
        self.device = device
        self.steps = steps
        self.samples = samples
        self.period = 1 if method == "best" else period
        self.batch = samples if method == "best" else batch
        self.n_elite = max(1, math.floor(quantile * self.batch + 1e-9))
        self.lr = lr
        self.method = method
        self.seed = seed
        self.progress = progress
        self.callback = callback
        self.nan_policy = nan_policy
        self.best = _BestBuffer(samples)
        self.interrupted = False
        self.stopped_early = False
        #: set by :func:`tune`: ``guard["sigint"]`` is True once Ctrl-C was pressed
        self.guard = {"sigint": False}
        self._checked = 0  # steps whose loss was checked to be finite
        self.done = 0
        self.rows: list[Tensor] = []
        self.elapsed = np.zeros(steps)
        self.n_bad = np.zeros(steps, dtype=np.int64)
        self.resampled = np.zeros(steps, dtype=bool)
        self.diag_table = np.full((steps, len(History.DIAGNOSTICS)), np.nan)
        self.n_level = max(1, math.floor(quantile * samples + 1e-9))
        self.t_sample = self.t_score = self.t_log_prob = self.t_optimizer = 0.0
        self.t_total = 0.0

    def run(self) -> None:
        from tqdm.auto import tqdm

        opt = _adam(self.params, self.lr) if self.method != "best" else None
        perm_gen = torch.Generator().manual_seed(_derived_seed(self.seed, 1))
        next_bar = 0.0  # perf_counter time of the next progress-bar refresh
        nan_loss = torch.tensor(float("nan"), dtype=torch.float64)
        x: Any = None
        scores = stream = lp_ref = torch.empty(0)
        index_device = self.device
        perf = time.perf_counter
        bar = tqdm(
            total=self.steps,
            desc=f"mace[{self.method}]",
            disable=not self.progress,
            dynamic_ncols=True,
        )
        # the model's optional fused gradient step (see the Model protocol)
        fused = getattr(self.model, "nll_backward_", None) if self.method == "mace" else None
        if not callable(fused):
            fused = None
        t0 = perf()
        draw_threads = torch.get_num_threads()
        on_cpu = self.device.type == "cpu"
        try:
            with _seeded(self.seed, self.device), _torch_threads(self.update_threads):
                for t in range(self.steps):
                    if self.guard["sigint"]:  # a Ctrl-C that a library swallowed
                        raise KeyboardInterrupt
                    j = t % self.period
                    # --- draw and score (every `period` steps) ---------------------------
                    if j == 0:
                        if not on_cpu:  # on the CPU every step's loss is checked already
                            self._check_finite(t)
                        ta = perf()
                        with torch.no_grad(), _torch_threads(draw_threads):
                            x = self.model.sample(self.samples)
                        tb = perf()
                        if t == 0:  # the protocol, once: on the first real draw
                            _check_draw(x, self.samples)
                        if isinstance(x, Tensor):
                            x = x.detach()
                            index_device = x.device
                        _check_length(x, self.samples, t)
                        with torch.no_grad(), _torch_threads(draw_threads):
                            raw = self.task.score(x)
                        tc = perf()
                        self.t_sample += tb - ta
                        self.t_score += tc - tb
                        scores, n_bad = _as_scores(raw, self.samples, t, self.nan_policy)
                        scores = scores.to(index_device)
                        self.n_bad[t] = n_bad
                        self.resampled[t] = True
                        self.best.update(x, scores, index_device)
                        working = float(torch.topk(scores, self.n_level).values[-1])
                        d = self.diag.draw(x, scores, working)
                        self.diag_table[t] = [d[k] for k in History.DIAGNOSTICS]
                        if self.method != "best":
                            n_rows = min(self.period, self.steps - t)
                            stream = _index_stream(perm_gen, self.samples, self.batch, n_rows)
                            stream = stream.to(index_device)
                        if self.reference is not None:
                            td = perf()
                            with torch.no_grad():
                                lp_ref = self.reference.log_prob(x)
                            _check_log_prob(lp_ref, self.samples, "the frozen prior's")
                            # the θ-independent part of log w: log S + log p(x; θ0)
                            lp_ref = scores.log() + lp_ref.detach().to(index_device, torch.float64)
                            self.t_log_prob += perf() - td
                    # --- one step ----------------------------------------------------------
                    if self.method == "best":
                        sb = scores
                        top = torch.topk(sb, self.n_elite)
                        loss_t = nan_loss
                    else:
                        idx = stream[j]
                        sb = scores[idx]
                        top = torch.topk(sb, self.n_elite)
                        chosen = idx[top.indices] if self.method == "mace" else idx
                        xb = x[chosen]
                        assert opt is not None
                        ta = perf()
                        if fused is not None:  # the model's own −mean log p and gradient
                            loss = fused(xb)
                            tb = tc = perf()
                            if t == 0:  # the protocol, once: on the first call
                                _check_fused_loss(loss)
                                _check_reached(self.params, "model.nll_backward_")
                        else:
                            lp = self.model.log_prob(xb)
                            tb = perf()
                            if t == 0:  # the protocol, once: on the first call
                                _check_graph(lp, len(chosen))
                            _check_log_prob(lp, len(chosen))
                            if self.method == "mace":
                                loss = -lp.mean()
                            else:  # "is": self-normalised importance weights, in log space
                                log_w = lp_ref[idx] - lp.detach().to(torch.float64)
                                w = torch.softmax(log_w, dim=0).nan_to_num_(0.0) * self.batch
                                loss = -(w.to(lp.dtype) * lp).mean()
                            tc = perf()
                            opt.zero_grad(set_to_none=True)
                            loss.backward()
                            if t == 0:
                                _check_reached(self.params)
                        # on the CPU, a non-finite loss stops the run before its step, so
                        # that the error can tell log_prob from a diverged Adam step
                        if on_cpu and not math.isfinite(loss_f := float(loss.detach())):
                            raise divergence(t, loss_f, self.params, self.lr)
                        opt.step()
                        self.t_log_prob += tb - ta
                        self.t_optimizer += perf() - tc
                        loss_t = loss.detach().to(torch.float64)
                    vals = top.values
                    row = torch.stack([sb.mean(), vals[0], vals[-1], loss_t.to(sb.device)])
                    # --- record ------------------------------------------------------------
                    self.rows.append(row)
                    self.elapsed[t] = perf() - t0
                    self.done = t + 1
                    # floats only when someone looks at them (a device sync on CUDA); the
                    # bar is refreshed at most every _BAR_INTERVAL seconds and at the end
                    show = self.progress and (self.elapsed[t] >= next_bar or t + 1 == self.steps)
                    if show or self.callback is not None:
                        mean, best, thr, loss_f = row.tolist()
                        if show:
                            bar.set_postfix(mean=f"{mean:.3f}", elite=f"{thr:.3f}", refresh=False)
                            bar.update(t + 1 - bar.n)
                            next_bar = self.elapsed[t] + _BAR_INTERVAL
                        if self.callback is not None:
                            record = {
                                "step": t,
                                "mean": mean,
                                "max": best,
                                "threshold": thr,
                                "loss": loss_f,
                                "elapsed": float(self.elapsed[t]),
                                "n_bad": int(self.n_bad[t]),
                                "resampled": bool(self.resampled[t]),
                                **dict(
                                    zip(
                                        History.DIAGNOSTICS,
                                        self.diag_table[t].tolist(),
                                        strict=True,
                                    )
                                ),
                            }
                            if self.callback(t, record) is False:
                                self.stopped_early = True
                                break
            self._check_finite(self.done)
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            self.t_total = perf() - t0
            if self.progress and self.done > bar.n:
                bar.update(self.done - bar.n)
            bar.close()

    def _check_finite(self, upto: int) -> None:
        """Raise :class:`TuningError` when a loss of the steps before ``upto`` (not yet
        checked) or a tunable parameter is not finite: one sync per draw."""
        if self.method == "best" or upto <= self._checked:
            return
        losses = torch.stack([r[3] for r in self.rows[self._checked : upto]])
        finite = torch.isfinite(losses)
        params_ok = torch.stack([torch.isfinite(p.detach()).all() for p in self.params]).all()
        if not bool(finite.all() & params_ok):
            bad = (~finite).nonzero()
            k = int(bad[0]) if len(bad) else upto - 1 - self._checked
            raise divergence(self._checked + k, float(losses[k]), self.params, self.lr)
        self._checked = upto

    def history(self) -> History:
        n = self.done
        if self.rows:
            table = torch.stack(self.rows[:n]).cpu().numpy()
        else:
            table = np.zeros((0, 4))
        return History(
            step=np.arange(n, dtype=np.int64),
            mean=table[:, 0],
            max=table[:, 1],
            threshold=table[:, 2],
            loss=table[:, 3],
            elapsed=self.elapsed[:n].copy(),
            n_bad=self.n_bad[:n].copy(),
            resampled=self.resampled[:n].copy(),
            **{k: self.diag_table[:n, i].copy() for i, k in enumerate(History.DIAGNOSTICS)},
        )

    def timings(self) -> dict[str, float]:
        parts = {
            "sample": self.t_sample,
            "score": self.t_score,
            "log_prob": self.t_log_prob,
            "optimizer": self.t_optimizer,
            "diagnostics": self.diag.seconds,
        }
        overhead = max(0.0, self.t_total - sum(parts.values()))
        return {"total": self.t_total, **parts, "overhead": overhead}


# --------------------------------------------------------------------------------------------
# Best-samples buffer
# --------------------------------------------------------------------------------------------


class _BestBuffer:
    """Running top-``keep`` of all scored samples, kept on the CPU (bounded memory).

    Stored as chunks ``(samples, scores, index_device)``; chunks of tensors (or of batch
    objects that can be concatenated) are merged into one after each update. Only samples
    that enter the buffer are copied off the device.
    """

    def __init__(self, keep: int) -> None:
        self.keep = max(1, keep)
        self.chunks: list[tuple[Any, Tensor, torch.device]] = []
        #: the type of the best samples of a loaded run that could not be saved
        self.unsaved: str | None = None
        self._mergeable = True
        self._worst = -math.inf  # lowest kept score

    def __len__(self) -> int:
        return sum(len(c[1]) for c in self.chunks)

    def update(self, x: Any, scores: Tensor, index_device: torch.device) -> None:
        new_scores = scores.detach().to("cpu", torch.float64)
        n_old = len(self)
        # candidates of the new draw: at most `keep`, and better than the worst kept one
        # when the buffer is full (late in a run, few new samples qualify)
        cand = torch.arange(len(new_scores))
        if n_old >= self.keep:
            cand = (new_scores > self._worst).nonzero().squeeze(1)
            if len(cand) == 0:
                return
        if len(cand) > self.keep:
            cand = cand[torch.topk(new_scores[cand], self.keep).indices]
        cand_scores = new_scores[cand]
        all_scores = torch.cat([*(c[1] for c in self.chunks), cand_scores])
        kept = torch.topk(all_scores, min(self.keep, len(all_scores))).indices
        mask = torch.zeros(len(all_scores), dtype=torch.bool)
        mask[kept] = True
        chunks: list[tuple[Any, Tensor, torch.device]] = []
        offset = 0
        for cx, cs, dev in self.chunks:  # a single chunk unless samples cannot be merged
            m = mask[offset : offset + len(cs)]
            offset += len(cs)
            if bool(m.all()):
                chunks.append((cx, cs, dev))
            elif bool(m.any()):
                sel = m.nonzero().squeeze(1)
                chunks.append((cx[sel.to(dev)], cs[sel], dev))
        sel = mask[offset:].nonzero().squeeze(1)
        if len(sel):
            sub, moved = _to_cpu(x[cand[sel].to(index_device)])
            chunks.append((sub, cand_scores[sel], torch.device("cpu") if moved else index_device))
        self.chunks = chunks
        if self._mergeable and len(chunks) > 1:
            try:
                merged = _concat([c[0] for c in chunks])
            except TypeError:
                self._mergeable = False
            else:
                self.chunks = [(merged, torch.cat([c[1] for c in chunks]), chunks[0][2])]
        self._worst = float(all_scores[kept].min())

    def merged(self) -> tuple[Any, Tensor]:
        if not self.chunks:
            return None, torch.empty(0, dtype=torch.float64)
        if len(self.chunks) == 1:
            return self.chunks[0][0], self.chunks[0][1]
        try:
            merged = _concat([c[0] for c in self.chunks])
        except TypeError as e:
            raise TypeError(
                f"cannot concatenate sample batches of type {type(self.chunks[0][0]).__name__}: "
                "give the type a `cat(list)` class method or make it a dataclass of tensors"
            ) from e
        return merged, torch.cat([c[1] for c in self.chunks])

    def top(self, n: int) -> tuple[Any, Tensor]:
        samples, scores = self.merged()
        if samples is None:
            if self.unsaved is not None:
                raise RuntimeError(
                    f"the best samples (a {self.unsaved}) were not saved with this run: "
                    "only tensors, mace's own sample types (LatentSamples) and dataclasses "
                    "registered with mace.register_sample_type(cls) are"
                )
            raise RuntimeError("no samples were scored before the run stopped")
        order = torch.sort(scores, descending=True, stable=True).indices[:n]
        if isinstance(samples, Tensor):
            return samples[order], scores[order]
        dev = self.chunks[0][2] if len(self.chunks) == 1 else torch.device("cpu")
        return samples[order.to(dev)], scores[order]


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def warm_up() -> float:
    """Pay torch's one-time optimiser set-up now: the first step of any ``torch.optim``
    optimiser imports ``torch._dynamo`` (≈ 1.5 s with torch 2.15), which would otherwise land
    in the first :func:`tune` of a process. Benchmarks call this before starting the clock.
    Returns the seconds it took (≈ 0 after the first call)."""
    t0 = time.perf_counter()
    p = torch.zeros(1, requires_grad=True)
    p.grad = torch.zeros(1)
    _adam([p], 1e-3).step()
    return time.perf_counter() - t0


def _adam(params: list[Tensor], lr: float) -> torch.optim.Optimizer:
    """Adam, fused (one kernel for all parameters) where torch supports it for these
    tensors: on the CPU it is ~10x faster than the per-tensor loop for a model of ~1M
    weights (the IK prior: 2 ms instead of 20 ms a step), which dominated the IK tunings."""
    if params and all(p.is_floating_point() for p in params):
        try:
            return torch.optim.Adam(params, lr=lr, fused=True)
        except (RuntimeError, TypeError, ValueError):
            pass
    return torch.optim.Adam(params, lr=lr)


def _qualname(obj: Any) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


def _check_duck(obj: Any, name: str, methods: tuple[str, ...]) -> None:
    missing = [m for m in methods if not callable(getattr(obj, m, None))]
    if missing:
        wanted = ", ".join(f"{m}()" for m in methods)
        raise InputError(
            f"{name}: expected an object with the methods {wanted}, got "
            f"{type(obj).__name__}, which lacks " + ", ".join(missing)
        )


def _tunable(model: Any, *, require_grad: bool) -> list[Tensor]:
    """``model.tunable_parameters()`` as a list, checked once before the run: tensors, and
    (``require_grad``: every method but ``"best"``) at least one, all leaves with
    ``requires_grad=True`` on one device."""
    what = "model.tunable_parameters"
    expected = "an iterable of leaf tensors with requires_grad=True (e.g. a list)"
    try:
        raw = model.tunable_parameters()
        if isinstance(raw, Tensor):  # iterating it would give its rows, not the tensor
            if require_grad:
                raise InputError(
                    f"{what}: expected {expected}, got a single tensor of shape {tuple(raw.shape)}"
                )
            raw = [raw]
        params = list(raw)
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001 - report any failure as a bad model
        raise InputError(f"{what}: failed: {type(e).__name__}: {e}") from e
    for i, p in enumerate(params):
        if not isinstance(p, Tensor):
            raise InputError(f"{what}: expected {expected}, got item {i}: {_validate.describe(p)}")
    if not require_grad:
        return params
    if not params:
        raise InputError(f"{what}: expected {expected}, got no tensors: nothing to tune")
    for i, p in enumerate(params):
        if not p.requires_grad:
            raise InputError(
                f"{what}: expected {expected}, got item {i} with requires_grad=False "
                "(frozen: call requires_grad_(True) on the tensors to tune)"
            )
        if not p.is_leaf:
            raise InputError(
                f"{what}: expected {expected}, got item {i}, a tensor computed from others "
                "(not a leaf: return the parameters themselves)"
            )
    devices = {p.device for p in params}
    if len(devices) > 1:
        raise InputError(
            f"{what}: expected tensors on one device, got tensors on several: {devices}"
        )
    return params


def divergence(step: int, loss: float, params: list[Tensor], lr: float) -> TuningError:
    """The error for a non-finite ``loss`` at ``step``: it blames the Adam step when the
    parameters are no longer finite, the model's ``log_prob`` otherwise."""
    bad = [i for i, p in enumerate(params) if not bool(torch.isfinite(p.detach()).all())]
    if bad:
        return TuningError(
            f"the Adam step (lr={lr:g}) made tunable parameter(s) {bad} non-finite by step "
            f"{step} (loss {loss}); use a smaller lr"
        )
    size = max((float(p.detach().abs().max()) for p in params if p.numel()), default=0.0)
    hint = f" after steps with lr={lr:g}: a smaller lr may help" if size > 1e6 else ""
    return TuningError(
        f"log_prob: returned non-finite values on the minibatch of step {step} (loss {loss}); "
        f"the tunable parameters are finite, up to |θ| = {size:.3g}{hint}"
    )


@contextlib.contextmanager
def _interrupt_guard() -> Iterator[dict[str, bool]]:
    """While :func:`tune` runs in the main thread with Python's default SIGINT handler, a
    Ctrl-C is also recorded in the yielded dict, so that one swallowed by a library (torch's
    lazy imports catch everything) still stops the run at the next step."""
    import signal
    import threading

    hit = {"sigint": False}
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield hit
        return

    def handler(signum: int, frame: Any) -> None:
        hit["sigint"] = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield hit
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


# Protocol checks. The engine checks what a model returns once, on the first real call of
# each method (the first draw, the first log_prob): a probe that calls nothing extra, so a
# seeded run stays the same run. Later calls keep only the cheap per-call shape checks.

#: What ``sample(n)`` (and ``sample_from_noise``) may return, in the wording of the errors.
_SAMPLES = "a torch.Tensor of shape ({n}, ...) or an indexable batch object (see mace.Model)"
#: Containers that are not sample batches: indexing them with a tensor of indices fails.
_NOT_BATCHES = (np.ndarray, np.generic, list, tuple, dict, set, frozenset, str, bytes)


def _check_draw(x: Any, n: int, what: str = "model.sample") -> None:
    """The first draw of a run: a dense tensor of ``n`` rows, or a batch object with
    ``len`` and ``[index]`` — not a list, a tuple or a numpy array (the engine indexes
    draws with tensors of indices, and hands them to ``log_prob`` and ``task.score``)."""
    expected = _SAMPLES.format(n=n)
    if isinstance(x, Tensor):
        if x.is_nested or x.is_meta or x.layout != torch.strided:
            kind = "nested" if x.is_nested else "meta" if x.is_meta else str(x.layout)
            raise InputError(f"{what}: expected {expected}, got a {kind} tensor")
        if x.ndim == 0:
            raise InputError(f"{what}: expected {expected}, got a 0-d tensor")
        return
    cls = type(x)
    if isinstance(x, _NOT_BATCHES) or x is None or isinstance(x, (bool, int, float, complex)):
        hint = (
            " (convert it with torch.as_tensor)"
            if isinstance(x, (np.ndarray, list))
            else " (return a dataclass of tensors for several fields)"
            if isinstance(x, (tuple, dict))
            else ""
        )
        raise InputError(f"{what}: expected {expected}, got {_validate.describe(x)}{hint}")
    if not (
        callable(getattr(cls, "__len__", None)) and callable(getattr(cls, "__getitem__", None))
    ):
        raise InputError(
            f"{what}: expected {expected}, got {cls.__name__}, which lacks __len__ or __getitem__"
        )


def _check_length(x: Any, n: int, step: int, what: str = "model.sample") -> None:
    """Every draw: ``n`` samples."""
    try:
        length = int(x.shape[0]) if isinstance(x, Tensor) else len(x)
    except (TypeError, IndexError) as e:
        raise InputError(
            f"{what}: expected {_SAMPLES.format(n=n)}, got {_validate.describe(x)}"
        ) from e
    if length != n:
        raise InputError(
            f"{what}: expected {n} samples (a tensor of shape ({n}, ...)), got {length} at "
            f"step {step}"
        )


def _check_log_prob(lp: Any, n: int, context: str = "") -> None:
    """Every call: a tensor of shape ``(n,)`` (``context``: where, e.g. "the frozen prior's")."""
    if not isinstance(lp, Tensor) or lp.shape != (n,):
        where = f" ({context})" if context else ""
        raise InputError(
            f"model.log_prob: expected a tensor of shape ({n},), got "
            f"{_validate.describe(lp)}{where}"
        )


#: What ``log_prob`` must return for a gradient step, in the wording of the errors.
_LOG_PROB = (
    "a floating-point tensor of shape ({n},) that depends on model.tunable_parameters() "
    "(requires grad)"
)


def _check_graph(lp: Any, n: int) -> None:
    """The first ``log_prob`` of a gradient step: ``(n,)`` floats with an autograd graph."""
    expected = _LOG_PROB.format(n=n)
    if not isinstance(lp, Tensor) or lp.shape != (n,):
        raise InputError(f"model.log_prob: expected {expected}, got {_validate.describe(lp)}")
    if not lp.is_floating_point():
        raise InputError(f"model.log_prob: expected {expected}, got dtype {lp.dtype}")
    if not lp.requires_grad:
        raise InputError(
            f"model.log_prob: expected {expected}, got a tensor without a graph (detached, "
            "computed under no_grad, or from tensors that are not tunable)"
        )


def _check_reached(params: list[Tensor], what: str = "model.log_prob") -> None:
    """After the first backward: the gradient reached at least one tunable parameter (a
    ``log_prob`` with a graph that misses them all would leave Adam nothing to do)."""
    if all(p.grad is None for p in params):
        expected = (
            "a loss whose gradient reaches model.tunable_parameters()"
            if what == "model.nll_backward_"
            else _LOG_PROB.format(n="n")
        )
        raise InputError(
            f"{what}: expected {expected}, got a graph that reaches none of the "
            f"{len(params)} tunable parameters (their .grad is None after the backward pass)"
        )


def _check_fused_loss(loss: Any) -> None:
    """The first ``nll_backward_``: a one-element floating-point tensor (the loss)."""
    if not (isinstance(loss, Tensor) and loss.ndim == 0 and loss.is_floating_point()):
        got = _validate.describe(loss)
        if isinstance(loss, Tensor) and loss.ndim == 0:
            got = f"dtype {loss.dtype}"
        raise InputError(
            "model.nll_backward_: expected a floating-point tensor of shape () (the loss "
            f"−mean log_prob(x)), got {got}"
        )


def _as_scores(raw: Any, n: int, step: int, nan_policy: str) -> tuple[Tensor, int]:
    """Validate ``task.score`` output; returns float64 scores and the number of bad ones."""
    if isinstance(raw, Tensor):
        s = raw.detach()
        if s.is_nested or s.is_meta:
            kind = "nested" if s.is_nested else "meta (data-less)"
            raise SimulationError(f"task.score returned a {kind} tensor at step {step}")
        if s.layout != torch.strided:  # sparse
            s = s.to_dense()
        s = s.resolve_conj().resolve_neg()
    else:
        try:
            arr = np.asarray(raw)
            if not arr.dtype.isnative:  # big-endian scores: numbers all the same
                arr = arr.astype(arr.dtype.newbyteorder("="))
            s = torch.as_tensor(arr)
        except (TypeError, ValueError, RuntimeError) as e:
            raise SimulationError(
                f"task.score must return a tensor or array of shape ({n},), got "
                f"{type(raw).__name__} at step {step} ({e})"
            ) from e
    if s.shape != (n,):
        raise SimulationError(
            f"task.score returned shape {tuple(s.shape)} at step {step}; expected ({n},), "
            "one score per sample"
        )
    if s.is_complex() or not (s.is_floating_point() or s.dtype == torch.bool or _is_int(s)):
        raise SimulationError(f"task.score returned dtype {s.dtype} at step {step}")
    s = s.to(torch.float64)
    finite = torch.isfinite(s)
    bad = ~finite | (s < 0) | (s > 1)
    n_bad = int(bad.sum())
    if n_bad:
        if nan_policy == "raise":
            n_nan = int(torch.isnan(s).sum())
            n_inf = int(torch.isinf(s).sum())
            raise SimulationError(
                f"task.score returned {n_bad} bad scores of {n} at step {step}: {n_nan} NaN, "
                f"{n_inf} inf, {n_bad - n_nan - n_inf} outside [0, 1]; scores must be finite "
                "and in [0, 1] (pass nan_policy='zero' to count them as 0)"
            )
        s = s.masked_fill(bad, 0.0)
    return s, n_bad


def _is_int(t: Tensor) -> bool:
    return not t.is_floating_point() and not t.is_complex() and t.dtype != torch.bool


def _index_stream(gen: torch.Generator, n: int, batch: int, rows: int) -> Tensor:
    """``rows`` minibatches of ``batch`` indices from concatenated random permutations of n."""
    need = rows * batch
    perms = [torch.randperm(n, generator=gen) for _ in range(-(-need // n))]
    return torch.cat(perms)[:need].view(rows, batch)


def _derived_seed(seed: int, stream: int) -> int:
    """A seed for an auxiliary generator, decorrelated from ``seed`` itself.

    Two mt19937 generators seeded alike produce the same bits: the minibatch permutations
    would then be correlated with the samples (and bias the fit). SeedSequence mixes them.
    """
    state = np.random.SeedSequence([seed % 2**64, stream]).generate_state(1, np.uint64)
    return int(state[0])


@contextlib.contextmanager
def _seeded(seed: int, device: torch.device) -> Iterator[None]:
    """Seed torch's CPU generator (and ``device``'s, if CUDA) without leaking the state."""
    cuda = device.type == "cuda"
    index = (
        (device.index if device.index is not None else torch.cuda.current_device()) if cuda else 0
    )
    with torch.random.fork_rng(devices=[index] if cuda else []):
        torch.random.default_generator.manual_seed(seed)
        if cuda:
            with torch.cuda.device(index):
                torch.cuda.manual_seed(seed)
        yield


@contextlib.contextmanager
def _torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads (``None``: unchanged)."""
    before = torch.get_num_threads()
    if n is None or n == before:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _to_cpu(obj: Any) -> tuple[Any, bool]:
    """``obj`` on the CPU and whether it could be moved (tensors, dataclasses, ``.cpu()``)."""
    if isinstance(obj, Tensor):
        return obj.detach().cpu(), True
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {
            f.name: getattr(obj, f.name).detach().cpu()
            for f in dataclasses.fields(obj)
            if f.init and isinstance(getattr(obj, f.name), Tensor)
        }
        return dataclasses.replace(obj, **changes), True
    mover = getattr(obj, "cpu", None)
    if callable(mover):
        return mover(), True
    return obj, False


def _concat(items: list[Any]) -> Any:
    """Concatenate sample batches; TypeError when the type does not allow it."""
    first = items[0]
    if len(items) == 1:
        return first
    if isinstance(first, Tensor):
        return torch.cat(items)
    cat = getattr(type(first), "cat", None)
    if callable(cat):
        return cat(items)
    if dataclasses.is_dataclass(first) and not isinstance(first, type):
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(first):
            if not f.init:
                continue
            values = [getattr(i, f.name) for i in items]
            if all(isinstance(v, Tensor) for v in values):
                changes[f.name] = torch.cat(values)
            elif all(v is values[0] for v in values):
                continue
            elif f.default is not dataclasses.MISSING:
                changes[f.name] = f.default  # e.g. a per-draw cache that no longer applies
            elif f.default_factory is not dataclasses.MISSING:
                changes[f.name] = f.default_factory()
            else:
                raise TypeError(f"field {f.name!r} differs between batches")
        return dataclasses.replace(first, **changes)
    raise TypeError(f"cannot concatenate {type(first).__name__}")

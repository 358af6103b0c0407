""":func:`tune`, the entry point of the engine: it checks its arguments
(:mod:`~mace.inference.arguments`), runs the method's runner (:mod:`~mace.inference.methods`)
once or ``restarts`` times (:mod:`~mace.inference.restarts`), and returns a
:class:`~mace.inference.result.TuneResult`.
"""

from __future__ import annotations

import copy
import time
from typing import Any

import torch

from mace.errors import InputError, SimulationError
from mace.inference import runtime
from mace.inference.arguments import INT_ARGUMENTS, resolve_arguments
from mace.inference.best import BestBuffer
from mace.inference.checks import check_duck, qualname, tunable
from mace.inference.diagnostics import Diagnostics
from mace.inference.history import History
from mace.inference.methods import METHODS, MethodSpec, Setup
from mace.inference.protocols import Callback, Method, Model, NanPolicy, Task
from mace.inference.restarts import Failed, run_restarts, slimmed
from mace.inference.result import TuneResult
from mace.inference.runtime import interrupt_guard
from mace.schedule import Schedule

__all__ = ["own_model_unit", "tune", "tune_unit"]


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
    acceptance: float = 0.95,
    check_samples: int | None = None,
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
    ``batch``, ``resample_every``, ``lr`` are validated but unused (``resample_every`` and
    ``lr`` need not be given); the threshold column uses ⌊quantile·samples⌋.

    ``method="subset"``: inference rather than optimisation — subset simulation
    (:mod:`mace.inference.subset`). The model must map standard-normal noise to samples (the
    optional noise protocol: ``noise_dim`` and ``sample_from_noise(eps)``). A population of
    ``samples`` prior draws climbs intermediate levels γ_t = min(``level``, the (1 − p0)
    quantile of its scores); at each level the survivors seed ``samples`` chains that make
    ``moves`` preconditioned Crank–Nicolson moves ε' = √(1−β²)·ε + β·ξ in the noise, accepted
    when S(ε') ≥ γ_t (β adapted towards an acceptance of 0.3). The moves leave the prior
    restricted to {S ≥ γ_t} invariant, so the final population follows the prior conditioned
    on S ≥ ``level`` — not the score's mode. It stops at ``level``, when the levels stall
    (reported, never silently: ``result.reached`` is False and ``result.message`` says
    "level not reached: final level …"), or when ``simulations`` run out (default: as many
    as the MACE schedule, ``samples · ⌈steps / resample_every⌉``, when ``steps`` and
    ``resample_every`` are given or scheduled; 100 · ``samples`` otherwise). The population
    is ``result.population``; the tuned model is then fitted to it by its own log-likelihood
    with the Adam steps MACE makes on elites: ``steps`` steps on minibatches of
    ⌊quantile · batch⌋ population members. Subset simulation needs only ``level``:
    ``tune(model, task, method="subset", level=0.7)`` runs a population of 1000 and fits
    with ``steps=500``, ``quantile=0.5``, ``batch=samples // 2``, ``lr=1e-3``
    (:mod:`mace.inference.methods` lists every method's defaults). The fit is then checked
    against the task: while fewer than ``acceptance`` of a draw of ``check_samples`` score at
    or above the final level, a model that can (``scale_spread_``, the latent priors) narrows
    its spread; ``result.model_check`` reports it.

    Args:
        model: a :class:`Model`; never modified (a deep copy is tuned).
        task: a :class:`Task`.
        schedule: a :class:`~mace.Schedule` (e.g. a domain's ``schedule``) supplying
            ``steps``, ``samples``, ``resample_every``, ``batch``, ``quantile`` and ``lr``;
            any of them given as a keyword overrides it. Without a schedule, ``"mace"`` and
            ``"is"`` need all but ``batch``; ``"best"`` and ``"subset"`` have defaults for
            the settings they do not use or use only for the fit (see ``method="subset"``).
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
        acceptance: ``"subset"``: the fraction of the fitted model's samples that must score
            at or above the final level, in [0, 1] (default 0.95; 0: the check only reports).
        check_samples: ``"subset"``: the draw that checks the fit, per round (default
            ``samples``; 0: no check). Its simulations are counted apart.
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
    check_duck(model, "model", ("sample", "log_prob", "tunable_parameters"))
    check_duck(task, "task", ("score",))
    args = resolve_arguments(
        schedule=schedule, steps=steps, samples=samples, resample_every=resample_every,
        batch=batch, quantile=quantile, lr=lr, method=method, level=level, seed=seed,
        progress=progress, callback=callback, nan_policy=nan_policy,
        update_threads=update_threads, p0=p0, moves=moves, simulations=simulations,
        acceptance=acceptance, check_samples=check_samples, restarts=restarts,
    )  # fmt: skip
    seed, restarts = args.pop("seed"), args.pop("restarts")
    if restarts > 1:
        return run_restarts(model, task, seed, restarts, args, executor, tune_unit)
    spec = METHODS[args["method"]]
    config: dict[str, Any] = {
        **{k: args[k] for k in (*INT_ARGUMENTS, "quantile", "lr", "method", "level")},
        "seed": seed,
        "nan_policy": args["nan_policy"],
        "model_class": qualname(model),
        "task_class": qualname(task),
        **{k: args[k] for k in spec.config},
    }
    copies: list[Any] = []
    t0 = time.perf_counter()
    with interrupt_guard() as guard:
        try:
            runtime.warm_up()  # torch's lazy optimiser imports, before the run's clock starts
            return _run(model, task, guard, config, copies, spec, dict(args, seed=seed))
        except KeyboardInterrupt:  # before the loop could catch it: the copies, the set-up
            return TuneResult(
                model=copies[0] if copies else copy.deepcopy(model),
                history=History.empty(),
                interrupted=True,
                stopped_early=False,
                method=spec.name,
                config=config,
                timings={"total": time.perf_counter() - t0},
                best_buffer=BestBuffer(args["samples"]),
            )


def _run(
    model: Any,
    task: Any,
    guard: dict[str, bool],
    config: dict[str, Any],
    copies: list[Any],
    spec: MethodSpec,
    a: dict[str, Any],
) -> TuneResult:
    """The body of :func:`tune` once its arguments are checked (``a``: those of
    :func:`~mace.inference.arguments.resolve_arguments`); ``copies`` receives the tuned copy
    as soon as it exists."""
    try:
        tuned = copy.deepcopy(model)
    except Exception as e:  # noqa: BLE001 - any failure means the model cannot be tuned
        raise InputError(f"model: must support copy.deepcopy ({type(e).__name__}: {e})") from e
    copies.append(tuned)
    params = tunable(tuned, require_grad=spec.tunes)
    device = params[0].device if params else torch.device("cpu")
    # a frozen copy of the model as given: IS weights its samples with it, and every method
    # measures its ESS and KL to the prior against it
    frozen = copy.deepcopy(model) if spec.keeps_prior else None
    diagnostics = Diagnostics(tuned, frozen, task, a["level"])
    runner = spec.build(Setup(tuned, task, frozen, params, device, diagnostics), a)
    runner.guard = guard
    runner.run()
    outcome = getattr(runner, "outcome", None)
    return TuneResult(
        model=tuned,
        history=runner.history(),
        interrupted=runner.interrupted,
        stopped_early=runner.stopped_early,
        method=spec.name,
        config=config,
        timings=runner.timings(),
        best_buffer=runner.best,
        subset=outcome() if callable(outcome) else None,
    )


def tune_unit(model: Any, item: tuple[Any, int, dict[str, Any], bool, bool]) -> Any:
    """One :func:`tune` run, the unit an executor runs. ``item`` is ``(task, seed, kwargs,
    catch, slim)``: with ``catch``, a task's own bad input or scores become a
    :class:`~mace.inference.restarts.Failed` instead of stopping the other runs; with
    ``slim``, the tuned model travels back as a :class:`~mace.inference.restarts.Delta`
    against ``model``."""
    task, seed, kwargs, catch, slim = item
    try:
        result = tune(model, task, seed=seed, restarts=1, **kwargs)
    except (SimulationError, InputError) as e:
        if not catch:
            raise
        return Failed(e)
    return slimmed(result, model) if slim else result


def own_model_unit(_shared: Any, item: tuple[Any, ...]) -> Any:
    """:func:`tune_unit` for a task that brings its own model (``tune_many`` given one
    model per task): ``item`` is ``(model, task, seed, kwargs, catch)``; the tuned model
    travels back whole."""
    model, task, seed, kwargs, catch = item
    return tune_unit(model, (task, seed, kwargs, catch, False))

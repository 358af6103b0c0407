"""Many tunings at once: :func:`tune_many` over observations, on any executor
(:mod:`mace.executors`), with per-observation checkpoints (:mod:`mace._checkpoints`); the
``restarts`` of :func:`mace.tune` are :mod:`mace.inference.restarts`.

A campaign tunes one prior to many tasks (one per observation). Every task is tuned with its
own seed on a fresh copy of the prior; the runs share nothing, so they can run in this
process or as Ray tasks, with the same results. With ``checkpoint_dir`` every finished
observation is saved at once, and a campaign restarted with the same arguments loads what
is done instead of tuning it again.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from mace import _validate as v
from mace._checkpoints import Checkpoint, CheckpointError
from mace.executors import WorkerLost, get_executor
from mace.inference.arguments import resolve_arguments
from mace.inference.checks import check_duck
from mace.inference.restarts import Failed, arrived, combine_restarts, restart_seeds
from mace.inference.tune import own_model_unit, tune_unit

__all__ = ["Campaign", "CheckpointError", "tune_many"]

log = logging.getLogger("mace.campaign")


class Campaign(list):  # type: ignore[type-arg]
    """What :func:`tune_many` returns: a list with one entry per task, in task order — its
    :class:`~mace.TuneResult`, or None when the observation failed or was not finished.

    Attributes:
        errors: ``{task index: exception}`` of the observations that failed (a
            :class:`~mace.SimulationError` or :class:`~mace.InputError` raised by the task,
            or :class:`~mace.executors.WorkerLost`).
        interrupted: True when Ctrl-C stopped the campaign; the finished entries are kept.
        resumed: indices loaded from ``checkpoint_dir`` instead of tuned.
        executor: the executor's name.
        timings: ``total`` seconds of the campaign and ``tuning``: the sum of the tunings'
            own times (more than ``total`` when they ran in parallel).
    """

    def __init__(
        self,
        results: Iterable[Any],
        *,
        errors: dict[int, BaseException],
        interrupted: bool,
        resumed: list[int],
        executor: str,
        timings: dict[str, float],
    ) -> None:
        super().__init__(results)
        self.errors = errors
        self.interrupted = interrupted
        self.resumed = resumed
        self.executor = executor
        self.timings = timings

    @property
    def completed(self) -> list[int]:
        """Indices of the tasks that have a result."""
        return [i for i, r in enumerate(self) if r is not None]

    def __repr__(self) -> str:
        flags = ", interrupted" if self.interrupted else ""
        failed = f", {len(self.errors)} failed" if self.errors else ""
        resumed = f", {len(self.resumed)} resumed" if self.resumed else ""
        return (
            f"Campaign({len(self.completed)}/{len(self)} done{failed}{resumed}{flags}, "
            f"executor={self.executor!r}, time={self.timings.get('total', math.nan):.2f}s)"
        )


# --------------------------------------------------------------------------------------------
# tune_many
# --------------------------------------------------------------------------------------------


def tune_many(
    model: Any,
    tasks: Sequence[Any],
    *,
    executor: Any = None,
    seeds: Sequence[int] | None = None,
    checkpoint_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    **tune_kwargs: Any,
) -> Campaign:
    """Tune ``model`` to every task (one per observation): one :class:`~mace.TuneResult`
    per task, in task order.

    Each task is tuned by :func:`mace.tune` on a fresh copy of ``model``, with its seed
    (``seeds[i]``, default ``i``) and ``tune_kwargs`` (``schedule=``, ``method=``,
    ``restarts=``, …; checked before anything runs). With ``restarts=R`` the R runs of every
    task are spread over the executor too.

    Args:
        model: the prior, a :class:`mace.Model`; never modified. Or a sequence of models,
            one per task — a conditional prior conditioned on each task's observation
            (``[priors.load("panda-pose", target=t, orientation=o) for ...]``); each task is
            then tuned from its own model (no ``checkpoint_dir`` then: a campaign's folder
            records one prior).
        tasks: the tasks, a :class:`mace.Task` per observation.
        executor: ``None`` or ``"serial"`` (in this process), ``"ray"`` (needs
            ``pip install "mace[ray]"``: joins ``RAY_ADDRESS`` or an initialised Ray, else
            starts a local one), or an executor object such as
            ``mace.executors.RayExecutor(address="ray://head:10001", cpus_per_task=2)``. On
            Ray the prior goes once through the object store and each task is a Ray task
            whose torch and Rust-core threads are set to its CPUs. Results are the same as
            serial's (tensor-equal on the CPU with the same thread counts).
        seeds: one seed per task (default ``0, 1, …``).
        checkpoint_dir: save each finished observation there at once
            (:meth:`~mace.TuneResult.save`, ``obs-00000`` …, under a ``campaign.json``
            recording the arguments and the content digests of the prior and of every task).
            A campaign restarted with the same arguments — in this process or another —
            loads what is done and tunes the rest, with the same results; a directory
            written with other arguments or for another prior is refused
            (:class:`CheckpointError`). The folder is locked while the campaign runs: a
            second driver on it is refused, naming the pid that holds it (the lock goes with
            its process, even after ``kill -9``). A saved observation that is damaged,
            unfinished, a file or a link, or another observation's save, is tuned again
            with a warning (logger ``mace.campaign``). Leftovers of a killed driver are
            removed; nothing is ever written through a link in the folder. Tasks must be
            digestable: mace's own are; a task of your own is known by its fields (arrays,
            tensors, numbers, strings, dataclasses, ...), or by its ``digest()`` /
            ``__mace_digest__()`` method when it holds something without content (a lambda).
        progress: one progress bar over the observations (the tunings show none).
        **tune_kwargs: :func:`mace.tune`'s keyword arguments, except ``seed`` (use
            ``seeds``) and ``progress``.

    Returns:
        a :class:`Campaign`: the results; ``errors`` of the observations whose task raised
        :class:`~mace.SimulationError` or :class:`~mace.InputError` (each also logged with
        its index; the others complete); ``interrupted`` after Ctrl-C, which cancels the
        outstanding runs and keeps what finished.

    Raises:
        InputError: a bad argument, named (``tasks``, ``seeds``, a ``tune`` keyword).
        CheckpointError: ``checkpoint_dir`` holds another campaign, is in use by another
            driver, cannot take a task (one without a digest), or cannot be written. A save
            that fails during the campaign (a full disk: the message names the folder and
            the errno, e.g. ``ENOSPC``) stops it: the runs not yet finished are cancelled,
            and the error's ``campaign`` holds every result tuned so far — the one whose
            save failed included — marked ``interrupted``; the saved ones are on disk, and a
            restart once there is room resumes from them.
    """
    tasks = list(tasks) if not isinstance(tasks, (str, bytes)) else [tasks]
    if not tasks:
        raise v.fail("tasks", "at least one task", tasks)
    if isinstance(model, (list, tuple)):
        if len(model) != len(tasks):
            raise v.fail("model", f"one model or {len(tasks)} models, one per task", len(model))
        if checkpoint_dir is not None:
            raise v.fail("checkpoint_dir", "None when each task has its own model", checkpoint_dir)
        for m in model:
            check_duck(m, "model", ("sample", "log_prob", "tunable_parameters"))
        model = list(model)
    else:
        check_duck(model, "model", ("sample", "log_prob", "tunable_parameters"))
    for t in tasks:
        check_duck(t, "tasks", ("score",))
    for name in ("seed", "executor"):
        if name in tune_kwargs:
            raise v.fail(name, "not a tune_many keyword (use seeds=, executor=)", name)
    n = len(tasks)
    if seeds is None:
        seeds = list(range(n))
    else:
        if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Iterable):
            raise v.fail("seeds", f"{n} integer seeds, one per task", seeds)
        seeds = [v.seed("seeds", s) for s in seeds]
        if len(seeds) != n:
            raise v.fail("seeds", f"{n} seeds, one per task", f"{len(seeds)} seeds")
    args = resolve_arguments(**tune_kwargs, progress=False)
    args.pop("seed")
    restarts = args.pop("restarts")
    ex = get_executor(executor)
    ckpt = None
    if checkpoint_dir is not None:
        ckpt = Checkpoint(Path(checkpoint_dir), model, tasks, seeds, restarts, args)
    try:
        return _run(model, tasks, seeds, restarts, args, ex, ckpt, progress)
    finally:
        if ckpt is not None:
            ckpt.close()


def _run(
    model: Any,
    tasks: list[Any],
    seeds: list[int],
    restarts: int,
    args: dict[str, Any],
    ex: Any,
    ckpt: Checkpoint | None,
    progress: bool,
) -> Campaign:
    """The body of :func:`tune_many`, its arguments checked (and ``checkpoint_dir`` locked)."""
    from tqdm.auto import tqdm

    n = len(tasks)
    t0 = time.perf_counter()
    results: list[Any] = [None] * n
    errors: dict[int, BaseException] = {}
    resumed = []
    if ckpt is not None:
        for i in range(n):
            results[i] = ckpt.load(i, model)
            if results[i] is not None:
                resumed.append(i)
    todo = [i for i in range(n) if results[i] is None]
    run_seeds = {i: restart_seeds(seeds[i], restarts) for i in todo}
    units = [(i, r) for i in todo for r in range(restarts)]
    slim = ex.name != "serial"
    own = isinstance(model, list)  # one model per task
    items: list[Any] = [
        (model[i], tasks[i], run_seeds[i][r], args, True)
        if own
        else (tasks[i], run_seeds[i][r], args, True, slim)
        for i, r in units
    ]
    parts: dict[int, dict[int, Any]] = {i: {} for i in todo}
    interrupted = False
    unsaved: CheckpointError | None = None
    bar = tqdm(total=n, initial=n - len(todo), desc=f"tune_many ({ex.name})", disable=not progress)
    stream = ex.map(own_model_unit, items) if own else ex.map(tune_unit, items, shared=model)
    try:
        for u, value in stream:
            i, r = units[u]
            if isinstance(value, (Failed, WorkerLost)):
                error = value.error if isinstance(value, Failed) else value
                if i not in errors:
                    errors[i] = error
                    log.warning("observation %d failed: %s: %s", i, type(error).__name__, error)
                    bar.update(1)
                continue
            if value.interrupted:  # Ctrl-C inside a serial tuning: it returned early
                interrupted = True
                break
            parts[i][r] = value if own else arrived(value, model)
            if len(parts[i]) == restarts and i not in errors:
                runs = [parts[i][k] for k in range(restarts)]
                del parts[i]
                results[i] = runs[0] if restarts == 1 else combine_restarts(runs, run_seeds[i])
                bar.update(1)
                if ckpt is not None:
                    try:
                        ckpt.save(i, results[i], model)
                    except CheckpointError as e:  # a full disk: stop, keep what is tuned
                        unsaved, interrupted = e, True
                        break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stream.close()  # cancels what has not finished
        bar.close()
    done = [r for r in results if r is not None]
    campaign = Campaign(
        results,
        errors=errors,
        interrupted=interrupted,
        resumed=resumed,
        executor=ex.name,
        timings={
            "total": time.perf_counter() - t0,
            "tuning": float(sum(r.timings.get("restarts_total", r.timings["total"]) for r in done)),
        },
    )
    if unsaved is not None:
        unsaved.campaign = campaign
        kept = len(done)
        unsaved.args = (
            f"{unsaved.args[0]}; the campaign stopped: its {kept} result(s) tuned so far are "
            "in this error's .campaign (the saved ones also on disk)",
            *unsaved.args[1:],
        )
        raise unsaved
    return campaign

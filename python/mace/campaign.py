"""Many tunings at once: :func:`tune_many` over observations, and the ``restarts`` of
:func:`mace.tune`, on any executor (:mod:`mace.executors`), with per-observation checkpoints.

A campaign tunes one prior to many tasks (one per observation). Every task is tuned with its
own seed on a fresh copy of the prior; the runs share nothing, so they can run in this
process or as Ray tasks, with the same results. With ``checkpoint_dir`` every finished
observation is saved at once, and a campaign restarted with the same arguments loads what
is done instead of tuning it again.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from torch import Tensor

from mace import _saves
from mace import _validate as v
from mace.errors import FormatError, InputError, SimulationError
from mace.executors import WorkerLost, get_executor

__all__ = ["Campaign", "CheckpointError", "tune_many"]

log = logging.getLogger("mace.campaign")

#: The layout of ``checkpoint_dir`` (see :func:`tune_many`).
CHECKPOINT_FORMAT = 1
_CAMPAIGN_FILE = "campaign.json"


class CheckpointError(FormatError):
    """``checkpoint_dir`` holds another campaign (other arguments), or no campaign at all."""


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
# One tuning (the unit an executor runs) and restarts
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Failed:
    error: BaseException


@dataclasses.dataclass(frozen=True)
class _Delta:
    """A tuned model on its way back from a worker: the ``state_dict`` entries that differ
    from the prior's (the prior's frozen parts are not sent back)."""

    kind: str
    tensors: dict[str, Tensor]


def _tune_unit(model: Any, item: tuple[Any, int, dict[str, Any], bool, bool]) -> Any:
    """One :func:`mace.tune` run. With ``catch``, a task's own bad input or scores become a
    :class:`_Failed` instead of stopping the other runs; with ``slim``, the tuned model
    travels back as a :class:`_Delta` against ``model``."""
    from mace.tuning import tune

    task, seed, kwargs, catch, slim = item
    try:
        result = tune(model, task, seed=seed, restarts=1, **kwargs)
    except (SimulationError, InputError) as e:
        if not catch:
            raise
        return _Failed(e)
    if slim:
        kind, tensors, partial = _saves.model_delta(result.model, model)
        if partial:
            result.model = _Delta(kind, tensors)
    return result


def _arrived(result: Any, prior: Any) -> Any:
    """A result from :func:`_tune_unit` with its tuned model rebuilt on a copy of ``prior``."""
    if isinstance(result.model, _Delta):
        model = copy.deepcopy(prior)
        _saves.restore_model(model, result.model.kind, result.model.tensors, partial=True)
        result.model = model
    return result


def restart_seeds(seed: int, restarts: int) -> list[int]:
    """The seeds of ``restarts`` independent runs: ``seed`` first, then derived ones."""
    from mace.tuning import _derived_seed

    return [seed] + [_derived_seed(seed, 1000 + r) for r in range(1, restarts)]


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
    model: Any, task: Any, seed: int, restarts: int, kwargs: dict[str, Any], executor: Any
) -> Any:
    """``mace.tune(..., restarts=R, executor=...)``: the R runs on the executor."""
    seeds = restart_seeds(seed, restarts)
    ex = get_executor(executor)
    items = [(task, sd, kwargs, False, ex.name != "serial") for sd in seeds]
    runs: list[Any] = [None] * restarts
    for i, run in ex.map(_tune_unit, items, shared=model):
        if isinstance(run, WorkerLost):
            raise run
        runs[i] = _arrived(run, model)
    return combine_restarts(runs, seeds)


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(e) for k, e in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(e) for e in x]
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return repr(x)


class _Checkpoint:
    """``checkpoint_dir``: ``campaign.json`` (the arguments' digests) and one
    :meth:`~mace.TuneResult.save` directory per finished observation, ``obs-00000``, …"""

    def __init__(
        self,
        root: Path,
        model: Any,
        tasks: Sequence[Any],
        seeds: Sequence[int],
        restarts: int,
        kwargs: dict[str, Any],
    ) -> None:
        self.root = root
        public = {k: x for k, x in kwargs.items() if k not in ("progress", "callback")}
        self.manifest = {
            "format": f"mace-campaign/{CHECKPOINT_FORMAT}",
            "tasks": len(tasks),
            "seeds": list(seeds),
            "restarts": restarts,
            "arguments": _jsonable(public),
            "digests": {
                "tune arguments": _saves.content_digest(public),
                "prior": _saves.content_digest(_saves.model_state(model)[1])
                + f":{type(model).__module__}.{type(model).__qualname__}",
                "tasks": [_saves.content_digest(t) for t in tasks],
            },
        }
        self._open()

    def _open(self) -> None:
        file = self.root / _CAMPAIGN_FILE
        if file.is_file():
            try:
                old = json.loads(file.read_text())
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise CheckpointError(f"{file}: not valid JSON ({e})", path=str(file)) from e
            differ = self._differences(old)
            if differ:
                raise CheckpointError(
                    f"checkpoint_dir: {str(self.root)!r} holds a campaign with other "
                    f"arguments ({'; '.join(differ)}); use another directory, or delete it "
                    "to start over",
                    path=str(file),
                )
            return
        if self.root.exists():
            if not self.root.is_dir():
                raise CheckpointError(
                    f"checkpoint_dir: {str(self.root)!r} exists and is not a directory"
                )
            if any(self.root.iterdir()):
                raise CheckpointError(
                    f"checkpoint_dir: {str(self.root)!r} is a non-empty directory without "
                    f"{_CAMPAIGN_FILE}: not a campaign checkpoint"
                )
        self.root.mkdir(parents=True, exist_ok=True)
        tmp = self.root / f".{_CAMPAIGN_FILE}.tmp"
        tmp.write_text(json.dumps(self.manifest, indent=1) + "\n")
        os.replace(tmp, file)

    def _differences(self, old: Any) -> list[str]:
        if not isinstance(old, dict) or old.get("format") != self.manifest["format"]:
            return [f"format {old.get('format') if isinstance(old, dict) else old!r}"]
        new = self.manifest
        out = []
        if old.get("tasks") != new["tasks"]:
            out.append(f"{old.get('tasks')} tasks, now {new['tasks']}")
        if old.get("seeds") != new["seeds"]:
            out.append("the seeds differ")
        if old.get("restarts") != new["restarts"]:
            out.append(f"restarts {old.get('restarts')}, now {new['restarts']}")
        od, nd = old.get("digests", {}), new["digests"]
        for key in ("tune arguments", "prior"):
            if od.get(key) != nd[key]:
                out.append(f"the {key} differ")
        if old.get("tasks") == new["tasks"]:
            old_tasks = list(od.get("tasks", []))[: len(nd["tasks"])]
            bad = [
                i for i, (a, b) in enumerate(zip(old_tasks, nd["tasks"], strict=False)) if a != b
            ]
            if bad:
                out.append(f"tasks {bad[:8]} differ")
        return out

    def folder(self, i: int) -> Path:
        return self.root / f"obs-{i:05d}"

    def load(self, i: int, model: Any) -> Any:
        """The saved result of task ``i``, or None when there is none (or it is damaged:
        then it is tuned again)."""
        from mace.tuning import TuneResult

        folder = self.folder(i)
        if not (folder / _saves.META_FILE).is_file():
            return None
        try:
            return TuneResult.load(folder, copy.deepcopy(model))
        except InputError as e:
            log.warning("observation %d: its checkpoint cannot be read (%s); tuning it again", i, e)
            return None

    def save(self, i: int, result: Any, prior: Any) -> None:
        """Save task ``i``'s result; a ``state_dict`` model as its difference from the prior
        (whose digest ``campaign.json`` holds)."""
        _saves.save_result(result, self.folder(i), base=prior)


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
        model: the prior, a :class:`mace.Model`; never modified.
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
            recording the arguments). A campaign restarted with the same arguments loads
            what is done and tunes the rest, with the same results; a directory written with
            other arguments is refused (:class:`CheckpointError`).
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
        CheckpointError: ``checkpoint_dir`` holds another campaign.
    """
    from tqdm.auto import tqdm

    from mace.tuning import _check_duck, resolve_arguments

    _check_duck(model, "model", ("sample", "log_prob", "tunable_parameters"))
    tasks = list(tasks) if not isinstance(tasks, (str, bytes)) else [tasks]
    if not tasks:
        raise v.fail("tasks", "at least one task", tasks)
    for t in tasks:
        _check_duck(t, "tasks", ("score",))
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
        ckpt = _Checkpoint(Path(checkpoint_dir), model, tasks, seeds, restarts, args)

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
    items = [(tasks[i], run_seeds[i][r], args, True, slim) for i, r in units]
    parts: dict[int, dict[int, Any]] = {i: {} for i in todo}
    interrupted = False
    bar = tqdm(total=n, initial=n - len(todo), desc=f"tune_many ({ex.name})", disable=not progress)
    stream = ex.map(_tune_unit, items, shared=model)
    try:
        for u, value in stream:
            i, r = units[u]
            if isinstance(value, (_Failed, WorkerLost)):
                error = value.error if isinstance(value, _Failed) else value
                if i not in errors:
                    errors[i] = error
                    log.warning("observation %d failed: %s: %s", i, type(error).__name__, error)
                    bar.update(1)
                continue
            if value.interrupted:  # Ctrl-C inside a serial tuning: it returned early
                interrupted = True
                break
            parts[i][r] = _arrived(value, model)
            if len(parts[i]) == restarts and i not in errors:
                runs = [parts[i][k] for k in range(restarts)]
                del parts[i]
                results[i] = runs[0] if restarts == 1 else combine_restarts(runs, run_seeds[i])
                if ckpt is not None:
                    ckpt.save(i, results[i], model)
                bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        stream.close()  # cancels what has not finished
        bar.close()
    done = [r for r in results if r is not None]
    return Campaign(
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

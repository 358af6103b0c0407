"""Where independent runs execute: in this process (``"serial"``) or on a Ray cluster.

An executor maps a function over items and yields ``(index, value)`` as the calls finish.
Every call gets the same read-only ``shared`` object first (the prior); Ray ships it once
through the object store. :func:`mace.tune_many`, the ``restarts`` of :func:`mace.tune`
and :meth:`mace.domains.Domain.evaluate` take an ``executor=``: ``None`` or ``"serial"``,
``"ray"``, or an executor object (e.g. ``RayExecutor(address=..., cpus_per_task=2)``).

mace writes no scheduler of its own: :class:`RayExecutor` submits Ray tasks, at most two per
CPU of the cluster at a time (Ray's pattern for bounding pending tasks), and gathers them with
``ray.wait``; Ray retries a task whose worker process died (``max_retries``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, runtime_checkable

from mace import _validate

__all__ = ["Executor", "RayExecutor", "SerialExecutor", "WorkerLost", "get_executor"]


class WorkerLost(RuntimeError):
    """A Ray task whose worker process died more often than ``max_retries`` allowed."""


@runtime_checkable
class Executor(Protocol):
    """What :func:`mace.tune_many` needs of an executor."""

    #: The name shown in progress bars and reports (``"serial"``, ``"ray"``).
    name: str

    def map(
        self, fn: Callable[[Any, Any], Any], items: Sequence[Any], shared: Any = None
    ) -> Iterator[tuple[int, Any]]:
        """Yield ``(i, fn(shared, items[i]))`` for every item, as each finishes.

        ``fn`` must not modify ``shared`` (on Ray every task gets its own copy). Closing the
        iterator early (an exception, Ctrl-C) cancels what has not finished. An exception
        raised by ``fn`` propagates."""
        ...


class SerialExecutor:
    """Runs every call in this process, in order (``fn`` must leave ``shared`` as it is)."""

    name = "serial"

    def map(
        self, fn: Callable[[Any, Any], Any], items: Sequence[Any], shared: Any = None
    ) -> Iterator[tuple[int, Any]]:
        for i, item in enumerate(items):
            yield i, fn(shared, item)

    def __repr__(self) -> str:
        return "SerialExecutor()"


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as e:
        raise ImportError(
            "executor='ray' needs Ray: pip install 'mace[ray]' (or pip install ray)"
        ) from e
    return ray


def _call_in_worker(fn: Callable[[Any, Any], Any], shared: Any, item: Any, cpus: int) -> Any:
    """The body of every Ray task: match torch's and the Rust core's threads to the CPUs Ray
    gave the task, then call ``fn``."""
    import torch

    from mace.scoring import set_num_threads

    if torch.get_num_threads() != cpus:
        torch.set_num_threads(cpus)
    set_num_threads(cpus)
    return fn(shared, item)


class RayExecutor:
    """Runs every call as a Ray task.

    Args:
        address: the cluster to join (``ray.init(address=...)``); default ``RAY_ADDRESS``
            when set. Without either, a Ray already initialised in this process is used,
            and otherwise a local instance is started (kept for later calls; it stops with
            this process or ``ray.shutdown()``).
        cpus_per_task: CPUs each task asks for; its torch and Rust-core threads are set to it.
        max_retries: how often Ray reruns a task whose worker process died. A task still
            lost after that yields a :class:`WorkerLost` as its value.
        init_kwargs: further ``ray.init`` arguments (e.g. ``num_cpus`` for a local start,
            ``runtime_env``).
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        *,
        cpus_per_task: int = 1,
        max_retries: int = 3,
        init_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if address is not None and not isinstance(address, str):
            raise _validate.fail("address", "a Ray address string or None", address)
        self.address = address
        self.cpus_per_task = _validate.positive_int("cpus_per_task", cpus_per_task)
        self.max_retries = _validate.nonneg_int("max_retries", max_retries)
        self.init_kwargs = dict(init_kwargs or {})

    def __repr__(self) -> str:
        return (
            f"RayExecutor(address={self.address!r}, cpus_per_task={self.cpus_per_task}, "
            f"max_retries={self.max_retries})"
        )

    def connect(self) -> Any:
        """Join or start Ray (see the class doc); returns the ``ray`` module."""
        ray = _import_ray()
        if ray.is_initialized():
            return ray
        address = self.address or os.environ.get("RAY_ADDRESS") or None
        kwargs = dict(self.init_kwargs)
        if address is None:
            kwargs.setdefault("include_dashboard", False)
        ray.init(address=address, **kwargs)
        if address is None:
            _watch_local_ray(ray)
        return ray

    def map(
        self, fn: Callable[[Any, Any], Any], items: Sequence[Any], shared: Any = None
    ) -> Iterator[tuple[int, Any]]:
        ray = self.connect()
        remote = ray.remote(
            num_cpus=self.cpus_per_task, max_retries=self.max_retries, retry_exceptions=False
        )(_call_in_worker)
        shared_ref = ray.put(shared)  # once, through the object store
        queue = iter(enumerate(items))
        pending: dict[Any, int] = {}

        def submit() -> None:
            # Ray's pattern for a bounded number of pending tasks: two per CPU of the
            # cluster (asked again each time, so that a growing cluster gets more)
            cpus = ray.cluster_resources().get("CPU", 0.0)
            window = 2 * max(1, int(cpus // self.cpus_per_task))
            while len(pending) < window:
                nxt = next(queue, None)
                if nxt is None:
                    return
                i, item = nxt
                pending[remote.remote(fn, shared_ref, item, self.cpus_per_task)] = i

        try:
            submit()
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    i = pending.pop(ref)
                    try:
                        value = ray.get(ref)
                    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError) as e:
                        value = WorkerLost(
                            f"the worker running this task died {self.max_retries + 1} time(s) "
                            f"({type(e).__name__})"
                        )
                    yield i, value
                submit()
        finally:
            # Stopped early (Ctrl-C, an error): the items not yet submitted never start. The
            # few already handed to Ray (at most two per CPU) finish and are dropped, rather
            # than cancelled: in Ray 2.61 a ray.cancel that races with a task's reply can
            # abort the driver ("Tried to complete task that was not pending").
            pending.clear()


# --------------------------------------------------------------------------------------------
# A local Ray instance dies with its driver
# --------------------------------------------------------------------------------------------

#: The watchdog of a local Ray instance (run with ``python -I -S``: the standard library
#: only). It holds the read end of a pipe whose write end only the driver holds, and
#: remembers every process of the instance (its node processes and their descendants, with
#: their start times, looked at every second). When the pipe reads end-of-file the driver is
#: gone — exited, or killed with SIGKILL — and every remembered process still alive (same
#: pid, same start time: never a reused pid) is killed.
_WATCHDOG = r"""
import os, select, signal, sys
fd, roots = int(sys.argv[1]), [int(p) for p in sys.argv[2].split(",") if p]
def stat(pid):
    try:
        with open("/proc/%d/stat" % pid, "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()
    except (OSError, IndexError):
        return None
known = {}
def scan():
    kids = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = stat(int(name))
            if st is not None:
                kids.setdefault(int(st[1]), []).append(int(name))
    stack = list(roots)
    while stack:
        pid = stack.pop()
        st = stat(pid)
        if st is None:
            continue
        known.setdefault(pid, st[19])
        stack.extend(k for k in kids.get(pid, ()) if k not in known)
while True:
    scan()
    ready, _, _ = select.select([fd], [], [], 1.0)
    if ready and not os.read(fd, 64):
        break
scan()
for pid, started in known.items():
    st = stat(pid)
    if st is not None and st[19] == started:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
"""

_WATCHDOGS: list[tuple[Any, int]] = []


def _watch_local_ray(ray: Any) -> None:
    """Start the watchdog (:data:`_WATCHDOG`) of the local Ray instance this process has
    just started, so that none of its processes outlives the driver.

    Ray fate-shares its node processes (GCS, raylet, ...) with the driver, but the raylet's
    agents (``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``), on finding the raylet dead
    after a ``kill -9`` of the driver, first try to report it to the (dead) GCS, for 60 s.
    Linux only (it reads ``/proc``); elsewhere, or when the node's processes cannot be
    found, nothing is started.
    """
    import subprocess
    import sys

    if not os.path.isdir("/proc/self"):
        return
    try:
        node = ray._private.worker._global_node
        roots = sorted(
            {p.process.pid for infos in node.all_processes.values() for p in infos if p.process}
        )
    except AttributeError:  # another Ray layout: no watchdog
        return
    if not roots or not getattr(node, "head", False):
        return
    r, w = os.pipe()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-I", "-S", "-c", _WATCHDOG, str(r), ",".join(map(str, roots))],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            pass_fds=(r,),
            start_new_session=True,  # a Ctrl-C to the driver's terminal does not stop it
        )
    except OSError:
        os.close(w)
        return
    finally:
        os.close(r)
    _WATCHDOGS.append((proc, w))  # w stays open until this process ends


def get_executor(executor: Any) -> Executor:
    """``None`` / ``"serial"`` → :class:`SerialExecutor`; ``"ray"`` → :class:`RayExecutor`
    (default settings); an executor object is returned as it is."""
    if executor is None or executor == "serial":
        return SerialExecutor()
    if executor == "ray":
        return RayExecutor()
    if isinstance(executor, str) or not callable(getattr(executor, "map", None)):
        raise _validate.fail("executor", "None, 'serial', 'ray' or an executor object", executor)
    return executor

"""Shared test helpers."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# The fuzz suite's profiles (tests/test_fuzz.py): "default" keeps CI's share short, "long"
# (pytest -m fuzz --hypothesis-profile=long) draws 10,000 cases per property.
_QUIET = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]
# default: the same 40 cases per property on every run (derandomized: CI never flakes on a
# new draw); long: fresh random cases, 10,000 per property.
settings.register_profile(
    "default", max_examples=40, deadline=None, suppress_health_check=_QUIET, derandomize=True
)
settings.register_profile("long", max_examples=10_000, deadline=None, suppress_health_check=_QUIET)
settings.load_profile("default")

RAY_TESTS = Path(__file__).resolve().parent / "on_ray"
VIEW_TESTS = Path(__file__).resolve().parent / "on_view"


def pytest_ignore_collect(collection_path: Path) -> bool | None:
    """``tests/on_ray`` and ``tests/on_view`` run only inside the private network namespace
    that ``test_ray.py`` / ``test_view.py`` make for them (``MACE_RAY_NETNS=1`` /
    ``MACE_VIEW_NETNS=1``), never in the default one."""
    if os.environ.get("MACE_RAY_NETNS") != "1" and collection_path.is_relative_to(RAY_TESTS):
        return True
    if os.environ.get("MACE_VIEW_NETNS") != "1" and collection_path.is_relative_to(VIEW_TESTS):
        return True
    return None


@pytest.fixture(autouse=True, scope="session")
def _ctrl_c_as_in_a_terminal() -> Iterator[None]:
    """A shell that starts pytest in the background (``cmd &``) hands it SIGINT ignored, and
    Python then installs no KeyboardInterrupt handler. The Ctrl-C tests test what a user at a
    terminal gets, so the default handler is put back for the run."""
    before = signal.getsignal(signal.SIGINT)
    if before == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    if before == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):  # type: ignore[no-untyped-def]
    """With ``MACE_NO_SKIP=1`` (CI's run of the tests that need the extras) a skip is a
    failure: an extra that CI installed must really be tested."""
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("MACE_NO_SKIP") == "1" and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.longrepr = f"skipped under MACE_NO_SKIP=1: {reason}"


def _ticks_during(call: Callable[[], object]) -> tuple[int, float]:
    """Run ``call`` while a Python thread ticks every millisecond.

    Returns how many ticks happened during the call and how long it took: with the GIL
    held for the whole call the ticker cannot run at all.
    """
    ticks: list[float] = []
    done = threading.Event()

    def ticker() -> None:
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=ticker)
    th.start()
    time.sleep(0.01)
    t0 = time.perf_counter()
    call()
    t1 = time.perf_counter()
    done.set()
    th.join()
    return sum(t0 < x < t1 for x in ticks), t1 - t0


@pytest.fixture
def ticks_during() -> Callable[[Callable[[], object]], tuple[int, float]]:
    return _ticks_during

"""A local Ray instance that mace starts (``executor="ray"`` with no cluster to join) never
outlives its driver: not after a clean exit, not after ``kill -9`` (issue 19: the raylet's
DashboardAgent and RuntimeEnvAgent stayed behind for a minute)."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import _tasks
import pytest

DRIVER = """
import os, sys
import mace
from mace.executors import RayExecutor
ex = RayExecutor(init_kwargs=dict(num_cpus=1, log_to_driver=False,
                                  _temp_dir=f"/tmp/ray-mace-local-{os.getpid()}"))
assert [v for _, v in ex.map(lambda shared, x: x + shared, [1, 2], shared=10)] == [11, 12]
print("up", flush=True)
sys.stdin.readline()  # until the test closes stdin (or kills this driver)
"""


def _stat(pid: int) -> list[bytes] | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()
    except OSError:
        return None


def _descendants(root: int) -> dict[int, bytes]:
    """Every descendant of ``root`` with its start time (a reused pid is not the same)."""
    kids: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _stat(int(name))
            if st is not None:
                kids.setdefault(int(st[1]), []).append(int(name))
    out: dict[int, bytes] = {}
    stack = [root]
    while stack:
        for k in kids.get(stack.pop(), []):
            st = _stat(k)
            if st is not None and k not in out:
                out[k] = st[19]
                stack.append(k)
    return out


def _alive(procs: dict[int, bytes]) -> dict[int, str]:
    out = {}
    for pid, started in procs.items():
        st = _stat(pid)
        if st is not None and st[19] == started and st[0] != b"Z":
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    out[pid] = f.read().replace(b"\0", b" ").decode()[:200]
            except OSError:
                continue
    return out


def _start() -> tuple[subprocess.Popen, dict[int, bytes]]:
    if os.environ.get("MACE_RAY_NETNS") != "1":
        pytest.skip("Ray tests run only inside a private network namespace (tests/test_ray.py)")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    proc = subprocess.Popen(
        [_tasks.PYTHON, "-c", DRIVER],
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.strip() == "up", f"the driver did not start Ray (exit {proc.poll()})"
    deadline = time.monotonic() + 30  # the raylet starts its agents: wait until they are up
    procs = _descendants(proc.pid)
    while time.monotonic() < deadline:
        names = " ".join(_alive(procs).values())
        if "DashboardAgent" in names and "RuntimeEnvAgent" in names:
            break
        time.sleep(0.2)
        procs |= _descendants(proc.pid)
    return proc, procs


def _gone_within(procs: dict[int, bytes], seconds: float) -> dict[int, str]:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        left = _alive(procs)
        if not left:
            return {}
        time.sleep(0.2)
    left = _alive(procs)
    for pid in left:  # leave nothing behind for the next test
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return left


def test_a_killed_driver_leaves_no_ray_process_behind() -> None:
    proc, procs = _start()
    names = " ".join(_alive(procs).values())
    assert "raylet" in names and "DashboardAgent" in names, names
    proc.kill()  # kill -9: no atexit, no ray.shutdown()
    proc.wait()
    left = _gone_within(procs, 10)
    assert not left, f"still running 10 s after kill -9 of the driver: {left}"


def test_a_driver_that_exits_leaves_no_ray_process_behind() -> None:
    proc, procs = _start()
    assert proc.stdin is not None
    proc.stdin.close()  # the driver returns and exits
    assert proc.wait(timeout=120) == 0
    left = _gone_within(procs, 10)
    assert not left, f"still running 10 s after the driver exited: {left}"

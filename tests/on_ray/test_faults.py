"""Nothing lost: a killed worker, a failing observation, a killed or interrupted driver."""

from __future__ import annotations

import json
import logging
import signal
import subprocess
import time
from pathlib import Path

import _tasks
import pytest

import mace
from mace.errors import SimulationError

DRIVER = str(_tasks.HERE / "_driver.py")


def test_a_killed_worker_is_retried_and_nothing_is_lost(ray_address: str, tmp_path: Path) -> None:
    marker = tmp_path / "killed"
    tasks = _tasks.targets(3)
    killing = [tasks[0], _tasks.KillFirstAttempt(tuple(tasks[1].c.tolist()), str(marker)), tasks[2]]
    wide = mace.tune_many(_tasks.prior(), killing, executor="ray", progress=False, **_tasks.KW)
    assert marker.exists(), "the task never killed its worker"
    assert wide.completed == [0, 1, 2] and not wide.errors
    _tasks.same_threads()
    serial = mace.tune_many(_tasks.prior(), tasks, progress=False, **_tasks.KW)
    assert [_tasks.digest(r) for r in wide] == [_tasks.digest(r) for r in serial]


def test_a_failing_observation_fails_alone(
    ray_address: str, caplog: pytest.LogCaptureFixture
) -> None:
    tasks = _tasks.targets(3)
    tasks[1] = _tasks.NaNScores((0.0, 0.0))
    with caplog.at_level(logging.WARNING, logger="mace.campaign"):
        wide = mace.tune_many(_tasks.prior(), tasks, executor="ray", progress=False, **_tasks.KW)
    assert wide.completed == [0, 2] and wide[1] is None
    assert list(wide.errors) == [1] and isinstance(wide.errors[1], SimulationError)
    assert "observation 1 failed: SimulationError" in caplog.text


def _start_driver(env: dict[str, str], ckpt: Path, n: int, pause: float) -> subprocess.Popen:
    return subprocess.Popen(
        [_tasks.PYTHON, DRIVER, str(ckpt), str(n), str(pause)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_saves(ckpt: Path, count: int, proc: subprocess.Popen, limit: float = 90) -> int:
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        done = len(list(ckpt.glob("obs-*/result.json")))
        if done >= count:
            return done
        if proc.poll() is not None:
            pytest.fail(f"the driver ended early: {proc.communicate()}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"no {count} checkpoints within {limit} s")


def _serial_digests(n: int) -> dict[str, str]:
    _tasks.same_threads()
    serial = mace.tune_many(_tasks.prior(), _tasks.targets(n), progress=False, **_tasks.KW)
    return {str(i): _tasks.digest(r) for i, r in enumerate(serial)}


def test_a_killed_driver_restarted_skips_what_is_done(
    driver_env: dict[str, str], tmp_path: Path
) -> None:
    ckpt, n = tmp_path / "campaign", 6
    proc = _start_driver(driver_env, ckpt, n, 0.25)
    _wait_for_saves(ckpt, 2, proc)
    proc.kill()
    proc.wait()
    done = sorted(int(p.parent.name[4:]) for p in ckpt.glob("obs-*/result.json"))
    assert 2 <= len(done) < n

    again = subprocess.run(
        [_tasks.PYTHON, DRIVER, str(ckpt), str(n), "0.25"], env=driver_env,
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert again.returncode == 0, again.stderr
    out = json.loads(again.stdout.strip().splitlines()[-1])
    assert out["completed"] == list(range(n)) and not out["interrupted"]
    assert set(done) <= set(out["resumed"]) and len(out["resumed"]) < n
    assert out["digests"] == _serial_digests(n)

    other = subprocess.run(
        [_tasks.PYTHON, DRIVER, str(ckpt), str(n), "0.25", "17"], env=driver_env,
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert other.returncode == 3
    assert "holds a campaign with other arguments (the tune arguments differ)" in other.stderr


def test_ctrl_c_cancels_the_rest_and_returns_what_finished(
    driver_env: dict[str, str], tmp_path: Path
) -> None:
    ckpt, n = tmp_path / "campaign", 8
    proc = _start_driver(driver_env, ckpt, n, 0.4)
    _wait_for_saves(ckpt, 1, proc)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    took = time.monotonic() - t0
    assert proc.returncode == 0, stderr
    out = json.loads(stdout.strip().splitlines()[-1])
    assert out["interrupted"] is True
    assert 1 <= len(out["completed"]) < n
    assert took < 10, f"the driver took {took:.1f} s to return after Ctrl-C"
    serial = _serial_digests(n)
    assert all(out["digests"][i] == serial[i] for i in out["digests"])

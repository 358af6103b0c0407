"""Scale-out: grasp observations tuned serially against Ray with 2 workers, same run.

Run: ``python benches/scale.py [--observations 8] [--steps N]`` (needs ``mace[ray]``). Ray
runs on loopback only: the script re-runs itself inside a private network namespace
(``unshare -n``, loopback up) unless it is already in one (``MACE_RAY_NETNS=1``).

Each observation is tuned with the grasp domain's schedule on the shipped prior. Reported:
observations per minute of

- serial: ``mace.tune_many`` in this process with the default threads (torch and the Rust
  core use every CPU);
- Ray, cold: a fresh local Ray with ``num_cpus=2`` and one task per CPU, including the
  workers' first import of torch and mace and the prior's trip through the object store;
- Ray, warm: the same campaign again on the same workers; serial and warm runs alternate
  ``--repeat`` times and the medians are reported;

and Ray's overhead per task: (wall time × workers − the tunings' own time) / tasks, as a
share of one tuning.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time

from mace._machine import machine_line

WORKERS = 2


def _in_namespace() -> int:
    inner = f"ip link set lo up && exec {sys.executable} {' '.join(map(repr, sys.argv))}"
    env = dict(os.environ, MACE_RAY_NETNS="1", RAY_USAGE_STATS_ENABLED="0")
    for prefix in (["unshare", "-n"], ["unshare", "-rn"]):
        probe = shutil.which("unshare") and subprocess.run([*prefix, "true"], capture_output=True)
        if probe and probe.returncode == 0:
            return subprocess.run([*prefix, "sh", "-c", inner], env=env).returncode
    print("cannot make a private network namespace (unshare -n)", file=sys.stderr)
    return 1


def main() -> int:
    print(f"machine: {machine_line()}")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--observations", type=int, default=8)
    p.add_argument("--steps", type=int, default=None, help="default: the schedule's")
    p.add_argument(
        "--repeat", type=int, default=2, help="serial and warm Ray runs, alternated (default 2)"
    )
    args = p.parse_args()

    import ray

    import mace
    from mace import domains
    from mace.executors import RayExecutor

    d = domains.get("grasp")
    schedule = d.schedule.replace(steps=args.steps)
    obs = d.observations(args.observations)
    tasks = [d.task(o) for o in obs]
    prior = d.prior()
    mace.tuning.warm_up()
    n = len(tasks)

    def serial() -> tuple[float, float]:
        t0 = time.perf_counter()
        c = mace.tune_many(prior, tasks, schedule=schedule, progress=False)
        return time.perf_counter() - t0, c.timings["tuning"]

    def wide() -> tuple[float, float]:
        t0 = time.perf_counter()
        c = mace.tune_many(
            prior, tasks, schedule=schedule, executor=RayExecutor(cpus_per_task=1), progress=False
        )
        assert not c.errors and len(c.completed) == n
        return time.perf_counter() - t0, c.timings["tuning"]

    t0 = time.perf_counter()
    ray.init(num_cpus=WORKERS, include_dashboard=False, log_to_driver=False)
    start_s = time.perf_counter() - t0
    cold = wide()
    serials, warms = [], []
    for _ in range(max(1, args.repeat)):  # alternated, so that the machine's drift hits both
        serials.append(serial())
        warms.append(wide())
    ray.shutdown()
    s_wall = statistics.median(w for w, _ in serials)
    one = statistics.median(t for _, t in serials) / n
    warm = (statistics.median(w for w, _ in warms), statistics.median(t for _, t in warms))

    print(f"\n{n} grasp observations, {schedule.describe()}; {os.cpu_count()} CPUs")
    runs = ", ".join(f"{w:.1f}" for w, _ in serials)
    print(f"serial runs: {runs} s (median {s_wall:.1f}); one tuning {one:.2f} s")
    print("warm Ray runs: " + ", ".join(f"{w:.1f}" for w, _ in warms) + " s")
    print(f"ray.init (local, {WORKERS} CPUs): {start_s:.1f} s (not counted below)\n")
    print("| run | wall s | obs/min | vs serial | one tuning s | Ray overhead/task |")
    print("|---|---:|---:|---:|---:|---:|")
    print(f"| serial | {s_wall:.1f} | {60 * n / s_wall:.1f} | 1.00× | {one:.2f} | — |")
    for name, (wall, tuning) in (("Ray, cold", cold), ("Ray, warm (median)", warm)):
        per = tuning / n
        overhead = (wall * WORKERS - tuning) / n
        print(
            f"| {name} ({WORKERS}×1 CPU) | {wall:.1f} | {60 * n / wall:.1f} | "
            f"{s_wall / wall:.2f}× | {per:.2f} | {overhead * 1e3:.0f} ms "
            f"({100 * overhead / per:.1f}%) |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main() if os.environ.get("MACE_RAY_NETNS") == "1" else _in_namespace())

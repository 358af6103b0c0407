"""How much time does :func:`mace.tune` itself add per step?

On a trivial task (a 7-D diagonal Gaussian model, a one-op score) the model and task calls
cost next to nothing, so what remains is the loop's own overhead: minibatch indexing,
elite selection, score validation, the best-samples buffer and the bookkeeping of the
history. The script reports, per schedule of the paper (SPEC §2) and method:

* ``ms/step``     wall time of the whole run divided by the steps;
* ``model+task``  time inside ``model.sample``, ``task.score`` and ``model.log_prob``;
* ``optimizer``   ``loss.backward()`` + ``Adam.step()`` (torch's cost, not the loop's);
* ``overhead``    everything else, i.e. the engine itself (also as a % of the step);
* ``bare``        ms/step of a minimal hand-written loop doing the same maths (no
                  validation, no history, no best buffer), for comparison.

Run: ``python benches/tune_overhead.py [--steps 1000] [--threads 2] [--repeats 3]``.
Numbers are the best of ``--repeats`` runs (least disturbed by other processes).
"""

from __future__ import annotations

import argparse
import time

import torch
from torch import Tensor

import mace
from mace import domains
from mace._machine import machine_line
from mace.domains import reach
from mace.models import Gaussian

#: The paper's schedules (SPEC §2), from the domains that carry them.
SCHEDULES: dict[str, mace.Schedule] = {
    "grasp": domains.get("grasp").schedule,
    "ik-wall": reach.SCHEDULES["wall"],
    "ik-box": reach.SCHEDULES["box"],
    "completion": domains.get("completion").schedule,
}


class TrivialTask:
    """A score that costs one elementwise op: sigmoid of the coordinate sum."""

    def score(self, x: Tensor) -> Tensor:
        return torch.sigmoid(x.sum(-1))


def bare_loop(model: Gaussian, task: TrivialTask, s: mace.Schedule, steps: int) -> float:
    """The MACE maths with nothing else: returns seconds per step."""
    model = Gaussian(model.dim)
    opt = torch.optim.Adam(model.tunable_parameters(), lr=1e-3)
    n_elite = s.elites
    batch = s.minibatch
    x = scores = perm = torch.empty(0)
    t0 = time.perf_counter()
    for t in range(steps):
        j = t % s.resample_every
        if j == 0:
            with torch.no_grad():
                x = model.sample(s.samples)
                scores = task.score(x)
            reps = -(-s.resample_every * batch // s.samples)
            perm = torch.cat([torch.randperm(s.samples) for _ in range(reps)])
        idx = perm[j * batch : (j + 1) * batch]
        elite = idx[torch.topk(scores[idx], n_elite).indices]
        loss = -model.log_prob(x[elite]).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return (time.perf_counter() - t0) / steps


def engine(s: mace.Schedule, method: str, steps: int, progress: bool = False) -> dict[str, float]:
    """One mace.tune run: its timings, per step, in seconds."""
    result = mace.tune(
        Gaussian(7),
        TrivialTask(),
        schedule=s,
        steps=steps,
        lr=1e-3,
        method=method,  # type: ignore[arg-type]
        progress=progress,
    )
    n = len(result.history)
    return {k: v / n for k, v in result.timings.items()}


def best_of(repeats: int, run: object) -> dict[str, float]:
    runs = [run() for _ in range(repeats)]  # type: ignore[operator]
    return min(runs, key=lambda r: r["total"])


def main() -> None:
    print(f"machine: {machine_line()}")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"mace {mace.__version__}, torch {torch.__version__}, {args.threads} threads, "
        f"{args.steps} steps, best of {args.repeats}; times in ms per step\n"
    )
    header = (
        f"{'schedule':<11} {'method':<6} {'ms/step':>8} {'model+task':>11} {'optimizer':>10} "
        f"{'overhead':>9} {'ovh %':>6} {'bare':>7}"
    )
    print(header)
    print("-" * len(header))
    ms = 1e3
    for name, s in SCHEDULES.items():
        bare = min(bare_loop(Gaussian(7), TrivialTask(), s, args.steps) for _ in range(3))
        for method in ("mace", "is", "best"):
            steps = args.steps if method != "best" else max(1, args.steps // s.resample_every)
            t = best_of(args.repeats, lambda s=s, m=method, n=steps: engine(s, m, n))
            calls = t["sample"] + t["score"] + t["log_prob"]
            bare_col = f"{bare * ms:7.3f}" if method == "mace" else f"{'':>7}"
            print(
                f"{name:<11} {method:<6} {t['total'] * ms:8.3f} {calls * ms:11.3f} "
                f"{t['optimizer'] * ms:10.3f} {t['overhead'] * ms:9.3f} "
                f"{100 * t['overhead'] / t['total']:5.1f}% {bare_col}"
            )
    name, s = next(iter(SCHEDULES.items()))
    quiet = best_of(args.repeats, lambda: engine(s, "mace", args.steps))
    shown = best_of(args.repeats, lambda: engine(s, "mace", args.steps, progress=True))
    print(
        f"\nprogress bar ({name}, mace): {quiet['total'] * ms:.3f} ms/step without, "
        f"{shown['total'] * ms:.3f} ms/step with"
    )
    print("('best' steps are draws of `samples`; `bare` is the minimal MACE loop)")


if __name__ == "__main__":
    main()

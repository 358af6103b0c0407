"""The IK prior's Rust kernels next to its torch implementation, side by side in one run.

Run: ``python benches/ik_sampler.py [--threads 1] [--box]``. On the shipped ``panda-ik``
prior (7 nets of 5 × 200), for batch sizes from the box tuning's 16 elites to its draws of
4096:

* ``sample``: one draw (``AutoregressiveIK.sample``, the same random numbers);
* ``log_prob``: the log-likelihood without gradient;
* ``log_prob + backward``: the log-likelihood and the gradient of every weight.

Times are the best of a few runs (wall clock); the ratio column is torch / Rust. The Rust
kernels split the batch over rayon's threads (all cores unless ``RAYON_NUM_THREADS``); torch
runs with ``--threads`` intra-op threads. ``--box`` also times the box scene's whole tuning
(seed schedule) both ways.
"""

from __future__ import annotations

import argparse
import time

import torch
from _timing import best_of

import mace
from mace import priors
from mace._machine import machine_line
from mace.domains.reach import SCHEDULES
from mace.models import autoregressive
from mace.tasks import ReachTask, scenes
from mace.tuning import warm_up


def _time(model, native: bool, fn, repeat: int) -> float:
    model.native = native
    try:
        return best_of(fn, repeat)[0]
    finally:
        model.native = True


def main() -> None:
    print(f"machine: {machine_line()}")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--box", action="store_true", help="also time the box scene's tuning")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    scene = scenes.get("box")
    m = priors.load("panda-ik", target=scene.target)
    x = m.sample(4096, generator=torch.Generator().manual_seed(0))
    # the log-likelihood's dispatch threshold off: time the Rust kernel at every size
    autoregressive.NATIVE_LOG_PROB_MIN_ROWS = 1

    print(f"torch threads {args.threads}; times in ms (best of 5); ratio = torch / Rust\n")
    print("| operation | rows | Rust | torch | ratio |")
    print("|---|---|---|---|---|")
    for n in (16, 64, 256, 1024, 4096):
        xb = x[:n]

        def draw(n=n):
            return m.sample(n, generator=torch.Generator().manual_seed(1))

        def lp(xb=xb):
            with torch.no_grad():
                return m.log_prob(xb)

        def lp_grad(xb=xb):
            m.zero_grad(set_to_none=True)
            (-m.log_prob(xb).mean()).backward()

        for name, fn in (("sample", draw), ("log_prob", lp), ("log_prob + backward", lp_grad)):
            rust = _time(m, True, fn, 5)
            ref = _time(m, False, fn, 5)
            print(f"| {name} | {n} | {rust * 1e3:.2f} | {ref * 1e3:.2f} | {ref / rust:.2f}× |")
    autoregressive.NATIVE_LOG_PROB_MIN_ROWS = 64

    if args.box:
        warm_up()
        task = ReachTask.from_scene(scene)
        print("\nbox tuning (T=500, N=4096, K=4, q=1/128), seed 0:\n")
        print("| implementation | wall (s) | sample | score | update |")
        print("|---|---|---|---|---|")
        for native in (True, False):
            prior = priors.load("panda-ik", target=scene.target)
            prior.native = native
            t0 = time.perf_counter()
            res = mace.tune(prior, task, schedule=SCHEDULES["box"], seed=0, progress=False)
            wall = time.perf_counter() - t0
            t = res.timings
            print(
                f"| {'Rust kernels' if native else 'torch'} | {wall:.2f} | {t['sample']:.2f} | "
                f"{t['score']:.2f} | {t['log_prob'] + t['optimizer']:.2f} |"
            )


if __name__ == "__main__":
    main()

"""IK domain figures: tuning wall time per scene with the seed's schedules, and the Table-2
evaluation (prior, MACE, numerical IK with random restarts, MACE + refinement).

Run from the repository root: ``python benches/reach.py [--scenes wall window box]``.
Targets on a 2-core CPU (the paper's GTX 1080 Ti times): box ≤ 10 s, wall / window ≤ 65 s.
"""

from __future__ import annotations

import argparse
import json
import math

import torch

import mace
from mace import domains
from mace._machine import machine_line


def _json(v: float) -> float | None:
    return None if math.isnan(v) else v


def main() -> None:
    print(f"machine: {machine_line()}")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", nargs="+", default=["box", "wall", "window"])
    ap.add_argument(
        "--threads", type=int, default=1, help="torch threads (2 pays only on a quiet machine)"
    )
    ap.add_argument("--batches", type=int, default=20)
    ap.add_argument("--restarts", type=int, default=100)
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    mace.tuning.warm_up()
    out = {}
    for name in args.scenes:
        d = domains.get("reach", scenes=(name,), batches=args.batches, restarts=args.restarts)
        ev = d.evaluate(progress=False, keep_runs=True)
        tuned = ev.runs[f"scene {name}"][0]["mace"]
        t = tuned.result.timings
        target = 10.0 if name == "box" else 65.0
        print(
            f"\n{name}: tuning {tuned.time_s:.2f} s (target <= {target:g} s; "
            + ", ".join(f"{k} {v:.2f}" for k, v in t.items())
            + ")",
            flush=True,
        )
        table = ev.summary[name]
        out[name] = {
            "tuning_s": tuned.time_s,
            "timings": t,
            "table": {c: {k: _json(v[0]) for k, v in r.items()} for c, r in table.items()},
        }
    print("\n| scene | tuning (s) | target | sample | score | update |")
    print("|---|---|---|---|---|---|")
    for name, r in out.items():
        t = r["timings"]
        print(
            f"| {name} | {r['tuning_s']:.1f} | {10 if name == 'box' else 65} | "
            f"{t['sample']:.1f} | {t['score']:.2f} | {t['log_prob'] + t['optimizer']:.1f} |"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()

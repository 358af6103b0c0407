"""Does the subset model keep to its event? The fitted model against the population, on
held-out completion and grasp observations, in one run.

For each observation: ``method="subset"`` on the domain's schedule; then a fresh draw of
``--draw`` samples (a seed the check never used) of

- the *fit*: the model as the likelihood fit left it (``result.model`` widened back by
  ``1 / result.model_check["spread"]``: the subset model before the check existed),
- ``result.model``: the fit after the check narrowed it (``mace.inference.subset``),
- and the population (``result.population``),

each scored by the task: the fraction at or above the level, and the energy distance to a
rejection reference of the prior conditioned on the level (``Domain.reference``, on
``--ed-n`` samples a side), next to the reference's own noise floor.

Run: ``python benches/subset_model.py [--domains completion grasp] [--observations 8]``.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import statistics
import time

import torch

import mace
from mace._machine import machine_line


def fraction_at(task, x, level: float) -> tuple[float, float]:
    with torch.no_grad():
        s = task.score(x)
    return float((s >= level).double().mean()), float(s.mean())


def one(d, o, args) -> dict:
    level = d.schedule_for(o).level
    task = d.task(o)
    t0 = time.perf_counter()
    r = d.run(o, ["subset"], seed=o.index or 0)["subset"].result
    took = time.perf_counter() - t0
    check = r.model_check or {}
    fit = copy.deepcopy(r.model)
    if check.get("spread", 1.0) != 1.0:
        fit.scale_spread_(1.0 / check["spread"])
    g = torch.Generator().manual_seed(10_000 + (o.index or 0))
    draws = {
        name: m.sample(args.draw, generator=g) for name, m in (("fit", fit), ("model", r.model))
    }
    draws["population"] = r.population[0]
    ref = d.reference(o, level, draws=args.reference_draws, max_accepted=2 * args.ed_n,
                      seed=o.index or 0, strict=False)  # fmt: skip
    enough = ref.accepted >= 2 * args.ed_n
    row: dict = {
        "name": o.name, "level": level, "reached": bool(r.reached), "time s": took,
        "simulations": r.simulations, "check simulations": check.get("simulations", 0),
        "spread": check.get("spread", math.nan), "reference accepted": ref.accepted,
        "reference draws": ref.draws,
        "noise floor": d.noise_floor(ref, n=args.ed_n) if enough else math.nan,
    }  # fmt: skip
    for name, x in draws.items():
        frac, mean = fraction_at(task, x, level)
        row[f"{name} at level"] = frac
        row[f"{name} mean score"] = mean
        row[f"{name} ED"] = d.energy_distance(x, ref, n=args.ed_n) if enough else math.nan
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domains", nargs="+", default=["completion", "grasp"])
    p.add_argument("--observations", type=int, default=8)
    p.add_argument("--draw", type=int, default=512)
    p.add_argument("--ed-n", type=int, default=96)
    p.add_argument("--reference-draws", type=int, default=100_000)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    print(f"machine: {machine_line()}")
    out: dict = {"machine": machine_line(), "args": vars(args), "domains": {}}
    cols = ("fit", "model", "population")
    for name in args.domains:
        d = mace.domains.get(name)
        rows = []
        for o in d.observations(args.observations, seed=0):
            row = one(d, o, args)
            rows.append(row)
            print(
                f"{name} {row['name']}: at level "
                + ", ".join(f"{c} {row[f'{c} at level']:.3f}" for c in cols)
                + "; ED " + ", ".join(f"{c} {row[f'{c} ED']:.3f}" for c in cols)
                + f" (floor {row['noise floor']:.3f}); spread {row['spread']:.3g}",
                flush=True,
            )  # fmt: skip
        out["domains"][name] = rows
        print(f"\n{name}: median over {len(rows)} observations")
        print("| | fit (before the check) | result.model | population |")
        print("|---|---:|---:|---:|")
        for what in ("at level", "mean score", "ED"):
            vals = [statistics.median(r[f"{c} {what}"] for r in rows) for c in cols]
            print(f"| {what} | " + " | ".join(f"{v:.3f}" for v in vals) + " |")
        print("| min at level | " + " | ".join(
            f"{min(r[f'{c} at level'] for r in rows):.3f}" for c in cols) + " |")  # fmt: skip
        floor = statistics.median(r["noise floor"] for r in rows)
        spread = statistics.median(r["spread"] for r in rows)
        extra = statistics.median(r["check simulations"] / r["simulations"] for r in rows)
        print(f"noise floor {floor:.3f}; spread × {spread:.3g}; the check costs {extra:.0%} "
              "more simulations\n")  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()

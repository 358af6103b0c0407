"""Does the subset model keep to its event? The fitted model against the population, on
held-out completion and grasp observations, in one run.

For each observation: ``method="subset"`` on the domain's schedule, once with each
``subset_fit`` (the climb is the same, so is the population); then a fresh draw of
``--draw`` samples (a seed the check never used) of

- the *fit*: the 8-component latent mixture as the likelihood fit left it (its checked model
  widened back by ``1 / model_check["spread"]``: the subset model before the check existed),
- the *model*: that mixture after the check narrowed it (``mace.inference.subset``),
- the *kernel*: ``result.model`` of the default ``subset_fit="kernel"``, a kernel density
  over the population (:class:`mace.models.LatentKernelVAE`) at the bandwidth its check
  kept,
- the population (``result.population``),
- and the population *resampled*: ``--draw`` of its members drawn with replacement, what a
  sampler that only knows the population can give (its repeats cost energy distance),

each scored by the task: the fraction at or above the level, and the energy distance to a
rejection reference of the prior conditioned on the level (``Domain.reference``): in the
domain's Chamfer on ``--ed-n`` clouds a side, and in the latent space (Euclidean, on
``--latent-ed-n`` latents a side, the mean over ``--ed-repeats`` seeds of the random
subsets; the one frozen decoder maps equal latent distributions to equal cloud
distributions), each next to the reference's own noise floor (two disjoint halves of it).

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


def mean_over(args, ed) -> float:
    """The mean of an energy distance over ``--ed-repeats`` seeds of its random subsets."""
    return statistics.fmean(ed(k) for k in range(args.ed_repeats))


def latent_ed(a: torch.Tensor, b: torch.Tensor, n: int, args) -> float:
    """Euclidean energy distance between random n-subsets of two sets of latents, the mean
    over ``--ed-repeats`` seeds: every model here decodes its latent with the one frozen
    decoder, so equal latent distributions mean equal cloud distributions."""

    def ed(k: int) -> float:
        g = torch.Generator().manual_seed(k)
        x = a[torch.randperm(len(a), generator=g)[:n]]
        y = b[torch.randperm(len(b), generator=g)[:n]]
        return mace.metrics.energy_distance(x, y)

    return mean_over(args, ed)


def latent_floor(z: torch.Tensor, n: int, args) -> float:
    """:func:`latent_ed` between two disjoint halves of the reference."""

    def ed(k: int) -> float:
        p = torch.randperm(len(z), generator=torch.Generator().manual_seed(k))
        return mace.metrics.energy_distance(z[p[:n]], z[p[n : 2 * n]])

    return mean_over(args, ed)


def one(d, o, args) -> dict:
    level = d.schedule_for(o).level
    task = d.task(o)
    t0 = time.perf_counter()
    r = d.configured(subset_fit="mixture").run(o, ["subset"], seed=o.index or 0)["subset"].result
    took = time.perf_counter() - t0
    check = r.model_check or {}
    fit = copy.deepcopy(r.model)
    if check.get("spread", 1.0) != 1.0:
        fit.scale_spread_(1.0 / check["spread"])
    t0 = time.perf_counter()
    rk = d.configured(subset_fit="kernel").run(o, ["subset"], seed=o.index or 0)["subset"].result
    took_k = time.perf_counter() - t0
    check_k = rk.model_check or {}
    same = torch.equal(rk.population[1], r.population[1])  # one climb: the same population
    g = torch.Generator().manual_seed(10_000 + (o.index or 0))
    models = (("fit", fit), ("model", r.model), ("kernel", rk.model))
    draws = {name: m.sample(args.draw, generator=g) for name, m in models}
    draws["population"] = r.population[0]
    # the population as a sampler: a draw with replacement from its N members
    draws["resampled"] = r.population[0][
        torch.randint(len(r.population[1]), (args.draw,), generator=g)
    ]
    most = 2 * max(args.ed_n, args.latent_ed_n)
    ref = d.reference(o, level, draws=args.reference_draws, max_accepted=most,
                      seed=o.index or 0, strict=False)  # fmt: skip
    enough = ref.accepted >= 2 * args.ed_n
    latent_n = min(args.latent_ed_n, ref.accepted // 2)
    row: dict = {
        "name": o.name, "level": level, "reached": bool(r.reached), "time s": took,
        "simulations": r.simulations, "check simulations": check.get("simulations", 0),
        "spread": check.get("spread", math.nan), "kernel time s": took_k,
        "kernel check simulations": check_k.get("simulations", 0),
        "kernel spread": check_k.get("spread", math.nan), "same population": same,
        "reference accepted": ref.accepted,
        "reference draws": ref.draws,
        "noise floor": d.noise_floor(ref, n=args.ed_n) if enough else math.nan,
        "latent n": latent_n,
        "latent noise floor": latent_floor(ref.samples.z, latent_n, args)
        if latent_n >= 16 else math.nan,
    }  # fmt: skip
    for name, x in draws.items():
        frac, mean = fraction_at(task, x, level)
        row[f"{name} at level"] = frac
        row[f"{name} mean score"] = mean
        row[f"{name} ED"] = d.energy_distance(x, ref, n=args.ed_n) if enough else math.nan
        row[f"{name} latent ED"] = (
            latent_ed(x.z, ref.samples.z, latent_n, args) if latent_n >= 16 else math.nan
        )
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domains", nargs="+", default=["completion", "grasp"])
    p.add_argument("--observations", type=int, default=8)
    p.add_argument("--draw", type=int, default=512)
    p.add_argument("--ed-n", type=int, default=64)
    p.add_argument("--reference-draws", type=int, default=100_000)
    p.add_argument("--latent-ed-n", type=int, default=256,
                   help="samples a side of the energy distance between latents")  # fmt: skip
    p.add_argument("--ed-repeats", type=int, default=8,
                   help="latent EDs: the mean over this many subset seeds")  # fmt: skip
    p.add_argument("--json", default=None)
    args = p.parse_args()
    print(f"machine: {machine_line()}")
    out: dict = {"machine": machine_line(), "args": vars(args), "domains": {}}
    cols = ("fit", "model", "kernel", "population", "resampled")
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
                + f" (floor {row['noise floor']:.3f}); latent ED "
                + ", ".join(f"{c} {row[f'{c} latent ED']:.4f}" for c in cols)
                + f" (floor {row['latent noise floor']:.4f}, n {row['latent n']});"
                + f" spread {row['spread']:.3g}",
                flush=True,
            )  # fmt: skip
        out["domains"][name] = rows
        print(f"\n{name}: median over {len(rows)} observations")
        print("| | mixture fit (before the check) | mixture, checked | kernel, checked "
              "(result.model) | population | population resampled |")  # fmt: skip
        print("|---|---:|---:|---:|---:|---:|")
        for what in ("at level", "mean score", "ED", "latent ED"):
            vals = [statistics.median(r[f"{c} {what}"] for r in rows) for c in cols]
            print(f"| {what} | " + " | ".join(f"{v:.3f}" for v in vals) + " |")
        print("| min at level | " + " | ".join(
            f"{min(r[f'{c} at level'] for r in rows):.3f}" for c in cols) + " |")  # fmt: skip
        floor = statistics.median(r["noise floor"] for r in rows)
        lfloor = statistics.median(r["latent noise floor"] for r in rows)
        spread = statistics.median(r["spread"] for r in rows)
        kspread = statistics.median(r["kernel spread"] for r in rows)
        extra = statistics.median(r["check simulations"] / r["simulations"] for r in rows)
        kextra = statistics.median(r["kernel check simulations"] / r["simulations"] for r in rows)
        print(f"noise floor {floor:.3f}, latent {lfloor:.4f}; mixture spread × {spread:.3g}, "
              f"its check {extra:.0%} more simulations; kernel bandwidth × {kspread:.3g}, "
              f"its check {kextra:.0%}\n")  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()

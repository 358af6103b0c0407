"""Completion on objects no one here made: pybullet_data's ``random_urdfs`` held-out objects.

The shipped ``objects`` prior (``mace train shapes`` on a fixed 900 of the 1000
``random_urdfs`` meshes, ``scripts/objects_training.md``) completes held-out objects it never
saw from depth-camera views (or plane cuts): observation ``i`` of
``mace.domains.get("completion").configured(prior_source="objects", observation="view")`` is
held-out object ``i // 2`` seen from observation ``i``'s own camera (two views per object).

Methods, side by side, each on the same observation and seed:

- **retrieval** — the nearest training object by the one-sided Chamfer from the view (the
  honest baseline a learned completion must beat; the training set is the prior's own);
- **best-of-N** — the best of N prior draws by the view's score, as many simulations as
  MACE spends (samples × ⌈T / K⌉);
- **MACE** — the tuned prior (T steps, the seed's N, K, q, Adam 1e-3), with the free-space
  term; **MACE, Chamfer only** — the same without it (the term's effect);
- **subset** — subset simulation to the view's own level, the 99th percentile
  (``--level-quantile``) of the scores of 8192 prior draws (``--level-draws``); its fitted
  model and its population.

Figures against the **full** held-out object, PoinTr / ShapeNet-55 conventions
(:func:`mace.metrics.completion_metrics`: both clouds scaled so the truth fits the unit
sphere; CD-L1 the mean of the two one-sided mean distances, CD-L2 the sum of the two mean
squared distances, reported ×1000; F-score at 1% and 5% of that radius): the **top-1** cloud
(the method's answer: its best sample by the view's score, no truth used) and the **mean over
64** samples (the posterior's expected error). On every ``--ed-every``-th view, the energy
distance (Chamfer base distance, up to 48 samples a side) of each method's samples to the
rejection reference — the prior draws at or above the level — beside its noise floor.

Run: ``python benches/objects.py [--objects 50] [--steps 512] [--observation view|cut]
[--json FILE] [--figures DIR]`` (docs/objects.md's figures came from the defaults; a run
stopped part-way continues with ``--first K --merge earlier.json``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np
import torch

import mace
from mace import domains
from mace._machine import machine_line
from mace.domains._common import seeded_sample
from mace.metrics import completion_metrics
from mace.tasks import ViewTask

THRESHOLDS = (0.01, 0.05)
METHODS = (
    "retrieval",
    "best-of-N",
    "prior",
    "MACE",
    "MACE, Chamfer only",
    "subset (model)",
    "subset (population)",
)


def _top(samples: Any, task: Any, n: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
    """The points of ``samples`` (first ``n``) and of their best one by ``task``'s score."""
    pts = torch.as_tensor(getattr(samples, "points", samples)).detach().float()
    score = torch.as_tensor(task.score(pts)).double()
    return pts[:n], pts[int(torch.argmax(score))][None]


def _figures(first: torch.Tensor, top: torch.Tensor, truth: np.ndarray) -> dict[str, float]:
    row = {}
    for what, x in (("top-1", top), ("mean of 64", first)):
        for k, val in completion_metrics(x, truth, THRESHOLDS).items():
            scale = 1000.0 if k.startswith("CD") else 1.0
            row[f"{k} {what}"] = float(val.mean()) * scale
    return row


def prior_draws(prior: Any, task: Any, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` prior clouds (seeded, in batches of 1024) and their scores."""
    gen = torch.Generator().manual_seed(seed)
    pts, scores = [], []
    with torch.inference_mode():
        for k in range(0, n, 1024):
            x = prior.sample(min(1024, n - k), generator=gen).points
            pts.append(x)
            scores.append(torch.as_tensor(task.score(x)).double())
    return torch.cat(pts), torch.cat(scores)


def run_one(
    d: Any,
    prior: Any,
    o: Any,
    seed: int,
    steps: int,
    draws: int,
    quantile: float,
    with_reference: bool = True,
) -> tuple[dict, dict, dict, dict]:
    """Every method on one observation: ``{method: figures}``, ``{method: 64 samples}``,
    ``{method: its top-1 cloud (1, N, 3)}`` and the reference's figures (energy distances)."""
    task = d.task(o)
    sched = d.schedule_for(o).replace(steps=steps)
    rows: dict[str, dict[str, float]] = {}
    kept: dict[str, Any] = {}
    tops: dict[str, Any] = {}

    def add(name: str, samples: Any, t0: float, ranked: Any = None) -> None:
        first, top = _top(samples, task)
        if ranked is not None:  # already best first (retrieval, best-of-N)
            first, top = ranked[:64], ranked[:1]
        rows[name] = _figures(first, top, o.truth) | {"time s": time.perf_counter() - t0}
        rows[name]["mean score"] = float(torch.as_tensor(task.score(first)).mean())
        kept[name] = first
        tops[name] = top

    t0 = time.perf_counter()
    r = d.run(o, ["retrieval"], seed=seed, prior=prior)["retrieval"]
    pts = torch.as_tensor(r.output)
    add("retrieval", pts, t0, ranked=pts)
    # one batch of prior draws: the event's level (their score quantile), the rejection
    # reference (the draws at or above it) and best-of-N (the first N of them)
    t0 = time.perf_counter()
    x, score = prior_draws(prior, task, draws, seed)
    t_draw = time.perf_counter() - t0
    level = float(torch.quantile(score, quantile))
    ref = x[score >= level]
    n_best = sched.samples * math.ceil(steps / sched.resample_every)
    order = torch.argsort(score[:n_best], descending=True)
    add("best-of-N", x[:n_best], t0, ranked=x[:n_best][order])
    rows["best-of-N"]["time s"] = t_draw * n_best / draws
    add("prior", x[:256], t0)
    rows["prior"]["time s"] = 0.0
    variants: list[tuple[str, dict[str, Any]]] = [("MACE", {})]
    if getattr(o, "view", None) is not None:
        variants.append(("MACE, Chamfer only", {"free_space": False}))
    for name, options in variants:
        t0 = time.perf_counter()
        judge = task if not options else ViewTask(o.view, k=d.k, tau=d.tau, points=o.partial,
                                                  **options)  # fmt: skip
        res = mace.tune(prior, judge, schedule=sched, seed=seed, progress=False)
        add(name, seeded_sample(res.model, 256, seed), t0)
    t0 = time.perf_counter()
    res = mace.tune(d.subset_model(prior), task, schedule=sched.replace(level=level),
                    method="subset", seed=seed, progress=False)  # fmt: skip
    t_sub = time.perf_counter() - t0
    add("subset (model)", seeded_sample(res.model, 256, seed), t0)
    rows["subset (model)"]["time s"] = t_sub
    rows["subset (model)"]["at level"] = float(
        (torch.as_tensor(task.score(kept["subset (model)"])) >= level).double().mean()
    )
    pop = res.population[0] if res.population is not None else None
    if pop is not None and len(pop):
        add("subset (population)", pop, t0)
        rows["subset (population)"]["time s"] = t_sub
        rows["subset (population)"]["level reached"] = float(bool(res.reached))
    m = min(48, len(ref) // 2) if with_reference else 0
    refrow = {"level": level, "quantile": quantile, "accepted": float(len(ref)),
              "draws": float(draws), "n": float(m)}  # fmt: skip
    if m >= 8:
        refrow["noise floor"] = d.noise_floor(ref, m, seed)
        for name, xs in kept.items():
            refrow[f"ED {name}"] = d.energy_distance(xs, ref, m, seed)
    return rows, kept, tops, refrow


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", type=int, default=50, help="held-out objects (2 views each)")
    ap.add_argument("--steps", type=int, default=512, help="MACE steps T (default 512)")
    ap.add_argument("--observation", choices=("view", "cut"), default="view")
    ap.add_argument(
        "--level-draws",
        type=int,
        default=8192,
        help="prior draws per observation: level, reference, best-of-N",
    )
    ap.add_argument("--level-quantile", type=float, default=0.99,
                    help="the event's level: this quantile of their scores")  # fmt: skip
    ap.add_argument("--first", type=int, default=0, help="first observation")
    ap.add_argument(
        "--ed-every",
        type=int,
        default=5,
        help="energy distances on every this many observations (default 5)",
    )
    ap.add_argument("--merge", nargs="*", default=[],
                    help="earlier --json files whose observations head the table")  # fmt: skip
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None, help="also write the per-observation figures here")
    ap.add_argument(
        "--figures",
        default=None,
        metavar="DIR",
        help="also draw the first --figure-count observations' top-1 clouds here",
    )
    ap.add_argument("--figure-count", type=int, default=2)  # fmt: skip
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    d = domains.get("completion").configured(prior_source="objects", observation=args.observation)
    prior = d.prior()
    n = 2 * args.objects - args.first
    obs = d.observations(2 * args.objects)[args.first :]
    per: list[dict[str, Any]] = []
    for path in args.merge:
        with open(path) as f:
            per += json.load(f)["observations"]
    t_start = time.perf_counter()
    for j, o in enumerate(obs):
        i = args.first + j
        rows, kept, tops, refrow = run_one(
            d,
            prior,
            o,
            i,
            args.steps,
            args.level_draws,
            args.level_quantile,
            with_reference=i % args.ed_every == 0,
        )
        if args.figures and j < args.figure_count:
            draw(o, tops, args.figures, i)
        item: dict[str, Any] = {"name": o.name, "observed": len(o.partial), "methods": rows}
        item["reference"] = refrow
        per.append(item)
        print(f"[{j + 1}/{n}] {o.name}: " + "; ".join(
            f"{k} {v['CD-L1 top-1']:.1f}/{v['F@1% top-1']:.3f}" for k, v in rows.items()
        ) + f"  ({time.perf_counter() - t_start:.0f} s)", flush=True)  # fmt: skip
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"machine": machine_line(), "args": vars(args), "observations": per},
                          f, indent=1)  # fmt: skip
    print(f"\n{machine_line()}")
    print(f"{len(per)} held-out {args.observation}s of {args.objects} objects, T = {args.steps}; "
          f"this run {time.perf_counter() - t_start:.0f} s\n")  # fmt: skip
    print(table(per))


def draw(o: Any, tops: dict[str, Any], folder: str, i: int) -> None:
    """One figure: the truth, then each method's top-1 cloud, the view in orange on each."""
    from pathlib import Path

    from mace import plots

    names = ["truth", *tops]
    clouds = [torch.as_tensor(o.truth), *(tops[name][0] for name in tops)]
    fig, _ = plots.plot_clouds(torch.stack(clouds), observation=o.partial, n=len(clouds),
                               cols=4, titles=names, shared_limits=True,
                               suptitle=f"{o.name}: the view (orange), the truth and each "
                               "method's best sample by the view's score")  # fmt: skip
    Path(folder).mkdir(parents=True, exist_ok=True)
    plots.save(fig, Path(folder) / f"objects-{i:03d}.png")


def table(per: list[dict[str, Any]]) -> str:
    """Medians over the observations of every method's figures; how often each method's
    top-1 CD-L1 is below retrieval's and best-of-N's on the same observation; the posterior
    methods' energy distances to the rejection reference."""
    cols = ("CD-L1 top-1", "CD-L2 top-1", "F@1% top-1", "F@5% top-1", "CD-L1 mean of 64",
            "F@1% mean of 64", "mean score", "time s")  # fmt: skip
    vs = ("retrieval", "best-of-N")
    lines = ["| method | " + " | ".join(cols) + " | " + " | ".join(f"CD-L1 < {b}" for b in vs)
             + " |", "|---|" + "---:|" * (len(cols) + len(vs))]  # fmt: skip
    names = [m for m in METHODS if all(m in p["methods"] for p in per)]
    for m in names:
        vals = [np.median([p["methods"][m][c] for p in per]) for c in cols]
        wins = [np.mean([p["methods"][m]["CD-L1 top-1"] < p["methods"][b]["CD-L1 top-1"]
                         for p in per]) for b in vs]  # fmt: skip
        lines.append(f"| {m} | " + " | ".join(f"{x:.4g}" for x in vals) + " | "
                     + " | ".join(f"{w:.0%}" for w in wins) + " |")  # fmt: skip
    refs = [p["reference"] for p in per if "noise floor" in p.get("reference", {})]
    posterior = [m for m in names if m not in vs]
    if refs:
        lines += ["", f"energy distance to the rejection reference (median of {len(refs)} "
                  "observations):", "", "| | noise floor | " + " | ".join(posterior) + " |",
                  "|---|" + "---:|" * (len(posterior) + 1),
                  f"| median | {np.median([r['noise floor'] for r in refs]):.3g} | "
                  + " | ".join(f"{np.median([r['ED ' + m] for r in refs]):.3g}"
                               for m in posterior) + " |"]  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()

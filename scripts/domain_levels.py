"""The level of each point-cloud domain's subset-simulation event S(x) ≥ level.

Rule: the largest level whose event still has a prior probability of at least 1e-3 on 95%
of held-out observations — tight enough to say something, loose enough that a rejection
reference (2·10⁵ prior draws → ≥ 200 accepted samples) exists for 95% of observations. (The
ground truth itself scores 1 in both domains — its own cut, its own contacts — so "a level
the truth reaches" would not constrain anything.)

For each of ``--observations`` held-out observations (from seed 0 on), ``--draws`` prior
samples are scored; q_o is the (1 − 1e-3) quantile of those scores; the level is the 5th
percentile of the q_o, rounded down to two decimals.

Run: ``python scripts/domain_levels.py [--observations 20] [--draws 20000]
[--domains completion grasp completion-views objects objects-views grasp-objects]``
(``completion-views``: the completion domain's depth-camera views, ``VIEW_LEVEL``;
``objects``, ``objects-views``, ``grasp-objects``: the shipped ``objects`` prior's held-out
random_urdfs objects, cut, seen and grasped — the domains' ``OBJECTS_LEVEL`` and
``OBJECTS_VIEW_LEVEL``).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from mace import domains


def quantiles(name: str, n_obs: int, draws: int, batch: int = 1024) -> np.ndarray:
    if name == "grasp":
        d = domains.get(name, layouts=("default", "ood"))
    elif name == "completion-views":  # the depth-camera views (VIEW_LEVEL)
        d = domains.get("completion").configured(observation="view")
    elif name == "objects":  # the objects prior's held-out objects, cut (OBJECTS_LEVEL)
        d = domains.get("completion").configured(prior_source="objects")
    elif name == "objects-views":  # ... and seen by a camera (OBJECTS_VIEW_LEVEL)
        d = domains.get("completion").configured(prior_source="objects", observation="view")
    elif name == "grasp-objects":  # ... and grasped (grasp's OBJECTS_LEVEL)
        d = domains.get("grasp", layouts=("default", "ood")).configured(prior_source="objects")
    else:
        d = domains.get(name)
    prior = d.prior()
    out = []
    for o in d.observations(n_obs):
        task = d.task(o)
        gen = torch.Generator().manual_seed(0)
        scores = []
        with torch.inference_mode():
            for _ in range(math.ceil(draws / batch)):
                scores.append(task.score(prior.sample(batch, generator=gen)).double())
        s = torch.cat(scores)[:draws].numpy()
        out.append(float(np.quantile(s, 1 - 1e-3)))
        print(f"  {name} {o.name}: quantile {out[-1]:.4f}, max {s.max():.4f}", flush=True)
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--observations", type=int, default=20)
    ap.add_argument("--draws", type=int, default=20_000)
    ap.add_argument("--domains", nargs="+", default=["completion", "grasp", "completion-views"])
    args = ap.parse_args()
    for name in args.domains:
        t0 = time.perf_counter()
        q = quantiles(name, args.observations, args.draws)
        level = math.floor(float(np.quantile(q, 0.05)) * 100) / 100
        print(
            f"{name}: level {level:.2f} (5th percentile of the per-observation quantiles "
            f"{np.quantile(q, 0.05):.4f}; min {q.min():.4f}, median {np.median(q):.4f}; "
            f"{len(q)} observations x {args.draws} draws, {time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()

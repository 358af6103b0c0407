"""The ``mace demo`` inferences: a whole run on a shipped prior and a built-in observation.

Each demo prints a prior-vs-posterior table with timings and writes PNG figures; the same
functions can be called from Python and return the numbers as a dict.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch

import mace
from mace import data, plots, priors, tasks
from mace.scoring import chamfer_k

__all__ = ["completion", "diversity", "print_table"]

#: seeds of the demo's held-out boxes start here (training uses seeds 0 and 1_000_003)
HELDOUT_SEED = 2_000_000


def diversity(clouds: torch.Tensor) -> float:
    """Mean pairwise Chamfer distance (k=1) between the clouds (n, N, 3): one batched call."""
    n = clouds.shape[0]
    a = clouds.repeat_interleave(n, dim=0)
    b = clouds.repeat(n, 1, 1)
    d = chamfer_k(a, b, k=1).reshape(n, n)
    return float(d[~torch.eye(n, dtype=torch.bool)].mean())


def _cloud_stats(model: Any, task: Any, gt: torch.Tensor, n: int, seed: int) -> dict[str, float]:
    torch.manual_seed(seed)
    with torch.no_grad():
        draw = model.sample(256)
    points = getattr(draw, "points", draw)
    scores = task.score(draw)
    to_gt = chamfer_k(points[:n], gt, k=1)
    return {
        "mean score": float(scores.mean()),
        "CD to truth (mean)": float(to_gt.mean()),
        "CD to truth (best)": float(to_gt.min()),
        "diversity": diversity(points[:16]),
    }


def print_table(rows: dict[str, dict[str, float]], title: str) -> None:
    """Print ``{column: {metric: value}}`` as an aligned table."""
    cols = list(rows)
    metrics = list(rows[cols[0]])
    width = max(len(m) for m in metrics) + 2
    print(f"\n{title}")
    print("".ljust(width) + "".join(c.rjust(12) for c in cols))
    for m in metrics:
        print(m.ljust(width) + "".join(f"{rows[c][m]:12.4g}" for c in cols))


def completion(
    seed: int = 0,
    out: str | Path = "mace-demo/completion",
    *,
    steps: int = 4000,
    progress: bool = True,
) -> dict[str, Any]:
    """Point-cloud completion (seed appendix C) on the shipped ``boxes`` prior.

    A held-out box is cut by a random plane; the prior is tuned with the seed's schedule
    (T=4000, N=256, K=128, batch 128, Adam 1e-3, q=1/32) to explain the partial cloud.
    Writes ``prior.png``, ``posterior.png`` (samples in grey, the observation in orange) and
    ``scores.png`` to ``out``; returns the table and timings.
    """
    out = Path(out)
    gt_np = data.boxes(1, seed=HELDOUT_SEED + seed)[0]
    partial, plane = data.random_cut(gt_np, seed=seed)
    task = tasks.CompletionTask(partial, plane, k=5, tau=0.1)
    gt = torch.from_numpy(gt_np)
    prior = priors.load("boxes")
    t0 = time.perf_counter()
    result = mace.tune(
        prior,
        task,
        steps=steps,
        samples=256,
        resample_every=128,
        batch=128,
        quantile=1 / 32,
        lr=1e-3,
        seed=seed,
        progress=progress,
    )
    wall = time.perf_counter() - t0
    rows = {
        "prior": _cloud_stats(prior, task, gt, 64, seed),
        "posterior": _cloud_stats(result.model, task, gt, 64, seed),
    }
    tm = result.timings
    timing = {
        "decode s": tm["sample"],
        "score s": tm["score"],
        "update s": tm["log_prob"] + tm["optimizer"],
        "other s": tm["overhead"],
        "total s": wall,
    }
    print_table(rows, f"completion: {len(partial)} observed points, {steps} steps")
    print("\ntime: " + ", ".join(f"{k} {v:.2f}" for k, v in timing.items()))
    torch.manual_seed(seed)
    with torch.no_grad():
        before, after = prior.sample(8), result.model.sample(8)
    files = [
        plots.save(
            plots.plot_clouds(before, observation=partial, suptitle="prior")[0], out / "prior.png"
        ),
        plots.save(
            plots.plot_clouds(after, observation=partial, suptitle="posterior (MACE)")[0],
            out / "posterior.png",
        ),
        plots.save(result.plot()[0], out / "scores.png"),
    ]
    print("figures: " + ", ".join(files))
    return {"table": rows, "timing": timing, "result": result, "figures": files}

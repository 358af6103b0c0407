"""The grasping domain's experiments (seed appendix A): ``mace eval grasp``, ``mace demo grasp``.

For each held-out procedural airplane (``mace.data.airplanes(n, seed=HELDOUT_SEED)``, in its
canonical pose, as ShapeNet's test objects are) and each finger layout (``"default"``, the
training layout, and ``"ood"``, a finger onto the tail where the training layout never had
one), three ways of answering "which shapes fit these contacts":

- **prior** — the shipped ``airplanes`` VAE as trained, untouched;
- **MACE** — the same prior tuned to the observation with the seed's schedule
  (:data:`GRASP_SCHEDULE`: T=2500, N=256, K=32, batch N/2, Adam 2e-4, q=1/16), latent proxy;
- **CVAE** — the shipped ``airplanes-cvae`` baseline, conditioned on the observed contacts
  (it was trained with the default layout only, so under ``"ood"`` its condition is out of
  distribution).

Per method and object: the mean grasp score of ``samples`` samples (1 = every finger stops at
the observed depth), the mean Chamfer distance (k = 1, squared distances summed over the 2048
points, both ways) of those samples to the ground-truth cloud, and the wall time of the
inference (tuning + drawing for MACE, drawing for the others). Tables report mean ± std over
the objects.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

import mace
from mace import data, plots, priors
from mace.demos import diversity
from mace.errors import InputError
from mace.models.cvae import contact_condition
from mace.scoring import chamfer_k
from mace.tasks import GraspTask

__all__ = ["GRASP_SCHEDULE", "HELDOUT_SEED", "METHODS", "demo", "evaluate", "format_table"]

#: Seed of the held-out airplanes (training uses seeds 0 and 1_000_003).
HELDOUT_SEED = 2_000_000
#: The seed's grasping tuning schedule (``mace.tune`` keyword arguments).
GRASP_SCHEDULE: dict[str, Any] = dict(
    steps=2500, samples=256, resample_every=32, batch=128, quantile=1 / 16, lr=2e-4
)
METHODS = ("prior", "MACE", "CVAE")


def _summarise(points: torch.Tensor, task: GraspTask, gt: torch.Tensor) -> dict[str, float]:
    scores = task.score(points)
    to_gt = chamfer_k(points, gt, k=1)
    return {
        "score": float(scores.mean()),
        "CD": float(to_gt.mean()),
        "CD best": float(to_gt.min()),
    }


def infer_one(
    ground_truth: Any,
    fingers: str | Any = "default",
    *,
    samples: int = 64,
    steps: int = GRASP_SCHEDULE["steps"],
    seed: int = 0,
    prior: Any | None = None,
    cvae: Any | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Prior, MACE and CVAE on one ground-truth cloud ``(N, 3)`` under layout ``fingers``.

    Returns ``{"task", "result" (the TuneResult), method: {"score", "CD", "CD best",
    "time s", "points" (samples, N, 3)}}``. ``prior`` / ``cvae`` default to the shipped
    ``airplanes`` / ``airplanes-cvae`` (a fresh prior copy is tuned each call).
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise InputError(f"samples: expected a positive integer, got {samples!r}")
    gt = torch.as_tensor(np.asarray(ground_truth, dtype=np.float32))
    task = GraspTask(gt, fingers=fingers)
    out: dict[str, Any] = {"task": task}
    base = prior if prior is not None else priors.load("airplanes")
    tuned_from = copy.deepcopy(base)  # tune a copy: ``prior`` stays as given
    gen = torch.Generator().manual_seed(seed)

    t0 = time.perf_counter()
    with torch.no_grad():
        pts = base.sample(samples, generator=gen).points
    out["prior"] = dict(_summarise(pts, task, gt), **{"time s": time.perf_counter() - t0})
    out["prior"]["points"] = pts

    t0 = time.perf_counter()
    result = mace.tune(
        tuned_from, task, **dict(GRASP_SCHEDULE, steps=steps), seed=seed, progress=progress
    )
    with torch.no_grad():
        pts = result.model.sample(samples, generator=gen).points
    out["MACE"] = dict(_summarise(pts, task, gt), **{"time s": time.perf_counter() - t0})
    out["MACE"]["points"] = pts
    out["result"] = result

    model = cvae if cvae is not None else priors.load("airplanes-cvae")
    t0 = time.perf_counter()
    c = contact_condition(task.contacts, task.observation[1])
    pts = model.sample(c, samples, generator=gen)
    out["CVAE"] = dict(_summarise(pts, task, gt), **{"time s": time.perf_counter() - t0})
    out["CVAE"]["points"] = pts
    return out


def evaluate(
    objects: int = 20,
    layouts: Sequence[str] = ("default", "ood"),
    *,
    samples: int = 64,
    steps: int = GRASP_SCHEDULE["steps"],
    seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """The grasping evaluation (module doc) on ``objects`` held-out airplanes.

    Returns ``{layout: {method: {metric: (mean, std)}}}`` under ``"summary"`` and the
    per-object values under ``"per_object"`` (``{layout: {method: {metric: [..]}}}``).
    """
    if isinstance(objects, bool) or not isinstance(objects, int) or objects < 1:
        raise InputError(f"objects: expected a positive integer, got {objects!r}")
    for layout in layouts:
        if layout not in ("default", "ood"):
            raise InputError(f"layouts: expected 'default' or 'ood', got {layout!r}")
    clouds = data.airplanes(objects, seed=HELDOUT_SEED)
    prior, cvae = priors.load("airplanes"), priors.load("airplanes-cvae")
    metrics = ("score", "CD", "time s")
    per: dict[str, dict[str, dict[str, list[float]]]] = {
        layout: {m: {k: [] for k in metrics} for m in METHODS} for layout in layouts
    }
    bar = tqdm(total=objects * len(layouts), desc="eval grasp", disable=not progress)
    for layout in layouts:
        for i in range(objects):
            r = infer_one(
                clouds[i],
                layout,
                samples=samples,
                steps=steps,
                seed=seed + i,
                prior=prior,
                cvae=cvae,
            )
            for m in METHODS:
                for k in metrics:
                    per[layout][m][k].append(r[m][k])
            bar.update(1)
    bar.close()
    summary = {
        layout: {
            m: {k: (float(np.mean(v)), float(np.std(v))) for k, v in per[layout][m].items()}
            for m in METHODS
        }
        for layout in layouts
    }
    return {"summary": summary, "per_object": per, "objects": objects, "samples": samples}


def format_table(summary: dict[str, dict[str, tuple[float, float]]], title: str) -> str:
    """``{method: {metric: (mean, std)}}`` as an aligned text table."""
    methods = list(summary)
    metrics = list(summary[methods[0]])
    width = max(len(m) for m in metrics) + 2
    lines = [title, "".ljust(width) + "".join(m.rjust(20) for m in methods)]
    for k in metrics:
        cells = []
        for m in methods:
            mean, std = summary[m][k]
            cells.append(f"{mean:.3g} ± {std:.2g}".rjust(20))
        lines.append(k.ljust(width) + "".join(cells))
    return "\n".join(lines)


def demo(
    ood: bool = False,
    seed: int = 0,
    out: str | Path = "mace-demo/grasp",
    *,
    steps: int = GRASP_SCHEDULE["steps"],
    progress: bool = True,
) -> dict[str, Any]:
    """``mace demo grasp [--ood]``: one held-out airplane, prior vs MACE vs CVAE.

    Prints the table (mean score, Chamfer to the truth, diversity, time) and writes
    ``prior.png``, ``posterior.png``, ``cvae.png`` (samples in grey, the fingers as orange
    cylinders at the observed contacts), ``truth.png`` and ``scores.png`` to ``out``.
    """
    layout = "ood" if ood else "default"
    out = Path(out)
    gt = data.airplanes(seed + 1, seed=HELDOUT_SEED)[seed]
    t0 = time.perf_counter()
    r = infer_one(gt, layout, samples=64, steps=steps, seed=seed, progress=progress)
    task: GraspTask = r["task"]
    rows = {
        m: {
            "mean score": r[m]["score"],
            "CD to truth (mean)": r[m]["CD"],
            "CD to truth (best)": r[m]["CD best"],
            "diversity": diversity(r[m]["points"][:16]),
            "time s": r[m]["time s"],
        }
        for m in METHODS
    }
    hits = int(task.observation[1].sum())
    from mace.demos import print_table

    print_table(rows, f"grasp ({layout} fingers, {hits}/{task.fingers} touched), {steps} steps")
    tm = r["result"].timings
    print(
        "\nMACE time: "
        + ", ".join(
            f"{k} {v:.2f}"
            for k, v in {
                "decode s": tm["sample"],
                "score s": tm["score"],
                "update s": tm["log_prob"] + tm["optimizer"],
                "other s": tm["overhead"],
                "total s": time.perf_counter() - t0,
            }.items()
        )
    )
    fingers = (task.contacts, task.directions, task.radius)
    files = [
        plots.save(
            plots.plot_clouds(gt, fingers=fingers, suptitle="ground truth")[0], out / "truth.png"
        )
    ]
    for m, name in (("prior", "prior"), ("MACE", "posterior"), ("CVAE", "cvae")):
        title = {"prior": "prior", "MACE": "posterior (MACE)", "CVAE": "CVAE"}[m]
        fig, _ = plots.plot_clouds(r[m]["points"], fingers=fingers, suptitle=f"{title}, {layout}")
        files.append(plots.save(fig, out / f"{name}.png"))
    files.append(plots.save(r["result"].plot()[0], out / "scores.png"))
    print("figures: " + ", ".join(files))
    return {"table": rows, "result": r["result"], "figures": files, "layout": layout}

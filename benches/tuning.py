"""Whole tuning runs on the shipped priors, timed, next to the paper's GPU times.

Run: ``python benches/tuning.py [--steps N] [--grasp-steps N]``. Each run uses the
seed's schedule; the table splits the wall time into sampling/decoding, scoring and the
gradient updates (``TuneResult.timings``). For the completion domain the same run is also
timed with the score computed by a torch brute force (``cdist`` + ``topk``) instead of the
Rust ``chamfer_k`` — the alternative a user would write — for a fixed fraction of the steps.
"""

from __future__ import annotations

import argparse
import time

import torch

import mace
from mace import domains, tasks
from mace._machine import machine_line

PAPER_GPU_SECONDS = {"completion": 40.0, "grasp": 25.0}


class TorchCompletionTask(tasks.CompletionTask):
    """The completion score with CD_k computed by a torch brute force (the alternative)."""

    def chamfer(self, x):  # type: ignore[override]
        pts, mask = self.simulate(x)
        t = self.partial
        out = torch.empty(pts.shape[0])
        for i in range(pts.shape[0]):  # masks differ per sample: one cloud at a time
            p = pts[i][mask[i]]
            if p.shape[0] < self.k:
                out[i] = float("inf")
                continue
            d = torch.cdist(p, t).square()
            total = d.topk(self.k, dim=0, largest=False).values.sum()
            if not self.one_sided:
                total = total + d.topk(self.k, dim=1, largest=False).values.sum()
            out[i] = total / self.k
        return out


def completion(steps: int, task_cls: type = tasks.CompletionTask) -> dict[str, float]:
    """The tuning of ``mace demo completion`` (seed schedule) on its held-out box."""
    d = domains.get("completion")
    o = d.observations(1)[0]
    task = task_cls(o.partial, o.plane, k=d.k, tau=d.tau)
    prior = d.prior()
    t0 = time.perf_counter()
    res = mace.tune(prior, task, schedule=d.schedule, steps=steps, seed=0, progress=False)
    wall = time.perf_counter() - t0
    tm = res.timings
    return {
        "wall": wall,
        "sample": tm["sample"],
        "score": tm["score"],
        "update": tm["log_prob"] + tm["optimizer"],
        "final mean score": float(res.history.mean[-1]),
    }


def grasp(steps: int, fingers: str = "default") -> dict[str, float]:
    """The grasping tuning of ``mace demo grasp`` (seed schedule) on held-out airplane 0."""
    d = domains.get("grasp", layouts=(fingers,))
    o = d.observations(1)[0]
    task, prior = d.task(o), d.prior()
    t0 = time.perf_counter()
    res = mace.tune(prior, task, schedule=d.schedule, steps=steps, seed=0, progress=False)
    wall = time.perf_counter() - t0
    tm = res.timings
    return {
        "wall": wall,
        "sample": tm["sample"],
        "score": tm["score"],
        "update": tm["log_prob"] + tm["optimizer"],
    }


def main() -> None:
    print(f"machine: {machine_line()}")
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=4000, help="completion steps (seed: 4000)")
    ap.add_argument("--torch-steps", type=int, default=512, help="steps for the torch variant")
    ap.add_argument("--grasp-steps", type=int, default=2500, help="grasp steps (seed: 2500)")
    args = ap.parse_args()
    print(f"mace {mace.__version__}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| run | steps | wall s | sample s | score s | update s | paper GPU s |")
    print("|---|---|---|---|---|---|---|")
    r = completion(args.steps)
    paper = PAPER_GPU_SECONDS["completion"] * args.steps / 4000
    print(
        f"| completion (mace) | {args.steps} | {r['wall']:.2f} | {r['sample']:.2f} | "
        f"{r['score']:.2f} | {r['update']:.2f} | {paper:.1f} |"
    )
    if args.grasp_steps:
        for fingers in ("default", "ood"):
            g = grasp(args.grasp_steps, fingers)
            paper = PAPER_GPU_SECONDS["grasp"] * args.grasp_steps / 2500
            print(
                f"| grasp, {fingers} fingers (mace) | {args.grasp_steps} | {g['wall']:.2f} | "
                f"{g['sample']:.2f} | {g['score']:.2f} | {g['update']:.2f} | {paper:.1f} |"
            )
    if args.torch_steps:
        t = completion(args.torch_steps, TorchCompletionTask)
        print(
            f"| completion (torch scoring) | {args.torch_steps} | {t['wall']:.2f} | "
            f"{t['sample']:.2f} | {t['score']:.2f} | {t['update']:.2f} | |"
        )
        per_r = r["score"] / max(1, -(-args.steps // 128))
        per_t = t["score"] / max(1, -(-args.torch_steps // 128))
        print(f"\nscore time per resample: mace {per_r * 1e3:.0f} ms, torch {per_t * 1e3:.0f} ms "
              f"({per_t / per_r:.1f}×)")  # fmt: skip


if __name__ == "__main__":
    main()

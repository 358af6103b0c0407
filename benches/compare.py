"""Side-by-side timings of mace's scorers against the alternatives a user could pick.

Every contender runs in this one process on the same inputs; the table reports the best of
``--repeat`` runs and the ratio to mace. Run: ``python benches/compare.py`` (``--quick`` for
a smaller case set).

Inputs are uniform in a cube (volumetric clouds: the hardest case for mace's box pruning;
surface clouds such as scans are faster). Contenders for the k-wise Chamfer distance:
- torch brute force: ``cdist`` + ``topk``, chunked over the batch (all torch threads);
- scipy ``cKDTree`` with ``workers=-1``: one tree on the target, one per sample cloud.
"""

from __future__ import annotations

import argparse
import os
from functools import partial

import numpy as np
import torch
from _timing import best_of, row

import mace
from mace import scoring
from mace._machine import machine_line


def torch_chamfer(s: np.ndarray, t: np.ndarray, k: int, one_sided: bool, chunk: int = 16):
    st, tt = torch.from_numpy(s), torch.from_numpy(t)
    out = []
    with torch.inference_mode():
        for i in range(0, st.shape[0], chunk):
            d = torch.cdist(st[i : i + chunk], tt[None]).square_()  # (c, N, M)
            total = d.topk(k, dim=1, largest=False).values.sum(dim=(1, 2))
            if not one_sided:
                total += d.topk(k, dim=2, largest=False).values.sum(dim=(1, 2))
            out.append(total / k)
    return torch.cat(out).numpy()


def scipy_chamfer(s: np.ndarray, t: np.ndarray, k: int, one_sided: bool):
    from scipy.spatial import cKDTree

    total = np.zeros(s.shape[0])
    if not one_sided:
        d, _ = cKDTree(t).query(s.reshape(-1, 3), k=k, workers=-1)
        total += np.square(d).reshape(s.shape[0], -1).sum(axis=1)
    for b in range(s.shape[0]):
        d, _ = cKDTree(s[b]).query(t, k=k, workers=-1)
        total[b] += np.square(d).sum()
    return total / k


def torch_knn1(q: np.ndarray, r: np.ndarray, chunk: int = 16):
    qt, rt = torch.from_numpy(q), torch.from_numpy(r)
    with torch.inference_mode():
        return torch.cat(
            [
                torch.cdist(qt[i : i + chunk], rt[i : i + chunk]).argmin(dim=2)
                for i in range(0, len(qt), chunk)
            ]
        ).numpy()


def main() -> None:
    print(f"machine: {machine_line()}")
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="64 clouds instead of 256")
    args = ap.parse_args()
    threads = os.cpu_count() or 1
    torch.set_num_threads(threads)
    rng = np.random.default_rng(0)
    batch = 64 if args.quick else 256
    print(
        f"mace {mace.__version__}, kernels: {scoring.simd_level()}, {mace._core.num_threads()} "
        f"threads; torch {torch.__version__} ({torch.get_num_threads()} threads)\n"
    )
    cases = [
        (f"{batch}×2048 vs 1024, k=5, two-sided", 1024, False),
        (f"{batch}×2048 vs 700, k=5, one-sided", 700, True),
    ]
    print("| contender                          |   time ms | vs mace   | max rel diff |")
    print("|------------------------------------|-----------|-----------|--------------|")
    for title, m, one_sided in cases:
        s = rng.uniform(-0.5, 0.5, (batch, 2048, 3)).astype(np.float32)
        t = rng.uniform(-0.5, 0.5, (m, 3)).astype(np.float32)
        print(f"| **{title}** | | | |")
        ref_t, ref = best_of(partial(scoring.chamfer_k, s, t, 5, one_sided), args.repeat)
        print(row("mace.scoring.chamfer_k", ref_t, ref_t, None))
        for name, fn in (
            ("torch cdist+topk (chunks of 16)", partial(torch_chamfer, s, t, 5, one_sided)),
            ("scipy cKDTree (workers=-1)", partial(scipy_chamfer, s, t, 5, one_sided)),
        ):
            secs, out = best_of(fn, args.repeat)
            err = float(np.max(np.abs(out - ref) / np.abs(out)))
            print(row(name, secs, ref_t, err))
    q = rng.uniform(-0.5, 0.5, (64, 2048, 3)).astype(np.float32)
    r = rng.uniform(-0.5, 0.5, (64, 2048, 3)).astype(np.float32)
    print("| **VAE loss neighbours: 64×2048 vs 64×2048, k=1** | | | |")
    ref_t, ref = best_of(lambda: scoring.knn(q, r, 1)[..., 0], args.repeat)
    print(row("mace.scoring.knn", ref_t, ref_t, None))
    secs, out = best_of(lambda: torch_knn1(q, r), args.repeat)
    agree = float(np.mean(out != ref))
    print(
        row("torch cdist+argmin (chunks of 16)", secs, ref_t, agree)
        + "  (last column: index mismatch rate)"
    )


if __name__ == "__main__":
    main()

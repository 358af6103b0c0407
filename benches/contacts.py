"""Side-by-side timings of mace's finger contacts against vectorised torch and numpy.

Every contender runs in this one process on the same inputs; the table reports the best of
``--repeat`` runs and the ratio to mace. Run: ``python benches/contacts.py``.

The case is the grasping task's: 256 sampled airplane-sized clouds × 2048 points (uniform in
a unit cube here: every finger passes through the cloud), the task's 5 fingers, radius 0.04.
Contenders, written the way a user would vectorise the definition:
- torch: all (B, N, F) projections with ``einsum``, the perpendicular distances, a masked
  ``min`` over the points (all torch threads, inference mode);
- numpy: the same with numpy broadcasting.
The last column is the largest depth difference to mace's result (misses must agree).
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
from mace.tasks.grasp import DEFAULT_FINGERS


def torch_contacts(s: np.ndarray, d: np.ndarray, radius: float):
    st, dt = torch.from_numpy(s), torch.from_numpy(d.astype(s.dtype))
    with torch.inference_mode():
        t = torch.einsum("bni,fi->bnf", st, dt)  # (B, N, F)
        perp2 = (st * st).sum(-1, keepdim=True) - t * t  # ‖p‖² − (p·d)²
        masked = torch.where(perp2 <= radius * radius, t, torch.inf)
        depth, idx = masked.min(dim=1)  # (B, F)
        hit = torch.isfinite(depth)
        points = torch.gather(st, 1, idx[..., None].expand(-1, -1, 3))
        return points.numpy(), torch.where(hit, depth, torch.nan).numpy(), hit.numpy()


def numpy_contacts(s: np.ndarray, d: np.ndarray, radius: float):
    d = d.astype(s.dtype)
    t = np.einsum("bni,fi->bnf", s, d)
    perp2 = np.einsum("bni,bni->bn", s, s)[..., None] - t * t
    masked = np.where(perp2 <= radius * radius, t, np.inf)
    idx = masked.argmin(axis=1)
    depth = np.take_along_axis(masked, idx[:, None], 1)[:, 0]
    hit = np.isfinite(depth)
    points = np.take_along_axis(s, idx[..., None], axis=1)
    return points, np.where(hit, depth, np.nan), hit


def main() -> None:
    print(f"machine: {machine_line()}")
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    threads = os.cpu_count() or 1
    torch.set_num_threads(threads)
    rng = np.random.default_rng(0)
    print(
        f"mace {mace.__version__}, kernels: {scoring.simd_level()}, {mace._core.num_threads()} "
        f"threads; torch {torch.__version__} ({torch.get_num_threads()} threads)\n"
    )
    d = DEFAULT_FINGERS
    print("| contender                          |   time ms | vs mace   | max depth diff |")
    print("|------------------------------------|-----------|-----------|----------------|")
    for dtype in (np.float32, np.float64):
        s = rng.uniform(-0.5, 0.5, (256, 2048, 3)).astype(dtype)
        print(f"| **256×2048, 5 fingers, r=0.04, {np.dtype(dtype).name}** | | | |")
        ref_t, ref = best_of(partial(scoring.finger_contacts, s, d, 0.04), args.repeat)
        print(row("mace.scoring.finger_contacts", ref_t, ref_t, None, digits=2))
        for name, fn in (
            ("torch einsum + masked min", partial(torch_contacts, s, d, 0.04)),
            ("numpy einsum + masked argmin", partial(numpy_contacts, s, d, 0.04)),
        ):
            secs, out = best_of(fn, args.repeat)
            assert (out[2] == ref[2]).all(), f"{name}: hits disagree with mace"
            err = float(np.nanmax(np.abs(out[1] - ref[1])))
            print(row(name, secs, ref_t, err, digits=2))
    from mace.data import airplane_meshes

    mesh = airplane_meshes(1, seed=0)[0]
    print(f"| **one airplane mesh ({len(mesh.faces)} triangles), 5 fingers × 61 rays** | | | |")
    secs, _ = best_of(
        partial(scoring.finger_contacts_mesh, mesh.vertices, mesh.faces, d, 0.04), args.repeat
    )
    print(
        row("mace.scoring.finger_contacts_mesh", secs, secs, None, digits=2) + "  (incl. BVH build)"
    )


if __name__ == "__main__":
    main()

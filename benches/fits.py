"""Geometric fits on adversarial inputs: fit_capsules (1, 2, 8 pieces) and hull_vertices on
1,000 vertices that are collinear, coplanar, duplicated, identical, needle-thin, 1e6 away or
1e-12 small, next to the same count of generic points, in one run.

Run: ``python benches/fits.py [--points 1000]``. The hardening issue asks for under 1 s per
fit on any input of up to 1,000 vertices; the tests only guard against hangs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mace import _core
from mace._machine import machine_line


def inputs(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    sphere = rng.normal(size=(n, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    return {
        "generic": rng.uniform(-1, 1, (n, 3)),
        "collinear": np.c_[rng.uniform(0, 1, n), np.zeros((n, 2))] @ rot,
        "coplanar": np.c_[rng.uniform(0, 1, (n, 2)), np.zeros(n)] @ rot,
        "circle": np.c_[np.cos(np.arange(n)), np.sin(np.arange(n)), np.zeros(n)],
        "identical": np.full((n, 3), 0.3),
        "duplicates": np.repeat(rng.uniform(-1, 1, (10, 3)), n // 10, axis=0),
        "needle": rng.uniform(-1, 1, (n, 3)) * [1, 1e-7, 1e-7],
        "ellipsoid": sphere * [1.0, 0.05, 0.05],
        "offset 1e6": rng.uniform(-1, 1, (n, 3)) + 1e6,
        "tiny 1e-12": rng.uniform(-1, 1, (n, 3)) * 1e-12,
    }


def timed(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def main() -> None:
    print(f"machine: {machine_line()}")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--points", type=int, default=1000)
    n = p.parse_args().points
    print(f"| {n} vertices | capsules ×1 s | ×2 s | ×8 s | hull s |")
    print("|---|---:|---:|---:|---:|")
    worst = 0.0
    for name, pts in inputs(n).items():
        pts = np.ascontiguousarray(pts, dtype=np.float64)
        row = [timed(_core.fit_capsules, pts, k, 0.0) for k in (1, 2, 8)]
        row.append(timed(_core.hull_vertices, pts))
        worst = max(worst, *row)
        print(f"| {name} | " + " | ".join(f"{t:.3f}" for t in row) + " |")
    print(f"\nslowest fit: {worst:.3f} s")


if __name__ == "__main__":
    main()

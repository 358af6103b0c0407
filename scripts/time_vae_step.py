"""Time one training step of the boxes VAE for several encoder point-subset sizes.

Usage: python scripts/time_vae_step.py [--threads 2] [--reps 5]
Prints the median wall time of a full step (forward, Chamfer via mace.scoring.knn, backward,
Adam) at batch 64, and its parts, for encoder subsets of 2048 / 1024 / 512 / 256 points.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from mace.data import boxes
from mace.models.vae import PointCloudVAE, chamfer_distance
from mace.training import random_point_subset, rotate_z


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--subsets", type=int, nargs="*", default=[2048, 1024, 512, 256])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    vae = PointCloudVAE()
    opt = torch.optim.Adam(vae.parameters(), lr=2e-4)
    data = torch.from_numpy(boxes(64, 2048, seed=0))
    g = torch.Generator().manual_seed(0)
    for m in args.subsets:
        steps, enc = [], []
        for _ in range(args.reps):
            t0 = time.perf_counter()
            x = rotate_z(data, (torch.rand(64, generator=g) * 2 - 1) * torch.pi)
            x_in = random_point_subset(x, m, g)
            terms = vae.loss(x_in, x, beta_rec=1.0, beta_kl=0.1, generator=g)
            opt.zero_grad(set_to_none=True)
            terms.loss.backward()
            opt.step()
            steps.append(time.perf_counter() - t0)
            t1 = time.perf_counter()
            mu, logvar = vae.encode(x_in)
            (mu.sum() + logvar.sum()).backward()
            enc.append(time.perf_counter() - t1)
        print(
            f"encoder points {m:5d}: step {statistics.median(steps):.3f} s  "
            f"(encoder fwd+bwd {statistics.median(enc):.3f} s)",
            flush=True,
        )
    t0 = time.perf_counter()
    for _ in range(args.reps):
        recon = vae.decode(torch.randn(64, 128))
        chamfer_distance(recon, data).sum().backward()
    print(
        f"chamfer (knn both ways + grad), 64 x 2048: {(time.perf_counter() - t0) / args.reps:.3f} s"
    )


if __name__ == "__main__":
    main()

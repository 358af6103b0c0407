"""Figures of merit shared by the domains: Chamfer to a ground truth, diversity of a draw."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from mace.scoring import chamfer_k

__all__ = ["chamfer_to_truth", "diversity"]


def _points(x: Any) -> torch.Tensor:
    pts = getattr(x, "points", x)
    if isinstance(pts, np.ndarray):
        pts = torch.from_numpy(np.ascontiguousarray(pts, dtype=np.float32))
    return torch.as_tensor(pts).detach().to("cpu", torch.float32).contiguous()


def diversity(clouds: Any) -> float:
    """Mean pairwise Chamfer distance (k = 1) between the clouds ``(n, N, 3)`` (one batched
    call over the n·(n−1) ordered pairs); 0 for fewer than two clouds."""
    c = _points(clouds)
    n = c.shape[0]
    if n < 2:
        return 0.0
    a = c.repeat_interleave(n, dim=0)
    b = c.repeat(n, 1, 1)
    d = torch.as_tensor(chamfer_k(a, b, k=1)).reshape(n, n)
    return float(d[~torch.eye(n, dtype=torch.bool)].mean())


def chamfer_to_truth(clouds: Any, truth: Any) -> torch.Tensor:
    """Symmetric Chamfer distance (k = 1, squared distances summed over the points) of each
    cloud ``(n, N, 3)`` to the ground-truth cloud ``(M, 3)``: ``(n,)``."""
    return torch.as_tensor(chamfer_k(_points(clouds), _points(truth), k=1))

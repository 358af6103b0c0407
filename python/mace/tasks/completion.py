"""Point-cloud completion (seed appendix): infer full clouds from a partial one.

The simulator cuts each sampled cloud with the plane that produced the observation; the
score compares the cut sample o' with the observed partial cloud o::

    S(o', o) = exp(−τ · CD_k(o', o)),   k = 5, τ = 0.1

The whole batch is scored by one masked :func:`mace.scoring.chamfer_k` call (the mask is the
kept side of the plane), so no sample is ever copied out or looped over.

Which Chamfer. The default is the symmetric CD_k of the seed and the SPEC: the observed → sample
term rewards covering the observation, the sample → observed term penalises a sample whose kept
side holds points the observation does not have (a box too large on the visible side). With
``one_sided=True`` only the observed → sample term is kept (coverage only; more forgiving of
extra points, e.g. when the observation is noisy or sparser than the samples).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mace.data.boxes import Plane, random_cut
from mace.errors import InputError
from mace.scoring import chamfer_k


def _as_points(x: Any) -> Tensor:
    """The (n, N, 3) points of a raw tensor / array or of an object with ``.points``."""
    pts = getattr(x, "points", x)
    if isinstance(pts, np.ndarray):
        pts = torch.from_numpy(pts)
    if not isinstance(pts, Tensor):
        raise InputError(
            f"x must be a tensor (n, N, 3) or an object with .points, got {type(x).__name__}"
        )
    if pts.ndim == 2 and pts.shape[-1] == 3:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise InputError(f"x must have shape (n, N, 3), got {tuple(pts.shape)}")
    return pts


class CompletionTask:
    """Score samples by how well their cut by ``plane`` matches the observed ``partial`` cloud.

    Args:
        partial: (M, 3) observed partial cloud (numpy or torch), finite, M >= k.
        plane: the :class:`mace.data.Plane` of the cut (kept side: ``plane.keep``).
        k: neighbours of the k-wise Chamfer distance (seed: 5).
        tau: temperature τ > 0 of the score (seed: 0.1).
        one_sided: keep only the observed → sample Chamfer term (see the module doc).

    ``score(x)`` takes a tensor (n, N, 3) or any object with ``.points`` (e.g. a
    :class:`mace.models.LatentSamples` draw) and returns (n,) float32 scores in [0, 1]; a
    sample with fewer than k points on the kept side scores 0.
    """

    def __init__(
        self,
        partial: Any,
        plane: Plane,
        k: int = 5,
        tau: float = 0.1,
        *,
        one_sided: bool = False,
    ) -> None:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise InputError(f"k must be a positive int, got {k!r}")
        if (
            isinstance(tau, bool)
            or not isinstance(tau, (int, float))
            or not (math.isfinite(tau) and tau > 0)
        ):
            raise InputError(f"tau must be a positive finite number, got {tau!r}")
        if not isinstance(plane, Plane):
            raise InputError(f"plane must be a mace.data.Plane, got {type(plane).__name__}")
        if isinstance(partial, np.ndarray):
            partial = torch.from_numpy(np.ascontiguousarray(partial))
        if not isinstance(partial, Tensor):
            raise InputError(
                f"partial must be a numpy array or torch tensor (M, 3), got {type(partial)}"
            )
        if partial.ndim != 2 or partial.shape[1] != 3:
            raise InputError(f"partial must have shape (M, 3), got {tuple(partial.shape)}")
        if partial.shape[0] == 0:
            raise InputError("partial is empty: the observed partial cloud needs points")
        if partial.shape[0] < k:
            raise InputError(f"partial has {partial.shape[0]} points, fewer than k={k}")
        if not partial.is_floating_point():
            raise InputError(f"partial must be a float array, got {partial.dtype}")
        if not bool(torch.isfinite(partial).all()):
            raise InputError("partial contains NaN or inf")
        self.partial = partial.detach().to("cpu", torch.float32).contiguous()
        self.plane = plane
        self.k = int(k)
        self.tau = float(tau)
        self.one_sided = bool(one_sided)

    @classmethod
    def from_cloud(
        cls, cloud: Any, seed: int | np.random.Generator | None = 0, **kwargs: Any
    ) -> CompletionTask:
        """Observe a full cloud (N, 3) through :func:`mace.data.random_cut`."""
        partial, plane = random_cut(cloud, seed=seed)
        return cls(partial, plane, **kwargs)

    def simulate(self, x: Any) -> tuple[Tensor, Tensor]:
        """The simulator: (points (n, N, 3), mask (n, N) of the points on the kept side)."""
        pts = _as_points(x).detach().to("cpu", torch.float32)
        return pts, self.plane.keep(pts)

    def chamfer(self, x: Any) -> Tensor:
        """CD_k(cut sample, partial) per sample, (n,); +inf with fewer than k kept points."""
        pts, mask = self.simulate(x)
        if pts.shape[0] == 0:
            return torch.zeros(0)
        return chamfer_k(
            pts.contiguous(),
            self.partial,
            k=self.k,
            one_sided=self.one_sided,
            sample_mask=mask.contiguous(),
        )

    def score(self, x: Any) -> Tensor:
        """exp(−τ · CD_k(cut sample, partial)), (n,) float32 in [0, 1]."""
        cd = torch.as_tensor(self.chamfer(x), dtype=torch.float32)
        return torch.exp(-self.tau * cd)  # exp(-inf) = 0: too few points on the kept side

    __call__ = score

    def __repr__(self) -> str:
        side = "one-sided" if self.one_sided else "symmetric"
        return (
            f"CompletionTask(partial={tuple(self.partial.shape)}, k={self.k}, tau={self.tau}, "
            f"{side})"
        )


__all__ = ["CompletionTask"]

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

Without a plane. A real scan (``mace infer``, :func:`mace.data.read_cloud`) comes without
the plane that hid the rest of the object. With ``plane=None`` nothing is cut: the score is
the one-sided Chamfer from the observation to the whole, unmasked sample::

    S(x, o) = exp(−τ · CD_k^{o→x}),   CD_k^{o→x} = (1/k) Σ_{q∈o} Σ_{p∈kNN_x(q)} ‖q − p‖²

(``chamfer_k(samples, partial, k, one_sided=True)``): every observed point must be explained
by the sample; the parts of the sample the sensor did not see cost nothing, whichever they
are. The symmetric form would need to know which side was visible, so it is refused
without a plane.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from mace import _validate
from mace._samples import points_of
from mace.data.boxes import Plane, random_cut
from mace.scoring import chamfer_k


def _native(a: np.ndarray, name: str) -> np.ndarray:
    """A numpy cloud as torch takes it: float32/float64 in native byte order (big-endian
    float64 stays float64), writable; complex, bool and object arrays are refused."""
    from mace._arrays import float_array

    arr, _ = float_array(a, name)
    return np.require(arr, requirements=["C", "W"])


def _as_points(x: Any) -> Tensor:
    """The (n, N, 3) points of a raw tensor / array or of an object with ``.points``."""
    pts = points_of(x)
    if isinstance(pts, np.ndarray):
        pts = torch.from_numpy(_native(pts, "x"))
    if not isinstance(pts, Tensor):
        raise _validate.fail("x", "a tensor (n, N, 3) or an object with .points", type(x).__name__)
    if pts.layout != torch.strided or pts.is_neg() or pts.is_meta or pts.is_nested:
        from mace._arrays import _plain_tensor

        pts = _plain_tensor(pts, "x", cpu=False)
    if pts.ndim == 2 and pts.shape[-1] == 3:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise _validate.fail("x", "shape (n, N, 3)", tuple(pts.shape))
    return pts


class CompletionTask:
    """Score samples by how well their cut by ``plane`` matches the observed ``partial`` cloud.

    Args:
        partial: (M, 3) observed partial cloud (numpy or torch), finite, M >= k.
        plane: the :class:`mace.data.Plane` of the cut (kept side: ``plane.keep``), or None
            for an observation without one (a real scan): then the whole sample is compared,
            with the one-sided Chamfer from the observation to the sample,
            S = exp(−τ · CD_k(observed → sample)) (see the module doc).
        k: neighbours of the k-wise Chamfer distance (seed: 5).
        tau: temperature τ > 0 of the score (seed: 0.1).
        one_sided: keep only the observed → sample Chamfer term (see the module doc).
            Default (None): False with a plane, True without; without a plane only True is
            accepted.

    ``score(x)`` takes a tensor (n, N, 3) or any object with ``.points`` (e.g. a
    :class:`mace.models.LatentSamples` draw) and returns (n,) float32 scores in [0, 1]; a
    sample with fewer than k points on the kept side scores 0.
    """

    def __init__(
        self,
        partial: Any,
        plane: Plane | None = None,
        k: int = 5,
        tau: float = 0.1,
        *,
        one_sided: bool | None = None,
    ) -> None:
        k = _validate.positive_int("k", k)
        tau = _validate.positive_real("tau", tau)
        if plane is not None and not isinstance(plane, Plane):
            raise _validate.fail("plane", "a mace.data.Plane or None", type(plane).__name__)
        if one_sided is None:
            one_sided = plane is None
        elif not isinstance(one_sided, (bool, np.bool_)):
            raise _validate.fail("one_sided", "True, False or None", one_sided)
        if plane is None and not one_sided:
            raise _validate.fail(
                "one_sided",
                "True or None without a plane (the whole sample cannot be compared "
                "symmetrically with a partial view)",
                one_sided,
            )
        if isinstance(partial, np.ndarray):
            partial = torch.from_numpy(_native(partial, "partial"))
        elif isinstance(partial, Tensor):
            from mace._arrays import _plain_tensor

            partial = _plain_tensor(partial, "partial", cpu=False)
        if not isinstance(partial, Tensor):
            raise _validate.fail(
                "partial", "a numpy array or torch tensor (M, 3)", type(partial).__name__
            )
        if partial.ndim != 2 or partial.shape[1] != 3:
            raise _validate.fail("partial", "shape (M, 3)", tuple(partial.shape))
        if partial.shape[0] == 0:
            raise _validate.fail("partial", "an observed cloud with points", "an empty one")
        if partial.shape[0] < k:
            raise _validate.fail("partial", f"at least k={k} points", partial.shape[0])
        if not partial.is_floating_point():
            raise _validate.fail("partial", "a float array", str(partial.dtype))
        if not bool(torch.isfinite(partial).all()):
            raise _validate.fail("partial", "finite coordinates", "NaN or inf")
        self.partial = partial.detach().to("cpu", torch.float32).contiguous()
        self.plane = plane
        self.k = k
        self.tau = tau
        self.one_sided = bool(one_sided)

    @classmethod
    def from_cloud(
        cls, cloud: Any, seed: int | np.random.Generator | None = 0, **kwargs: Any
    ) -> CompletionTask:
        """Observe a full cloud (N, 3) through :func:`mace.data.random_cut`."""
        partial, plane = random_cut(cloud, seed=seed)
        return cls(partial, plane, **kwargs)

    def simulate(self, x: Any) -> tuple[Tensor, Tensor]:
        """The simulator: (points (n, N, 3), mask (n, N) of the points on the kept side;
        all True without a plane)."""
        pts = _as_points(x).detach().to("cpu", torch.float32)
        if self.plane is None:
            return pts, torch.ones(pts.shape[:2], dtype=torch.bool)
        return pts, self.plane.keep(pts)

    def chamfer(self, x: Any) -> Tensor:
        """CD_k(cut sample, partial) per sample, (n,); +inf with fewer than k kept points.

        Without a plane: the one-sided CD_k(partial → whole sample)."""
        if self.plane is None:
            pts = _as_points(x).detach().to("cpu", torch.float32)
            if pts.shape[0] == 0:
                return torch.zeros(0)
            return chamfer_k(pts.contiguous(), self.partial, k=self.k, one_sided=True)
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

    def diversity(self, x: Any) -> float:
        """The mean pairwise Chamfer distance (k = 1) between the sampled clouds ``x``: the
        optional per-task diversity figure of :class:`mace.Task`."""
        from mace.metrics import diversity

        return diversity(points_of(x))

    def __repr__(self) -> str:
        side = "one-sided" if self.one_sided else "symmetric"
        cut = "" if self.plane is not None else ", no plane"
        return (
            f"CompletionTask(partial={tuple(self.partial.shape)}, k={self.k}, tau={self.tau}, "
            f"{side}{cut})"
        )


__all__ = ["CompletionTask"]

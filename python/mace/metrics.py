"""Figures of merit shared by the domains: Chamfer to a ground truth, diversity of a draw,
Chamfer between every pair of two draws, and the energy distance between two samples (how
far a posterior's samples are from a reference's)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from mace import _validate as v
from mace._arrays import float_array
from mace._samples import cpu_points, points_of
from mace.errors import InputError
from mace.scoring import chamfer_k, knn

__all__ = [
    "CLUSTER_RADIUS",
    "chamfer_to_truth",
    "cluster_leaders",
    "completion_metrics",
    "diversity",
    "energy_distance",
    "pairwise_chamfer",
]

#: At most this many bytes of gathered cloud pairs go into one batched Chamfer call (and of
#: distance rows into one Euclidean block), so that memory stays well under 200 MB.
MAX_CHUNK_BYTES = 128 * 2**20


def diversity(clouds: Any) -> float:
    """Mean pairwise Chamfer distance (k = 1) between the clouds ``(n, N, 3)``: one batched
    call over the n·(n−1)/2 pairs i < j (the symmetric Chamfer is the same both ways); 0 for
    fewer than two clouds."""
    c = cpu_points(clouds)
    n = c.shape[0]
    if n < 2:
        return 0.0
    i, j = torch.triu_indices(n, n, offset=1)
    return float(torch.as_tensor(chamfer_k(c[i], c[j], k=1)).mean())


def chamfer_to_truth(clouds: Any, truth: Any) -> torch.Tensor:
    """Symmetric Chamfer distance (k = 1, squared distances summed over the points) of each
    cloud ``(n, N, 3)`` to the ground-truth cloud ``(M, 3)``: ``(n,)``."""
    return torch.as_tensor(chamfer_k(cpu_points(clouds), cpu_points(truth), k=1))


#: The joint-space radius (rad, Euclidean over the joints) of :func:`cluster_leaders`' default.
CLUSTER_RADIUS = 0.5


def cluster_leaders(q: Any, radius: float = CLUSTER_RADIUS) -> list[int]:
    """Greedy leader clustering of the configurations ``q`` ``(n, dof)``, in their order: the
    first one not yet covered leads a cluster that covers every configuration within
    ``radius`` of it; repeat. Returns the leaders' indices (one vectorised pass per
    cluster)."""
    x = torch.as_tensor(np.asarray(q, dtype=np.float64)).reshape(len(q), -1)
    left = torch.ones(len(x), dtype=torch.bool)
    leaders = []
    while bool(left.any()):
        i = int(torch.nonzero(left)[0])
        leaders.append(i)
        left &= (x - x[i]).norm(dim=1) > radius
    return leaders


def completion_metrics(
    clouds: Any, truth: Any, thresholds: tuple[float, ...] = (0.01,)
) -> dict[str, torch.Tensor]:
    """The completion benchmarks' figures of each cloud ``(n, N, 3)`` against the truth
    ``(M, 3)``, in the PoinTr / ShapeNet-55 conventions, both clouds first scaled so that the
    truth fits the unit sphere about its centroid (divided by its radius, the farthest truth
    point from its mean):

    - ``"CD-L1"``: ½ (mean over the cloud's points of the distance to the nearest truth point
      + the same from the truth to the cloud) — Euclidean distances;
    - ``"CD-L2"``: the sum of the two means of *squared* distances;
    - ``"F@t"`` for each threshold t (``"F@1%"`` for 0.01): the F-score 2PR / (P + R) at
      distance t (Tatarchenko et al., CVPR 2019), P the fraction of the cloud's points
      within t of the truth, R the fraction of truth points within t of the cloud (0 when
      both are 0).

    Both are reported ×1000 in the literature (PCN's CD-L1, ShapeNet-55's CD-L2); these are
    the raw values. The nearest neighbours come from the Rust kernel in one batched call each
    way (:func:`mace.scoring.knn`). Returns float64 ``(n,)`` tensors."""
    x = cpu_points(clouds)
    if x.ndim == 2:
        x = x[None]
    t = cpu_points(truth)
    if x.ndim != 3 or x.shape[-1] != 3 or x.shape[1] == 0:
        raise v.fail("clouds", "(n, N, 3) with N ≥ 1", tuple(x.shape))
    if t.ndim != 2 or t.shape[-1] != 3 or t.shape[0] == 0:
        raise v.fail("truth", "(M, 3) with M ≥ 1", tuple(t.shape))
    for name, a in (("clouds", x), ("truth", t)):
        if not torch.isfinite(a).all():
            raise v.fail(name, "finite coordinates", "NaN or inf")
    for th in thresholds:
        v.positive_real("thresholds", th)
    centre = t.double().mean(dim=0)
    radius = float((t.double() - centre).norm(dim=1).max())
    if not radius > 0:
        raise v.fail("truth", "points spread in space", "all at one place")
    xs = ((x.double() - centre) / radius).float().contiguous()
    ts = ((t.double() - centre) / radius).float().contiguous()
    n = len(xs)
    to_truth = knn(xs, ts, 1)[..., 0]  # (n, N) indices into the truth
    back = knn(ts.expand(n, -1, -1).contiguous(), xs, 1)[..., 0]  # (n, M) into each cloud
    d1 = (xs.double() - ts.double()[to_truth]).norm(dim=-1)  # (n, N)
    d2 = ts.double()[None] - torch.gather(xs.double(), 1, back[..., None].expand(-1, -1, 3))
    d2 = d2.norm(dim=-1)  # (n, M)
    out = {
        "CD-L1": 0.5 * (d1.mean(dim=1) + d2.mean(dim=1)),
        "CD-L2": (d1**2).mean(dim=1) + (d2**2).mean(dim=1),
    }
    for th in thresholds:
        p, r = (d1 < th).double().mean(dim=1), (d2 < th).double().mean(dim=1)
        f = torch.where(p + r > 0, 2 * p * r / (p + r).clamp_min(1e-300), torch.zeros_like(p))
        out[f"F@{th * 100:g}%"] = f
    return out


# ---------------------------------------------------------------------- pairwise, energy


def _as_tensor(x: Any, name: str) -> torch.Tensor:
    """``x`` (or its ``.points``) as a CPU tensor, float32 or float64 (others → float32)."""
    arr, _ = float_array(points_of(x), name)
    return torch.from_numpy(arr)


def _cloud_batch(x: Any, name: str) -> torch.Tensor:
    c = _as_tensor(x, name)
    if c.ndim != 3 or c.shape[-1] != 3:
        raise v.fail_shape(name, "clouds of shape (n, N, 3)", c.shape)
    return c


def _same_dtype(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if a.dtype == b.dtype:
        return a, b
    return a.double(), b.double()


def _chamfer_pairs(
    a: torch.Tensor, b: torch.Tensor, ia: torch.Tensor, ib: torch.Tensor, max_bytes: int
) -> torch.Tensor:
    """Chamfer (k = 1) of the pairs ``(a[ia[i]], b[ib[i]])``: batched calls over chunks of
    pairs that take at most ``max_bytes`` of gathered points each."""
    out = torch.empty(len(ia), dtype=a.dtype)
    per_pair = (a.shape[1] + b.shape[1]) * 3 * a.element_size()
    step = max(1, int(max_bytes) // per_pair)
    for s in range(0, len(ia), step):
        sa, sb = ia[s : s + step], ib[s : s + step]
        d = chamfer_k(a.index_select(0, sa), b.index_select(0, sb), k=1)
        out[s : s + len(sa)] = torch.as_tensor(d)
    return out


def pairwise_chamfer(a: Any, b: Any, *, max_bytes: int = MAX_CHUNK_BYTES) -> torch.Tensor:
    """Symmetric Chamfer distance (k = 1, squared distances summed over the points, both
    ways — what :func:`chamfer_to_truth` computes) between every cloud of ``a`` ``(n, N, 3)``
    and every cloud of ``b`` ``(m, M, 3)``: ``(n, m)``.

    ``a`` and ``b`` are numpy arrays, torch tensors or draws with ``.points``
    (:class:`~mace.models.LatentSamples`). The n·m pairs go through
    :func:`mace.scoring.chamfer_k` in batched calls of at most ``max_bytes`` of gathered
    points each. The result is float64 if either input is, float32 otherwise.
    """
    a, b = _same_dtype(_cloud_batch(a, "a"), _cloud_batch(b, "b"))
    max_bytes = v.positive_int("max_bytes", max_bytes)
    n, m = a.shape[0], b.shape[0]
    ia = torch.arange(n).repeat_interleave(m)
    ib = torch.arange(m).repeat(n)
    return _chamfer_pairs(a, b, ia, ib, max_bytes).reshape(n, m)


def _count(x: torch.Tensor, name: str) -> int:
    n = int(x.shape[0]) if x.ndim else 0
    if n < 2:
        raise v.fail(name, "at least 2 samples", n)
    return n


def _finite(x: torch.Tensor, name: str) -> None:
    if not bool(torch.isfinite(x).all()):
        raise InputError(f"{name}: expected finite values, got NaN or inf")


def _rows(x: Any, name: str) -> torch.Tensor:
    t = _as_tensor(x, name).double()
    if t.ndim == 0:
        raise v.fail_shape(name, "samples of shape (n, D)", t.shape)
    t = t.reshape(t.shape[0], -1) if t.ndim != 2 else t
    _count(t, name)
    _finite(t, name)
    return t


def _euclidean_sums(x: torch.Tensor, y: torch.Tensor, same: bool, max_bytes: int) -> float:
    """Σ_ij ‖x_i − y_j‖ in row blocks of at most ``max_bytes``; with ``same`` (y is x) the
    diagonal is left out."""
    step = max(1, int(max_bytes) // max(8 * y.shape[0], 1))
    total = 0.0
    for s in range(0, x.shape[0], step):
        d = torch.cdist(x[s : s + step], y)
        if same:
            r = torch.arange(d.shape[0])
            d[r, r + s] = 0.0
        total += float(d.sum())
    return total


def energy_distance(
    x: Any,
    y: Any,
    distance: str | Callable[[Any, Any], Any] = "euclidean",
    *,
    max_bytes: int = MAX_CHUNK_BYTES,
) -> float:
    """Energy distance ``2·E d(X, Y) − E d(X, X') − E d(Y, Y')`` between the samples ``x``
    ``(n, ...)`` and ``y`` ``(m, ...)``.

    The cross term is the mean over all n·m pairs; the within-sample terms are U-statistics
    (the means over pairs i ≠ j), so the estimate is unbiased: its expectation is exactly 0
    when x and y come from the same distribution (a single estimate can be slightly < 0).

    Args:
        x, y: at least two samples each — numpy arrays, torch tensors or draws with
            ``.points`` (:class:`~mace.models.LatentSamples`).
        distance: the base distance d.
            ``"euclidean"``: between rows (samples of more than one dimension are
            flattened to ``(n, D)``; x and y need the same D); computed in float64.
            ``"chamfer"``: between clouds ``(n, N, 3)``, the symmetric Chamfer of
            :func:`pairwise_chamfer` (the project's convention, although Chamfer is a squared
            distance). The within-sample terms take the n·(n−1)/2 pairs i < j once.
            A callable ``d(a, b) -> (len(a), len(b))`` matrix, given the inputs as CPU
            tensors (their ``.points`` for draws).
        max_bytes: memory bound of one batched block (see :func:`pairwise_chamfer`).

    Returns:
        The energy distance as a float.

    Raises:
        InputError: fewer than 2 samples, NaN/inf, mismatched shapes, an unknown distance.
    """
    max_bytes = v.positive_int("max_bytes", max_bytes)
    if callable(distance):
        return _energy_callable(x, y, distance)
    v.choice("distance", distance, ("euclidean", "chamfer"))
    if distance == "euclidean":
        a, b = _rows(x, "x"), _rows(y, "y")
        if a.shape[1] != b.shape[1]:
            raise v.fail_shape("y", f"rows of {a.shape[1]} values, as x has", b.shape)
        n, m = a.shape[0], b.shape[0]
        cross = _euclidean_sums(a, b, False, max_bytes) / (n * m)
        within_a = _euclidean_sums(a, a, True, max_bytes) / (n * (n - 1))
        within_b = _euclidean_sums(b, b, True, max_bytes) / (m * (m - 1))
        return 2.0 * cross - within_a - within_b
    a, b = _same_dtype(_cloud_batch(x, "x"), _cloud_batch(y, "y"))
    n, m = _count(a, "x"), _count(b, "y")
    _finite(a, "x")
    _finite(b, "y")
    cross = float(pairwise_chamfer(a, b, max_bytes=max_bytes).double().mean())
    return 2.0 * cross - _within_chamfer(a, max_bytes) - _within_chamfer(b, max_bytes)


def _within_chamfer(c: torch.Tensor, max_bytes: int) -> float:
    """Mean Chamfer over the pairs i < j of ``c`` (= the mean over i ≠ j: it is symmetric)."""
    i, j = torch.triu_indices(c.shape[0], c.shape[0], 1)
    return float(_chamfer_pairs(c, c, i, j, max_bytes).double().mean())


def _energy_callable(x: Any, y: Any, distance: Callable[[Any, Any], Any]) -> float:
    a, b = _as_tensor(x, "x"), _as_tensor(y, "y")
    n, m = _count(a, "x"), _count(b, "y")

    def mat(p: torch.Tensor, q: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
        d = distance(p, q)
        d = d.detach().cpu() if isinstance(d, torch.Tensor) else np.asarray(d, dtype=np.float64)
        d = torch.as_tensor(d).double()
        if tuple(d.shape) != shape:
            raise v.fail_shape("distance", f"a callable returning a {shape} matrix", d.shape)
        _finite(d, "distance")
        return d

    off_a = ~torch.eye(n, dtype=torch.bool)
    off_b = ~torch.eye(m, dtype=torch.bool)
    cross = float(mat(a, b, (n, m)).mean())
    within_a = float(mat(a, a, (n, n))[off_a].mean())
    within_b = float(mat(b, b, (m, m))[off_b].mean())
    return 2.0 * cross - within_a - within_b

"""mace.scoring.chamfer_k and knn against references the project does not control.

The reference is a float64 torch brute force written straight from the formula (all pair
distances, ``topk``), cross-checked against scipy's cKDTree.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

import mace
from mace.scoring import chamfer_k, knn


def reference_cd(samples, target, k, one_sided=False, mask=None):
    """CD_k straight from the SPEC formula, float64, one cloud at a time."""
    s = torch.as_tensor(np.ascontiguousarray(samples), dtype=torch.float64)
    t = torch.as_tensor(np.ascontiguousarray(target), dtype=torch.float64)
    if s.ndim == 2:
        s = s[None]
    out = []
    for b in range(s.shape[0]):
        p = s[b] if mask is None else s[b][torch.as_tensor(np.asarray(mask)[b])]
        if p.shape[0] < k:
            out.append(float("inf"))
            continue
        tb = t if t.ndim == 2 else t[b]
        d = torch.cdist(p, tb, compute_mode="donot_use_mm_for_euclid_dist").square()
        total = d.topk(k, dim=0, largest=False).values.sum()
        if not one_sided:
            total = total + d.topk(k, dim=1, largest=False).values.sum()
        out.append(float(total) / k)
    return np.array(out)


def clouds(rng, b, n, scale=1.0, offset=0.0, dtype=np.float32):
    return (rng.standard_normal((b, n, 3)) * scale + offset).astype(dtype)


@pytest.mark.parametrize(
    ("b", "n", "m", "scale", "offset"),
    [
        (4, 2048, 1024, 1.0, 0.0),
        (3, 100, 37, 1e-3, 0.0),
        (2, 17, 300, 50.0, 10.0),
        (5, 1, 5, 1.0, 0.0),
    ],
)
@pytest.mark.parametrize("k", [1, 5])
@pytest.mark.parametrize("one_sided", [False, True])
def test_chamfer_matches_torch_brute_force(b, n, m, scale, offset, k, one_sided):
    rng = np.random.default_rng(b * 1000 + n + k)
    s = clouds(rng, b, n, scale, offset)
    t = clouds(rng, 1, m, scale, offset)[0]
    if k > n or (k > m and not one_sided):
        with pytest.raises(mace.InputError, match="k"):
            chamfer_k(s, t, k=k, one_sided=one_sided)
        return
    got = chamfer_k(s, t, k=k, one_sided=one_sided)
    assert got.shape == (b,) and got.dtype == np.float32
    np.testing.assert_allclose(got, reference_cd(s, t, k, one_sided), rtol=2e-5)


def test_chamfer_k_equal_to_cloud_sizes():
    rng = np.random.default_rng(1)
    s = clouds(rng, 3, 40, dtype=np.float64)
    t = clouds(rng, 1, 40, dtype=np.float64)[0]
    np.testing.assert_allclose(chamfer_k(s, t, k=40), reference_cd(s, t, 40), rtol=1e-10)
    t2 = clouds(rng, 1, 25, dtype=np.float64)[0]
    np.testing.assert_allclose(
        chamfer_k(s, t2, k=40, one_sided=True), reference_cd(s, t2, 40, True), rtol=1e-10
    )


def test_chamfer_agrees_with_scipy_kdtree():
    rng = np.random.default_rng(2)
    s = clouds(rng, 3, 500, dtype=np.float64)
    t = clouds(rng, 1, 300, dtype=np.float64)[0]
    want = []
    for c in s:
        d1, _ = cKDTree(t).query(c, k=5)
        d2, _ = cKDTree(c).query(t, k=5)
        want.append((np.square(d1).sum() + np.square(d2).sum()) / 5)
    np.testing.assert_allclose(chamfer_k(s, t, k=5), want, rtol=1e-10)


def test_float64_single_cloud_and_batched_target():
    rng = np.random.default_rng(3)
    s = clouds(rng, 1, 300, dtype=np.float64)[0]
    t = clouds(rng, 1, 200, dtype=np.float64)[0]
    got = chamfer_k(s, t, k=5)
    assert got.shape == (1,) and got.dtype == np.float64
    np.testing.assert_allclose(got, reference_cd(s, t, 5), rtol=1e-12)
    sb = clouds(rng, 3, 100, dtype=np.float64)
    tb = clouds(rng, 3, 80, dtype=np.float64)
    np.testing.assert_allclose(chamfer_k(sb, tb, k=3), reference_cd(sb, tb, 3), rtol=1e-12)


def test_sample_mask_selects_points_and_too_few_give_inf():
    rng = np.random.default_rng(4)
    s = clouds(rng, 4, 600)
    t = clouds(rng, 1, 200)[0]
    mask = rng.random((4, 600)) < 0.3
    mask[2] = False
    mask[2, :3] = True  # 3 points < k = 5
    mask[3] = False  # empty
    got = chamfer_k(s, t, k=5, sample_mask=mask)
    want = reference_cd(s, t, 5, mask=mask)
    np.testing.assert_allclose(got[:2], want[:2], rtol=2e-5)
    assert np.isinf(got[2]) and np.isinf(got[3])
    # One-sided with a mask: unobserved parts cost nothing, masked-out points are not neighbours.
    got1 = chamfer_k(s, t, k=5, one_sided=True, sample_mask=mask)
    np.testing.assert_allclose(got1[:2], reference_cd(s, t, 5, True, mask)[:2], rtol=2e-5)


def test_single_cloud_with_1d_mask():
    rng = np.random.default_rng(5)
    s = clouds(rng, 1, 50)[0]
    t = clouds(rng, 1, 20)[0]
    mask = np.arange(50) % 2 == 0
    np.testing.assert_allclose(
        chamfer_k(s, t, k=2, sample_mask=mask), reference_cd(s, t, 2, mask=mask[None]), rtol=2e-5
    )


def test_torch_in_torch_out_and_non_contiguous():
    rng = np.random.default_rng(6)
    base = clouds(rng, 6, 256)
    t = clouds(rng, 1, 128)[0]
    st = torch.from_numpy(base).requires_grad_(True)
    got = chamfer_k(st, torch.from_numpy(t), k=5)
    assert isinstance(got, torch.Tensor) and got.dtype == torch.float32 and got.shape == (6,)
    np.testing.assert_allclose(got.numpy(), reference_cd(base, t, 5), rtol=2e-5)
    strided = base[::2, ::-1, :]  # non-contiguous numpy view
    assert not strided.flags.c_contiguous
    np.testing.assert_allclose(chamfer_k(strided, t), reference_cd(strided, t, 5), rtol=2e-5)
    tt = torch.from_numpy(base)[1::2]  # non-contiguous torch view
    assert not tt.is_contiguous()
    np.testing.assert_allclose(chamfer_k(tt, t).numpy(), reference_cd(base[1::2], t, 5), rtol=2e-5)
    # Mixed dtypes: the target follows the samples.
    np.testing.assert_allclose(
        chamfer_k(base, t.astype(np.float64)), reference_cd(base, t, 5), rtol=2e-5
    )
    # Integer input is converted once to float32.
    ints = np.arange(60).reshape(20, 3)
    assert chamfer_k(ints, ints, k=1)[0] == 0.0


def test_knn_matches_brute_force():
    rng = np.random.default_rng(7)
    q = clouds(rng, 3, 700, dtype=np.float64)
    r = clouds(rng, 3, 900, dtype=np.float64)
    for k in (1, 5, 12):
        idx = knn(q, r, k)
        assert idx.shape == (3, 700, k) and idx.dtype == np.int64
        d = torch.cdist(torch.from_numpy(q), torch.from_numpy(r))
        want = d.topk(k, dim=2, largest=False).indices.numpy()
        np.testing.assert_array_equal(idx, want)
    shared = r[0]
    idx = knn(q, shared, 3)
    want = torch.cdist(torch.from_numpy(q), torch.from_numpy(shared)[None]).topk(
        3, dim=2, largest=False
    )
    np.testing.assert_array_equal(idx, want.indices.numpy())
    single = knn(q[0], shared, 2)
    assert single.shape == (700, 2)
    np.testing.assert_array_equal(single, want.indices[0, :, :2].numpy())


def test_knn_torch_gather_gives_differentiable_chamfer():
    rng = np.random.default_rng(8)
    a = torch.from_numpy(clouds(rng, 2, 300)).requires_grad_(True)
    b = torch.from_numpy(clouds(rng, 2, 200))
    idx = knn(a, b, 1)
    assert isinstance(idx, torch.Tensor) and idx.dtype == torch.int64
    nearest = torch.gather(b, 1, idx[..., 0, None].expand(-1, -1, 3))
    loss = (a - nearest).square().sum()
    loss.backward()
    assert a.grad is not None and torch.isfinite(a.grad).all()
    want = torch.cdist(a.detach(), b).square().min(dim=2).values.sum()
    assert torch.allclose(loss.detach(), want, rtol=1e-5)


BAD = [
    (lambda s, t: chamfer_k(s[0, :, 0], t), "samples", r"expected shape \(B, N, 3\) or \(N, 3\)"),
    (lambda s, t: chamfer_k(s[None], t), "samples", r"expected shape \(B, N, 3\) or \(N, 3\)"),
    (lambda s, t: chamfer_k(s[..., :2], t), "samples", "expected last dimension 3"),
    (lambda s, t: chamfer_k(s, t[:, :2]), "target", "expected last dimension 3"),
    (lambda s, t: chamfer_k(s[:, :0], t), "samples", "empty"),
    (lambda s, t: chamfer_k(s, t[:0]), "target", "empty"),
    (lambda s, t: chamfer_k(s, t, k=0), "k", "expected an integer ≥ 1"),
    (lambda s, t: chamfer_k(s, t, k=-3), "k", "expected an integer ≥ 1"),
    (lambda s, t: chamfer_k(s, t, k=11), "k", "larger"),
    (lambda s, t: chamfer_k(s, t, k=21, one_sided=True), "k", "larger"),
    (lambda s, t: chamfer_k(s, t, k=2.5), "k", "expected an integer ≥ 1"),
    (lambda s, t: chamfer_k(s, t, sample_mask=np.ones((2, 19), bool)), "sample_mask", "shape"),
    (
        lambda s, t: chamfer_k(s, t, sample_mask=np.ones((2, 20))),
        "sample_mask",
        "expected a bool array, got dtype float64",
    ),
    (lambda s, t: chamfer_k(s.astype(bool), t), "samples", "expected a real-valued .* got dtype"),
    (
        lambda s, t: chamfer_k(s.astype(np.complex64), t),
        "samples",
        "expected a real-valued .* got dtype",
    ),
    (
        lambda s, t: chamfer_k(np.array([["a", "b", "c"]]), t),
        "samples",
        "expected a real-valued .* got dtype",
    ),
    (lambda s, t: chamfer_k(s, np.stack([t, t, t])), "target", "one cloud per sample"),
    (lambda s, t: knn(s, t, 0), "k", "expected an integer ≥ 1"),
    (lambda s, t: knn(s, t, 11), "k", "larger"),
    (lambda s, t: knn(s, t[:, :1], 1), "reference", "expected last dimension 3"),
    (lambda s, t: knn(s[..., :0], t, 1), "query", "expected last dimension 3"),
]


@pytest.mark.parametrize(("call", "arg", "what"), BAD)
def test_bad_input_raises_input_error_naming_the_argument(call, arg, what):
    rng = np.random.default_rng(9)
    s = clouds(rng, 2, 20)
    t = clouds(rng, 1, 10)[0]
    with pytest.raises(mace.InputError, match=rf"^{arg}: .*({what})"):
        call(s, t)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_refused(bad):
    rng = np.random.default_rng(10)
    s = clouds(rng, 3, 50)
    t = clouds(rng, 1, 10)[0]
    s[1, 7, 2] = bad
    with pytest.raises(mace.InputError, match=r"^samples: .*finite.*cloud 1, point 7"):
        chamfer_k(s, t)
    t2 = t.copy()
    t2[4, 0] = bad
    with pytest.raises(mace.InputError, match=r"^target: .*finite.*point 4"):
        chamfer_k(clouds(rng, 3, 50), t2)
    with pytest.raises(mace.InputError, match=r"^query: .*finite"):
        knn(s, t, 1)


def test_input_error_is_a_value_error():
    assert issubclass(mace.InputError, ValueError)
    with pytest.raises(ValueError):
        chamfer_k(np.zeros((0, 3)), np.zeros((5, 3)))


def test_empty_batch_gives_empty_result():
    out = chamfer_k(np.zeros((0, 10, 3), np.float32), np.zeros((5, 3), np.float32))
    assert out.shape == (0,)


def test_scoring_releases_the_gil(ticks_during):
    """A Python thread keeps running while a long chamfer_k call is in flight."""
    rng = np.random.default_rng(11)
    s = clouds(rng, 64, 2048)
    t = clouds(rng, 1, 2048)[0]
    during, secs = ticks_during(lambda: chamfer_k(s, t, k=5))
    # With the GIL held the ticker could not run at all during the call.
    assert during >= 2 or secs < 0.005


def test_version_and_simd_level():
    assert isinstance(mace.__version__, str) and mace.__version__.count(".") >= 2
    assert mace.scoring.simd_level() in {"avx512", "avx2", "baseline"}

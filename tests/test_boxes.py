"""The procedural box generator and the random planar cut (completion domain data)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from mace.data import BoxParams, Plane, box_surface, boxes, random_cut
from mace.data.boxes import EDGE_MAX, EDGE_MIN
from mace.errors import InputError


@pytest.fixture(scope="module")
def batch() -> tuple[np.ndarray, BoxParams]:
    return boxes(64, 2048, seed=1, return_params=True)


def test_shape_dtype_and_seed() -> None:
    x = boxes(3, 500, seed=7)
    assert x.shape == (3, 500, 3) and x.dtype == np.float32
    np.testing.assert_array_equal(x, boxes(3, 500, seed=7))
    assert not np.array_equal(x, boxes(3, 500, seed=8))
    assert boxes(0).shape == (0, 2048, 3)


def test_edge_ranges(batch: tuple[np.ndarray, BoxParams]) -> None:
    _, params = batch
    assert params.size.shape == (64, 3)
    assert np.all(params.size >= EDGE_MIN) and np.all(params.size <= EDGE_MAX)
    assert np.all(np.abs(params.angle) <= np.pi)
    # the range is actually explored
    assert params.size.min() < EDGE_MIN + 0.1 and params.size.max() > EDGE_MAX - 0.1


def test_points_lie_on_the_faces(batch: tuple[np.ndarray, BoxParams]) -> None:
    x, params = batch
    local = params.to_local(x.astype(np.float64))
    half = params.size[:, None, :] / 2
    tol = 1e-5
    assert np.all(np.abs(local) <= half + tol), "a point lies outside its box"
    on_face = np.isclose(np.abs(local), half, atol=tol).any(axis=-1)
    assert on_face.all(), "a point lies inside its box, not on a face"
    # the extreme points reach every face: the box is centred in its own frame
    np.testing.assert_allclose(local.max(axis=1), half[:, 0], atol=tol)
    np.testing.assert_allclose(local.min(axis=1), -half[:, 0], atol=tol)


def test_rests_on_the_xy_plane_centred_on_z(batch: tuple[np.ndarray, BoxParams]) -> None:
    x, params = batch
    np.testing.assert_allclose(x[..., 2].min(axis=1), 0.0, atol=1e-6)
    np.testing.assert_allclose(x[..., 2].max(axis=1), params.size[:, 2], atol=1e-5)
    # footprint centred on the z axis: the world-frame mean of the four side faces' points
    # is not exact, but the cloud's xy centroid is close to 0 (area-uniform sampling)
    assert np.abs(x[..., :2].mean(axis=1)).max() < 0.05


def test_symmetric_about_the_z_axis(batch: tuple[np.ndarray, BoxParams]) -> None:
    x, _ = batch
    for cloud in x[:8]:
        mirrored = cloud * np.array([-1.0, -1.0, 1.0], dtype=np.float32)
        d_mirror, _ = cKDTree(cloud).query(mirrored)
        # the half-turn about z maps the box onto itself: as close as an independent
        # re-sampling of the very same surface
        d_self, _ = cKDTree(cloud[::2]).query(cloud[1::2])
        assert d_mirror.mean() < 1.5 * d_self.mean()


def test_area_uniform(batch: tuple[np.ndarray, BoxParams]) -> None:
    x, params = batch
    local = params.to_local(x.astype(np.float64))
    half = params.size[:, None, :] / 2
    # face index of every point: axis of the coordinate at ±half, side from its sign
    axis = np.argmax(np.abs(np.abs(local) / half), axis=-1)
    coord = np.take_along_axis(local, axis[..., None], -1)[..., 0]
    face = 2 * axis + (coord < 0)
    counts = np.stack([(face == f).sum(axis=1) for f in range(6)], axis=1)  # (n, 6)
    a, b, c = params.size.T
    area = np.stack([b * c, b * c, a * c, a * c, a * b, a * b], axis=1)
    expected = area / area.sum(axis=1, keepdims=True) * x.shape[1]
    # pooled over 64 boxes: relative error of the per-face fractions within a few percent
    assert np.abs(counts.sum(0) - expected.sum(0)).max() / expected.sum(0).min() < 0.05
    chi2 = ((counts - expected) ** 2 / expected).sum(axis=1)  # 5 dof per box
    assert np.median(chi2) < 15.0
    # uniform within a face: the two in-face coordinates (scaled to [-1, 1]) have var 1/3
    scaled = local / half
    in_face = np.ones_like(scaled, dtype=bool)
    np.put_along_axis(in_face, axis[..., None], False, axis=-1)
    vals = scaled[in_face]
    assert abs(vals.mean()) < 0.01 and abs(vals.var() - 1 / 3) < 0.01


def test_box_surface_resamples_the_same_boxes(batch: tuple[np.ndarray, BoxParams]) -> None:
    x, params = batch
    y = box_surface(params[:4], 2048, seed=123)
    assert y.shape == (4, 2048, 3)
    assert not np.array_equal(x[:4], y)
    local = params[:4].to_local(y.astype(np.float64))
    assert np.all(np.abs(local) <= params.size[:4, None, :] / 2 + 1e-5)


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3"])
def test_bad_counts(bad: object) -> None:
    with pytest.raises(InputError, match="^n: expected an integer ≥ 0, got "):
        boxes(bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="^points: expected an integer ≥ 1, got 0"):
        boxes(2, points=0)


# ---------------------------------------------------------------- random cut


def test_random_cut_fraction_and_plane() -> None:
    clouds = boxes(40, 2048, seed=3)
    fractions = []
    for i, cloud in enumerate(clouds):
        partial, plane = random_cut(cloud, seed=i)
        mask = plane.keep(cloud)
        np.testing.assert_array_equal(partial, cloud[mask])
        frac = len(partial) / len(cloud)
        assert 0.2 <= frac <= 0.8
        fractions.append(frac)
        assert np.isclose(np.linalg.norm(plane.normal), 1.0)
        dist = plane.signed_distance(cloud)
        assert np.all(dist[mask] > 0) and np.all(dist[~mask] <= 0)
    assert max(fractions) - min(fractions) > 0.3, "kept fractions should vary over [0.2, 0.8]"


def test_random_cut_seed_torch_and_frozen() -> None:
    cloud = boxes(1, 1000, seed=5)[0]
    p1, pl1 = random_cut(cloud, seed=9)
    p2, pl2 = random_cut(cloud, seed=9)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(pl1.normal, pl2.normal)
    pt, plt_ = random_cut(torch.from_numpy(cloud), seed=9)
    assert isinstance(pt, torch.Tensor) and pt.dtype == torch.float32
    np.testing.assert_array_equal(pt.numpy(), p1)
    mask_t = plt_.keep(torch.from_numpy(cloud)[None].expand(3, -1, -1))
    assert mask_t.shape == (3, 1000) and mask_t.dtype == torch.bool
    with pytest.raises(dataclasses.FrozenInstanceError):
        pl1.offset = 0.0  # type: ignore[misc]


def test_plane_normalises() -> None:
    plane = Plane(normal=np.array([0.0, 0.0, 2.0]), offset=1.0)
    np.testing.assert_allclose(plane.normal, [0, 0, 1])
    assert plane.offset == pytest.approx(0.5)
    pts = np.array([[0, 0, 0.4], [0, 0, 0.6]], dtype=np.float32)
    np.testing.assert_array_equal(plane.keep(pts), [False, True])
    with pytest.raises(InputError, match="^normal: expected a non-zero vector"):
        Plane(normal=np.zeros(3), offset=0.0)


def test_random_cut_bad_input() -> None:
    cloud = boxes(1, 100, seed=0)[0]
    bad = cloud.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="^cloud: contains NaN or inf"):
        random_cut(bad)
    with pytest.raises(InputError, match=r"^cloud: expected shape \(N, 3\) with N ≥ 5, got shape"):
        random_cut(cloud[:, :2])
    with pytest.raises(InputError, match=r"^cloud: expected shape \(N, 3\) with N ≥ 5, got shape"):
        random_cut(np.zeros((0, 3), dtype=np.float32))
    with pytest.raises(InputError, match=r"^min_fraction: expected a number in \(0, 1\)"):
        random_cut(cloud, min_fraction=0.0)
    with pytest.raises(InputError, match=r"^max_fraction: expected a number in \[min_fraction"):
        random_cut(cloud, min_fraction=0.6, max_fraction=0.5)

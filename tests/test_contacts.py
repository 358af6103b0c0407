"""mace.scoring.finger_contacts and finger_contacts_mesh against references written here.

The cloud reference is the definition in float64 numpy, vectorised over (batch, points,
fingers); the mesh contacts are checked against dense surface samples of the same mesh.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

import mace
from mace.data.airplanes import airplane_meshes, sample_surface
from mace.scoring import finger_contacts, finger_contacts_mesh
from mace.tasks.grasp import DEFAULT_FINGERS, OOD_FINGERS


def reference(samples, directions, radius):
    """The definition: among points within ``radius`` (inclusive) of the line along d, the
    smallest p·d; ties to the lowest index. float64 numpy, (B, N, 3) → (idx, depth, hit)."""
    s = np.asarray(samples, np.float64)
    d = np.asarray(directions, np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    t = np.einsum("bni,fi->bnf", s, d)  # (B, N, F)
    perp = s[:, :, None, :] - t[..., None] * d[None, None]
    inside = np.square(perp).sum(-1) <= radius * radius
    masked = np.where(inside, t, np.inf)
    idx = masked.argmin(axis=1)  # first minimum: lowest index
    hit = inside.any(axis=1)
    depth = np.where(hit, np.take_along_axis(masked, idx[:, None], 1)[:, 0], np.nan)
    return idx, depth, hit


def check_against_reference(samples, directions, radius, rtol):
    points, depth, hit = finger_contacts(samples, directions, radius)
    idx, want_depth, want_hit = reference(samples, directions, radius)
    b, f = want_hit.shape
    assert points.shape == (b, f, 3) and depth.shape == (b, f) and hit.shape == (b, f)
    assert hit.dtype == np.bool_ and depth.dtype == samples.dtype
    np.testing.assert_array_equal(hit, want_hit)
    np.testing.assert_allclose(depth, want_depth, rtol=rtol, atol=rtol)
    gathered = np.take_along_axis(samples, idx[..., None], axis=1)  # (B, F, 3)
    np.testing.assert_array_equal(points[hit], gathered[hit])
    assert np.isnan(points[~hit]).all() and np.isnan(depth[~hit]).all()
    return hit


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize(
    ("b", "n", "scale", "offset", "radius"),
    [
        (4, 2048, 0.5, 0.0, 0.04),  # the task's size: unit-ish clouds, thin fingers
        (3, 500, 0.5, 3.0, 0.4),  # a cloud away from the origin: many misses
        (2, 7, 1.0, 0.0, 0.5),  # a handful of points
        (1, 3000, 100.0, -50.0, 20.0),  # large coordinates
    ],
)
def test_contacts_match_the_definition(dtype, b, n, scale, offset, radius):
    rng = np.random.default_rng(n + b)
    s = (rng.standard_normal((b, n, 3)) * scale + offset).astype(dtype)
    # Unnormalised directions, including the task's layouts scaled up.
    dirs = np.concatenate(
        [
            DEFAULT_FINGERS * 3.0,
            OOD_FINGERS[-1:] * 0.01,
            [[2.0, 2.0, 2.0], [-1.0, -1.0, -1.0]],
            rng.standard_normal((6, 3)) * 5,
        ]
    )
    rtol = 1e-5 if dtype == np.float32 else 1e-12
    hit = check_against_reference(s, dirs, radius, rtol)
    if offset == 3.0:
        assert (~hit).any() and hit.any()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_points_at_exactly_the_radius_are_touched(dtype):
    r = 0.25
    above = np.nextafter(dtype(r), dtype(1.0))
    below = np.nextafter(dtype(r), dtype(0.0))
    # Finger along −z (unnormalised): the axis is the z axis, coming from +z.
    cloud = np.array(
        [
            [0.0, above, 2.0],  # just outside, farther up: never touched
            [r, 0.0, 1.5],  # exactly on the surface: the contact (depth −1.5)
            [0.0, -r, 1.5],  # same depth, later index: not the contact
            [below, 0.0, 1.0],  # inside, deeper
            [0.0, 0.0, -3.0],
        ],
        dtype=dtype,
    )
    points, depth, hit = finger_contacts(cloud, np.array([[0.0, 0.0, -4.0]]), r)
    assert hit.tolist() == [True]
    np.testing.assert_array_equal(points[0], cloud[1])
    assert depth[0] == dtype(-1.5)
    # Only points just outside: a miss.
    points, depth, hit = finger_contacts(cloud[:1], np.array([[0.0, 0.0, -1.0]]), r)
    assert hit.tolist() == [False] and np.isnan(depth[0]) and np.isnan(points).all()
    check_against_reference(cloud[None], np.array([[0.0, 0.0, -4.0], [1.0, 0, 0]]), r, 0)


def test_all_misses_are_nan_and_single_clouds_drop_the_batch_axis():
    cloud = np.full((10, 3), 5.0, np.float32)
    points, depth, hit = finger_contacts(cloud, DEFAULT_FINGERS, 0.1)
    assert points.shape == (5, 3) and depth.shape == (5,) and hit.shape == (5,)
    assert not hit.any() and np.isnan(points).all() and np.isnan(depth).all()


def test_torch_in_torch_out_float64_and_non_contiguous():
    rng = np.random.default_rng(3)
    base = torch.from_numpy(rng.standard_normal((3, 400, 6)))
    s = base[..., ::2]  # non-contiguous float64
    points, depth, hit = finger_contacts(s, torch.tensor(DEFAULT_FINGERS), 0.2)
    assert isinstance(points, torch.Tensor) and isinstance(hit, torch.Tensor)
    assert depth.dtype == torch.float64 and hit.dtype == torch.bool
    _, want, want_hit = reference(s.numpy(), DEFAULT_FINGERS, 0.2)
    np.testing.assert_allclose(depth.numpy(), want, rtol=1e-12)
    assert (hit.numpy() == want_hit).all()


def test_empty_batch_gives_empty_results():
    points, depth, hit = finger_contacts(np.zeros((0, 8, 3), np.float32), DEFAULT_FINGERS, 0.1)
    assert points.shape == (0, 5, 3) and depth.shape == (0, 5) and hit.shape == (0, 5)


BAD = [
    (lambda s: finger_contacts(s, [[0.0, 0.0, 0.0]], 0.1), "directions", "zero-length"),
    (lambda s: finger_contacts(s, [[1.0, 0.0, 0.0], [0, 0, 0]], 0.1), "directions", "finger 1"),
    (lambda s: finger_contacts(s, [[np.nan, 0.0, 1.0]], 0.1), "directions", "finite"),
    (lambda s: finger_contacts(s, [[np.inf, 0.0, 1.0]], 0.1), "directions", "finite"),
    (lambda s: finger_contacts(s, [1.0, 0.0, 0.0], 0.1), "directions", r"expected shape \(F, 3\)"),
    (lambda s: finger_contacts(s, np.ones((2, 4)), 0.1), "directions", r"expected shape \(F, 3\)"),
    (lambda s: finger_contacts(s, np.ones((0, 3)), 0.1), "directions", "at least one"),
    (lambda s: finger_contacts(s, DEFAULT_FINGERS, -0.1), "radius", "expected a finite number > 0"),
    (lambda s: finger_contacts(s, DEFAULT_FINGERS, 0.0), "radius", "expected a finite number > 0"),
    (lambda s: finger_contacts(s, DEFAULT_FINGERS, np.nan), "radius", "expected a finite .* > 0"),
    (lambda s: finger_contacts(s, DEFAULT_FINGERS, "wide"), "radius", "expected a finite .* > 0"),
    (
        lambda s: finger_contacts(s[..., :2], DEFAULT_FINGERS, 0.1),
        "samples",
        "expected last dimension 3",
    ),
    (lambda s: finger_contacts(s[0, :, 0], DEFAULT_FINGERS, 0.1), "samples", "expected shape"),
    (lambda s: finger_contacts(s[:, :0], DEFAULT_FINGERS, 0.1), "samples", "empty"),
    (
        lambda s: finger_contacts(s.astype(bool), DEFAULT_FINGERS, 0.1),
        "samples",
        "expected a real-valued .* got dtype bool",
    ),
]


@pytest.mark.parametrize(("call", "arg", "what"), BAD)
def test_bad_input_raises_input_error_naming_the_argument(call, arg, what):
    s = np.random.default_rng(9).standard_normal((2, 20, 3)).astype(np.float32)
    with pytest.raises(mace.InputError, match=rf"^{arg}: .*({what})"):
        call(s)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_samples_are_refused(bad):
    s = np.zeros((3, 50, 3), np.float32)
    s[2, 11, 0] = bad
    with pytest.raises(mace.InputError, match=r"^samples: .*finite.*cloud 2, point 11"):
        finger_contacts(s, DEFAULT_FINGERS, 0.1)


def test_the_extension_refuses_bad_input_too():
    """The raw binding validates what the Python wrapper normally checks first."""
    s = np.zeros((2, 5, 3), np.float32)
    with pytest.raises(mace.InputError, match="^directions: .*zero-length"):
        mace._core.finger_contacts(s, np.zeros((1, 3)), 0.1)
    with pytest.raises(mace.InputError, match="^radius: "):
        mace._core.finger_contacts(s, np.ones((1, 3)), -1.0)
    with pytest.raises(mace.InputError, match="^samples: .*C-contiguous"):
        mace._core.finger_contacts(np.zeros((2, 5, 6), np.float32)[..., ::2], np.ones((1, 3)), 1)
    with pytest.raises(mace.InputError, match="^rays: "):
        mace._core.finger_contacts_mesh(
            np.zeros((3, 3)), np.array([[0, 1, 2]], np.uint32), np.ones((1, 3)), 0.1, -2
        )


def test_a_rust_panic_is_a_python_exception_not_a_crash():
    with pytest.raises(RuntimeError, match="internal error in mace's Rust core"):
        mace._core._panic_for_tests()
    # The extension still works afterwards.
    _, _, hit = finger_contacts(np.zeros((4, 3)), DEFAULT_FINGERS, 0.1)
    assert hit.all()


def test_finger_contacts_releases_the_gil(ticks_during):
    rng = np.random.default_rng(11)
    s = rng.standard_normal((2048, 2048, 3)).astype(np.float32)
    dirs = rng.standard_normal((32, 3))
    during, secs = ticks_during(lambda: finger_contacts(s, dirs, 0.05))
    assert during >= 2 or secs < 0.005


# ---------------------------------------------------------------------------------------
# Meshes


def test_mesh_contacts_on_a_sphere_are_its_radius():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    dirs = np.random.default_rng(0).standard_normal((20, 3))
    points, depth, hit = finger_contacts_mesh(sphere.vertices, sphere.faces, dirs, 0.05)
    assert points.shape == (20, 3) and depth.shape == (20,) and hit.all()
    assert depth.dtype == np.float64
    # On a convex sphere the disc's centre touches first: depth −R, up to the facets.
    np.testing.assert_allclose(depth, -0.5, atol=2e-3)
    np.testing.assert_allclose(np.linalg.norm(points, axis=1), 0.5, atol=2e-3)


def test_mesh_contacts_miss_and_offset_meshes():
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    box.apply_translation((0.0, 2.0, 0.0))
    dirs = np.array([[1.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, -1.0, 0.0]])
    points, depth, hit = finger_contacts_mesh(box.vertices, box.faces, dirs, 0.04)
    assert hit.tolist() == [False, True, True]
    assert np.isnan(depth[0]) and np.isnan(points[0]).all()
    np.testing.assert_allclose(depth[1:], [1.9, -2.1], atol=1e-5)
    v32 = box.vertices.astype(np.float32)
    _, d32, _ = finger_contacts_mesh(torch.from_numpy(v32), box.faces, dirs, 0.04)
    assert isinstance(d32, torch.Tensor) and d32.dtype == torch.float32


def test_mesh_contacts_converge_to_dense_cloud_contacts():
    """Mesh (ray bundle) and cloud contacts approach each other as density and rays grow."""
    rng = np.random.default_rng(5)
    dirs = np.concatenate([DEFAULT_FINGERS, OOD_FINGERS[-1:], rng.standard_normal((6, 3))])
    meshes = airplane_meshes(3, seed=2)
    errors = []
    for n, rays, tol in [(20_000, 19, 0.3), (400_000, 331, 0.03)]:
        err = []
        for m in meshes:
            cloud = sample_surface(m, n, rng)
            _, dc, hc = finger_contacts(cloud, dirs, 0.04)
            _, dm, hm = finger_contacts_mesh(m.vertices, m.faces, dirs, 0.04, rays=rays)
            assert (hc == hm).all()
            err.append(np.abs(dc - dm)[hc])
        e = np.concatenate(err)
        assert e.max() < tol, (n, rays, e.max())
        errors.append(e)
    assert errors[1].mean() < 0.5 * errors[0].mean()


def test_mesh_rays_cover_the_disc_out_to_its_rim():
    # A ring around the z axis: the disc's centre passes through the hole, its rim does not.
    ring = trimesh.creation.annulus(r_min=0.05, r_max=0.2, height=0.1)
    v, f, up = ring.vertices, ring.faces, [[0.0, 0.0, 1.0]]
    _, depth, hit = finger_contacts_mesh(v, f, up, 0.1, rays=1)  # a line finger
    assert hit.tolist() == [False]
    _, depth, hit = finger_contacts_mesh(v, f, up, 0.1, rays=2)  # rounded up to 7
    assert hit.tolist() == [True]
    np.testing.assert_allclose(depth, [-0.05], atol=1e-6)
    _, _, hit = finger_contacts_mesh(v, f, up, 0.045, rays=61)
    assert hit.tolist() == [False]


BAD_MESH = [
    (
        lambda v, f: finger_contacts_mesh(v, f + 100, [[1.0, 0, 0]], 0.1),
        "faces",
        r"expected vertex indices in \[0, 8\), got 107",
    ),
    (
        lambda v, f: finger_contacts_mesh(v, f - 100, [[1.0, 0, 0]], 0.1),
        "faces",
        r"expected vertex indices in \[0, 8\), got -100",
    ),
    (
        lambda v, f: finger_contacts_mesh(v, f * 1.0, [[1.0, 0, 0]], 0.1),
        "faces",
        "expected an integer array, got dtype float64",
    ),
    (
        lambda v, f: finger_contacts_mesh(v, f[:, :2], [[1.0, 0, 0]], 0.1),
        "faces",
        r"expected shape \(T, 3\), got shape \(12, 2\)",
    ),
    (
        lambda v, f: finger_contacts_mesh(v[:, :2], f, [[1.0, 0, 0]], 0.1),
        "vertices",
        r"expected shape \(V, 3\), got shape \(8, 2\)",
    ),
    (lambda v, f: finger_contacts_mesh(v, f, [[0.0, 0, 0]], 0.1), "directions", "zero-length"),
    (
        lambda v, f: finger_contacts_mesh(v, f, [[1.0, 0, 0]], -1),
        "radius",
        "expected a finite number > 0, got -1",
    ),
    (
        lambda v, f: finger_contacts_mesh(v, f, [[1.0, 0, 0]], 0.1, rays=0),
        "rays",
        "expected an integer ≥ 1, got 0",
    ),
    (
        lambda v, f: finger_contacts_mesh(v, f, [[1.0, 0, 0]], 0.1, rays=2.5),
        "rays",
        "expected an integer ≥ 1, got 2.5",
    ),
    (lambda v, f: finger_contacts_mesh(v, f[:0], [[1.0, 0, 0]], 0.1), "faces", "non-empty"),
    (lambda v, f: finger_contacts_mesh(v * np.nan, f, [[1.0, 0, 0]], 0.1), "vertices", "finite"),
]


@pytest.mark.parametrize(("call", "arg", "what"), BAD_MESH)
def test_bad_meshes_raise_input_error_naming_the_argument(call, arg, what):
    box = trimesh.creation.box()
    with pytest.raises(mace.InputError, match=rf"^{arg}: .*({what})"):
        call(np.asarray(box.vertices), np.asarray(box.faces))

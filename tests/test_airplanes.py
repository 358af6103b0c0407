"""The procedural airplanes (mace.data.airplanes) and the ShapeNet cloud loader."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

import mace
from mace.data import ShapeNetClouds, airplane_meshes, airplanes, random_z_rotation
from mace.data.airplanes import airplane_mesh, random_params, rotate_z, sample_surface
from mace.data.shapenet import read_ply_points


@pytest.fixture(scope="module")
def planes():
    return airplanes(6, points=1024, seed=4)


def test_shapes_dtype_and_normalisation(planes):
    assert planes.shape == (6, 1024, 3) and planes.dtype == np.float32
    norms = np.linalg.norm(planes, axis=2)
    assert norms.max() <= 1.0 + 1e-6
    assert norms.max(axis=1).min() > 0.9  # each one nearly touches the unit sphere
    # Centred at the area centroid: the sample mean is near the origin.
    assert np.abs(planes.mean(axis=1)).max() < 0.05
    # Fuselage along x (the longest extent is x or the wingspan y), up is z (flattest).
    ext = planes.max(axis=1) - planes.min(axis=1)
    assert (ext[:, 2] < ext[:, 0]).all() and (ext[:, 2] < ext[:, 1]).all()
    # Mirror symmetric about the xz plane (up to sampling).
    assert np.abs(planes[..., 1].mean(axis=1)).max() < 0.05


def test_meshes_follow_the_same_convention():
    meshes = airplane_meshes(4, seed=4)
    assert len(meshes) == 4 and all(isinstance(m, trimesh.Trimesh) for m in meshes)
    for m in meshes:
        v = np.asarray(m.vertices)
        np.testing.assert_allclose(np.linalg.norm(v, axis=1).max(), 1.0, rtol=1e-12)
        centroid = (m.triangles_center * m.area_faces[:, None]).sum(0) / m.area
        np.testing.assert_allclose(centroid, 0.0, atol=1e-12)
        # The nose (+x) is the farthest forward point, on the fuselage axis.
        nose = v[v[:, 0].argmax()]
        assert abs(nose[1]) < 0.05


def test_points_lie_on_the_mesh_surface():
    meshes = airplane_meshes(2, seed=7)
    clouds = airplanes(2, points=500, seed=7)
    for m, c in zip(meshes, clouds, strict=True):
        tris = np.asarray(m.triangles)
        assert on_some_triangle(c.astype(np.float64), tris).all()
        # The check is not vacuous: points moved off the surface fail it.
        off = c.astype(np.float64) + np.random.default_rng(0).normal(0, 0.01, c.shape)
        assert on_some_triangle(off, tris).mean() < 0.1


def on_some_triangle(points, tris, eps=1e-5):
    """Whether each point lies (within eps) inside some triangle: in its plane, with
    barycentric coordinates all ≥ −eps. Vectorised over (points, triangles)."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    area2 = np.linalg.norm(n, axis=1)
    keep = area2 > 1e-14
    a, e1, e2, n, area2 = a[keep], e1[keep], e2[keep], n[keep], area2[keep]
    unit = n / area2[:, None]
    d = points[:, None, :] - a[None]  # (P, T, 3)
    plane = np.abs(np.einsum("ptk,tk->pt", d, unit))
    # Barycentric coordinates of the projection.
    d00, d01, d11 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d20 = np.einsum("ptk,tk->pt", d, e1)
    d21 = np.einsum("ptk,tk->pt", d, e2)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    inside = (v >= -eps) & (w >= -eps) & (v + w <= 1 + eps) & (plane < eps)
    return inside.any(axis=1)


def test_determinism_by_seed_and_prefix_stability():
    a = airplanes(5, points=256, seed=11)
    np.testing.assert_array_equal(a, airplanes(5, points=256, seed=11))
    np.testing.assert_array_equal(a[:3], airplanes(3, points=256, seed=11))
    assert not np.allclose(a, airplanes(5, points=256, seed=12))
    m1 = airplane_meshes(2, seed=11)
    m2 = airplane_meshes(2, seed=11)
    np.testing.assert_array_equal(m1[1].vertices, m2[1].vertices)


def test_random_proportions_vary():
    rng = np.random.default_rng(0)
    params = [random_params(rng) for _ in range(40)]
    spans = {p.wing_span for p in params}
    assert len(spans) == 40
    assert {p.engine_pairs for p in params} == {0, 1, 2}
    assert any(p.t_tail for p in params) and not all(p.t_tail for p in params)
    raw = airplane_mesh(params[0], normalize=False)
    assert raw.vertices[:, 0].max() == pytest.approx(0.5 - 0.03 * params[0].nose, abs=0.01)


def test_rotation_augmentation():
    base = airplanes(8, points=128, seed=3)
    rot = airplanes(8, points=128, seed=3, rotate=True)
    # Same shapes, rotated about z only: z and the distance to the z axis are kept.
    np.testing.assert_allclose(rot[..., 2], base[..., 2], atol=1e-6)
    np.testing.assert_allclose(
        np.hypot(rot[..., 0], rot[..., 1]), np.hypot(base[..., 0], base[..., 1]), atol=1e-5
    )
    # The angles lie in [−π/4, π/4]: recover each from the farthest-forward nose point.
    i = base[..., 0].argmax(axis=1)
    p, q = base[np.arange(8), i], rot[np.arange(8), i]
    ang = np.arctan2(q[:, 1], q[:, 0]) - np.arctan2(p[:, 1], p[:, 0])
    ang = (ang + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(ang).max() <= math.pi / 4 + 1e-5 and np.abs(ang).std() > 0.05
    np.testing.assert_allclose(rotate_z(base, np.zeros(8)), base)
    aug = random_z_rotation(base, seed=0, max_angle=0.1)
    assert aug.shape == base.shape and aug.dtype == np.float32


def test_sample_surface_is_uniform_by_area():
    box = trimesh.creation.box(extents=(4.0, 1.0, 1.0))  # two 1×1 end faces of area 18
    pts = sample_surface(box, 20_000, np.random.default_rng(0))
    ends = np.isclose(np.abs(pts[:, 0]), 2.0, atol=1e-5).mean()
    assert ends == pytest.approx(2 / 18, abs=0.01)


@pytest.mark.parametrize(
    ("call", "arg", "what"),
    [
        (lambda: airplanes(-1), "n", "an integer ≥ 0"),
        (lambda: airplanes(2, points=0), "points", "an integer ≥ 1"),
        (lambda: airplanes(2, seed=-3), "seed", "an integer ≥ 0"),
        (lambda: airplanes(2.5), "n", "an integer ≥ 0"),
        (
            lambda: rotate_z(np.zeros((2, 4, 3)), np.zeros(3)),
            "angles",
            r"one angle per cloud \(2\)",
        ),
        (lambda: rotate_z(np.zeros((4, 3)), np.zeros(4)), "clouds", r"shape \(n, N, 3\)"),
    ],
)
def test_bad_arguments(call, arg, what):
    with pytest.raises(mace.InputError, match=rf"^{arg}: expected {what}, got "):
        call()


# ---------------------------------------------------------------------------------------
# ShapeNet loader, on a tiny release-like folder written here


def write_ply(path, points, binary, extra=False):
    n = len(points)
    props = ["property float x", "property float y", "property float z"]
    if extra:  # an extra property between coordinates and another element before vertex
        props.insert(1, "property uchar flag")
    fmt = "binary_little_endian" if binary else "ascii"
    header = ["ply", f"format {fmt} 1.0", "comment written by the mace tests"]
    if extra:
        header += ["element camera 1", "property double fov"]
    header += [f"element vertex {n}", *props, "element face 0"]
    header += ["property list uchar int vertex_indices", "end_header"]
    head = ("\n".join(header) + "\n").encode()
    if binary:
        if extra:
            dt = np.dtype([("x", "<f4"), ("flag", "u1"), ("y", "<f4"), ("z", "<f4")])
            rec = np.zeros(n, dt)
            rec["x"], rec["y"], rec["z"], rec["flag"] = points.T[0], points.T[1], points.T[2], 7
            body = np.array([0.5], "<f8").tobytes() + rec.tobytes()
        else:
            body = points.astype("<f4").tobytes()
    else:
        rows = [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in points]
        if extra:
            rows = ["0.5"] + [f"{x:.9g} 7 {y:.9g} {z:.9g}" for x, y, z in points]
        body = ("\n".join(rows) + "\n").encode()
    path.write_bytes(head + body)


@pytest.fixture()
def release(tmp_path):
    rng = np.random.default_rng(0)
    clouds = {}
    (tmp_path / "02691156").mkdir()
    (tmp_path / "02691156" / "split").mkdir()
    (tmp_path / "03001627").mkdir()
    specs = [
        ("02691156/a.ply", True, False),
        ("02691156/b.ply", False, False),
        ("02691156/split/c.ply", True, True),
        ("02691156/d.ply", False, True),
        ("03001627/e.ply", True, False),
    ]
    for name, binary, extra in specs:
        pts = rng.standard_normal((64, 3)).astype(np.float32) * 0.3 + [0.5, 0.0, -0.2]
        write_ply(tmp_path / name, pts, binary, extra)
        clouds[name] = pts
    return tmp_path, clouds


def test_read_ply_ascii_and_binary(release):
    root, clouds = release
    for name, pts in clouds.items():
        got = read_ply_points(root / name)
        assert got.shape == (64, 3) and got.dtype == np.float32
        np.testing.assert_allclose(got, pts, rtol=1e-6, atol=1e-7)


def test_shapenet_clouds_raw_and_normalised(release):
    root, clouds = release
    raw = ShapeNetClouds(root, axes=None, normalize=False)
    assert len(raw) == 4 and raw.labels == ["airplane"] * 4
    names = [p.relative_to(root).as_posix() for p in raw.paths]
    assert names == sorted(names)
    for p, cloud in zip(names, raw, strict=True):
        np.testing.assert_allclose(cloud, clouds[p], rtol=1e-6, atol=1e-7)
    ds = ShapeNetClouds(root)  # shapenet axes to mace's, normalised
    x = ds[0]
    src = clouds[names[0]]
    src = np.stack([-src[:, 2], -src[:, 0], src[:, 1]], axis=1)
    src = src - src.mean(0)
    np.testing.assert_allclose(x, src / np.linalg.norm(src, axis=1).max(), atol=1e-5)
    arr = ds.array()
    assert arr.shape == (4, 64, 3)
    np.testing.assert_allclose(np.linalg.norm(arr, axis=2).max(axis=1), 1.0, rtol=1e-5)
    assert ds.array(points=32).shape == (4, 32, 3)
    both = ShapeNetClouds(root, classes=("airplane", "03001627"))
    assert len(both) == 5 and both.labels[-1] == "03001627"


def test_shapenet_clouds_errors(release, tmp_path_factory):
    root, _ = release
    with pytest.raises(mace.InputError, match="^classes: unknown class"):
        ShapeNetClouds(root, classes=("spaceship",))
    with pytest.raises(mace.InputError, match="^classes: no folder"):
        ShapeNetClouds(root, classes=("car",))
    with pytest.raises(mace.InputError, match="^root: expected a directory, got "):
        ShapeNetClouds(root / "nope")
    with pytest.raises(mace.InputError, match="^axes: expected one of 'shapenet', None, got 'y"):
        ShapeNetClouds(root, axes="y-up")
    with pytest.raises(mace.InputError, match=r"^classes: expected at least one class, got \(\)"):
        ShapeNetClouds(root, classes=())
    bad = tmp_path_factory.mktemp("bad")
    (bad / "02691156").mkdir()
    (bad / "02691156" / "x.ply").write_bytes(b"not a ply")
    with pytest.raises(mace.ObservationError, match=r"x\.ply: expected a PLY file"):
        ShapeNetClouds(bad)[0]

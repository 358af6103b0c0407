"""Regression tests of the Rust core's hardening (issue 15): each failed before its fix.

- knn's indices stay valid (and right) when squared distances overflow or underflow;
- mesh contacts keep their precision at every scale, offset and radius;
- degenerate URDF collision geometry is refused, naming the file and the link, before any
  convex hull is taken of it (it used to panic inside parry);
- the capsule and hull fits finish fast on collinear, flat, duplicate and identical points;
- huge integers and floats are refused with an error naming the argument.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

import mace
from mace import _core
from mace.robots import UrdfRobot
from mace.scoring import ArmChecker, chamfer_k, finger_contacts, finger_contacts_mesh, knn

# ------------------------------------------------------------------ knn: valid indices


def test_knn_indices_stay_valid_when_squared_distances_overflow_float32() -> None:
    q = np.zeros((1, 3), np.float32)
    r = np.array([[2e20, 0, 0], [1e20, 0, 0]], np.float32)
    # was [[4294967295, 4294967295]]: the padding index, the distances both +inf
    assert knn(q, r, k=2).tolist() == [[1, 0]]
    r64 = np.array([[2e154, 0, 0], [1e154, 0, 0], [3e154, 0, 0]])
    assert knn(np.zeros((1, 3)), r64, k=3).tolist() == [[1, 0, 2]]


def test_knn_orders_neighbours_whose_squared_distances_underflow() -> None:
    q = np.zeros((1, 3), np.float32)
    r = np.array([[3e-25, 0, 0], [1e-25, 0, 0], [2e-25, 0, 0]], np.float32)
    # the squared distances are below float32's smallest subnormal: they all tied at 0
    assert knn(q, r, k=3).tolist() == [[1, 2, 0]]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_knn_matches_brute_force_on_clouds_near_the_overflow_limit(dtype: type) -> None:
    rng = np.random.default_rng(0)
    scale = 4e19 if dtype is np.float32 else 3e154
    for _ in range(40):
        q = (rng.uniform(-1, 1, (2, 7, 3)) * scale).astype(dtype)
        r = (rng.uniform(-1, 1, (2, 30, 3)) * scale).astype(dtype)
        idx = knn(q, r, k=5)
        assert idx.min() >= 0 and idx.max() < 30
        # brute force on the same values, scaled by 2^-k (exact) so float64 cannot overflow
        s = 2.0**-600 if dtype is np.float64 else 1.0
        qq, rr = q.astype(np.float64) * s, r.astype(np.float64) * s
        d = ((qq[:, :, None, :] - rr[:, None, :, :]) ** 2).sum(-1)
        got = np.take_along_axis(d, idx, axis=2)
        want = np.sort(d, axis=2)[:, :, :5]
        np.testing.assert_allclose(got, want, rtol=1e-5)


@pytest.mark.parametrize(("dtype", "far"), [(np.float32, 2e19), (np.float64, 1.5e154)])
def test_chamfer_whose_largest_squared_distance_overflows(dtype: type, far: float) -> None:
    # the target point's 5 neighbours: four at distance 0, one whose squared distance
    # overflows the dtype; their average (far² / 5) does not: it was inf
    samples = np.zeros((5, 3), dtype)
    samples[4, 0] = far
    target = np.zeros((1, 3), dtype)
    got = chamfer_k(samples, target, k=5, one_sided=True)
    assert got.dtype == dtype
    np.testing.assert_allclose(got, [far * (far / 5)], rtol=1e-6)


# ------------------------------------------------------------------ mesh contacts


def _cube(h: float, center: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    v = np.array(
        [[(-h, h)[(i >> a) & 1] + center[a] for a in range(3)] for i in range(8)], np.float64
    )
    quads = [[0, 2, 6, 4], [1, 5, 7, 3], [0, 4, 5, 1], [2, 3, 7, 6], [0, 1, 3, 2], [4, 6, 7, 5]]
    f = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    return v, f


@pytest.mark.parametrize("scale", [1e-12, 1e-9, 1e-6, 1.0, 1e3, 1e9])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_mesh_contact_depths_are_exact_at_every_scale(scale: float, dtype: type) -> None:
    v, f = _cube(0.5 * scale)
    dirs = [[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]]
    _, depth, hit = finger_contacts_mesh(v.astype(dtype), f, dirs, 0.1 * scale)
    assert hit.all()
    # was 3% off at 1e-6, and a miss or a depth of 0 below
    np.testing.assert_allclose(depth, -0.5 * scale, rtol=1e-5)


def test_mesh_contacts_of_a_small_mesh_far_from_the_origin() -> None:
    v, f = _cube(5e-4, (1e3, 0.0, 0.0))
    _, depth, hit = finger_contacts_mesh(v, f, [[1.0, 0, 0], [-1.0, 0, 0]], 1e-4)
    assert hit.all()
    np.testing.assert_allclose(depth, [1e3 - 5e-4, -(1e3 + 5e-4)], rtol=0, atol=1e-8)


@pytest.mark.parametrize("radius", [1e7, 1e39, 1e300])
def test_mesh_contacts_with_huge_radii(radius: float) -> None:
    v, f = _cube(0.5)
    # was depth 0 at 1e7 (rays starting 1e7 away in float32) and a silent miss at 1e39
    _, depth, hit = finger_contacts_mesh(v, f, [[1.0, 0, 0]], radius)
    assert hit.tolist() == [True]
    assert depth[0] == pytest.approx(-0.5, abs=1e-6)


# ------------------------------------------------------------------ huge arguments


def test_huge_integers_and_floats_name_the_argument() -> None:
    cloud = np.zeros((4, 3))
    v, f = _cube(0.5)
    with pytest.raises(mace.InputError, match="^k: .*larger"):
        knn(cloud, cloud, 2**63)
    with pytest.raises(mace.InputError, match="^k: .*larger"):
        chamfer_k(cloud, cloud, 2**63)
    with pytest.raises(mace.InputError, match="^k: .*larger"):
        chamfer_k(cloud, cloud, 2**64, one_sided=True)
    with pytest.raises(mace.InputError, match="^rays: .*≤ 1000000"):
        finger_contacts_mesh(v, f, [[1.0, 0, 0]], 0.1, rays=2**63)
    with pytest.raises(mace.InputError, match="^radius: .*finite number > 0"):
        finger_contacts(cloud, [[1.0, 0, 0]], 10**400)
    with pytest.raises(mace.InputError, match="^radius: .*finite number > 0"):
        finger_contacts_mesh(v, f, [[1.0, 0, 0]], 10**400)


def test_a_huge_margin_names_the_argument(tmp_path: Path) -> None:
    robot = UrdfRobot(_urdf_path(tmp_path, "<box size='0.1 0.1 0.1'/>"))
    with pytest.raises(mace.InputError, match="^margin: .*finite number ≥ 0"):
        ArmChecker(robot, [], margin=10**400)


# ------------------------------------------------------------------ degenerate URDF geometry

_URDF = """<?xml version="1.0"?>
<robot name="r">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <link name="arm"><collision><geometry>{geometry}</geometry></collision></link>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="arm"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1"/>
  </joint>
</robot>
"""


def _urdf_path(folder: Path, geometry: str) -> Path:
    # a fresh name per geometry: the fitted capsules are cached per URDF file
    path = folder / f"robot_{abs(hash(geometry))}.urdf"
    if not path.exists():
        path.write_text(_URDF.format(geometry=geometry))
    return path


def _obj(folder: Path, name: str, verts: np.ndarray) -> str:
    (folder / name).write_text("".join(f"v {x} {y} {z}\n" for x, y, z in verts))
    return f"<mesh filename='{name}'/>"


@pytest.mark.parametrize(
    ("geometry", "why"),
    [
        ("<box size='0 0 0'/>", "expected 3 finite number"),
        ("<box size='0.1 0.1 0'/>", "expected 3 finite number"),
        ("<box size='0.1 0.1'/>", "expected 3 finite number"),
        ("<box size='0.1 a 0.1'/>", "not 3 number"),
        ("<box size='0.1 nan 0.1'/>", "expected 3 finite number"),
        ("<sphere radius='0'/>", "expected 1 finite number"),
        ("<cylinder radius='0.05' length='0'/>", "expected 1 finite number"),
        ("flat.obj", "flat"),
        ("line.obj", "collinear"),
        ("point.obj", "single point"),
        ("<mesh filename='missing.obj'/>", "cannot be read"),
        ("<mesh filename='flat.obj' scale='1 0 1'/>", "flat|collinear"),
    ],
)
def test_degenerate_collision_geometry_is_refused_naming_the_file_and_link(
    tmp_path: Path, geometry: str, why: str
) -> None:
    rng = np.random.default_rng(2)
    meshes = {
        "flat.obj": np.c_[rng.uniform(-0.1, 0.1, (50, 2)), np.zeros(50)],
        "line.obj": np.c_[rng.uniform(-0.1, 0.1, 50), np.zeros(50), np.zeros(50)],
        "point.obj": np.full((8, 3), 0.05),
    }
    for name, v in meshes.items():
        tag = _obj(tmp_path, name, v)
        if geometry == name:
            geometry = tag
    path = _urdf_path(tmp_path, geometry)
    pattern = rf"^urdf: .*{path.name}: link 'arm': collision .*({why})"
    if "<mesh" not in geometry:
        # primitives are checked when the robot is built
        with pytest.raises(mace.InputError, match=pattern):
            UrdfRobot(path)
        return
    # meshes when they are first read: was RuntimeError "internal error" (a panic in
    # parry's convex hull)
    robot = UrdfRobot(path)
    with pytest.raises(mace.InputError, match=pattern):
        _ = robot.capsules
    with pytest.raises(mace.InputError, match=pattern):
        _ = robot.hulls
    with pytest.raises(mace.InputError, match=pattern):
        ArmChecker(robot, [])


def test_solid_geometry_still_loads(tmp_path: Path) -> None:
    robot = UrdfRobot(_urdf_path(tmp_path, "<cylinder radius='0.05' length='0.3'/>"))
    chk = ArmChecker(robot, [], floor=False)
    assert chk.check(np.zeros((3, 1)))[0].tolist() == [False] * 3


def test_the_core_fits_degenerate_point_sets_without_panicking() -> None:
    for pts in [np.zeros((8, 3)), np.full((5, 3), 2.0), np.c_[np.arange(6.0), np.zeros((6, 2))]]:
        for pieces in (1, 3):
            a, b, r = _core.fit_capsules(pts, pieces, 0.001)
            assert np.all(r >= 0.001)
        verts, excess = _core.hull_vertices(pts)
        assert len(verts) <= 2 and excess < 1e-12


# ------------------------------------------------------------------ fits: bounded time


def _adversarial(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    sphere = rng.normal(size=(n, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    return {
        "collinear": np.c_[rng.uniform(0, 1, n), np.zeros((n, 2))] @ rot,
        "collinear-even": np.c_[np.linspace(0, 1, n), np.zeros((n, 2))],
        "coplanar": np.c_[rng.uniform(0, 1, (n, 2)), np.zeros(n)] @ rot,
        "circle": np.c_[np.cos(np.arange(n)), np.sin(np.arange(n)), np.zeros(n)],
        "identical": np.full((n, 3), 0.3),
        "duplicates": np.repeat(rng.uniform(-1, 1, (10, 3)), n // 10, axis=0),
        "two-points": np.repeat([[0.0, 0, 0], [1.0, 1, 1]], n // 2, axis=0),
        "needle": rng.uniform(-1, 1, (n, 3)) * [1, 1e-7, 1e-7],
        "thin": rng.uniform(-1, 1, (n, 3)) * [1, 1, 1e-7],
        "ellipsoid": sphere * [1.0, 0.05, 0.05],
        "offset": rng.uniform(-1, 1, (n, 3)) + 1e6,
        "tiny": rng.uniform(-1, 1, (n, 3)) * 1e-12,
    }


def _outside(pts: np.ndarray, a: np.ndarray, b: np.ndarray, r: np.ndarray) -> float:
    """How far the farthest point lies outside the union of the capsules."""
    worst = np.full(len(pts), np.inf)
    for ai, bi, ri in zip(a, b, r, strict=True):
        d = bi - ai
        dd = max(float(d @ d), 1e-300)
        t = np.clip((pts - ai) @ d / dd, 0, 1)
        worst = np.minimum(worst, np.linalg.norm(pts - ai - t[:, None] * d, axis=1) - ri)
    return float(worst.max())


#: A hang guard, not a timing: before the fix these fits took 60 s to over 4 minutes; their
#: times (under 1 s each) are measured side by side by benches/fits.py.
HANG_S = 10.0


def test_collinear_capsule_fits_are_fast() -> None:
    # was about 60 s for 200 points in 8 pieces, superlinear in the points
    pts = np.c_[np.linspace(0, 1, 200), np.zeros((200, 2))]
    t = time.perf_counter()
    a, b, r = _core.fit_capsules(pts, 8, 0.001)
    assert time.perf_counter() - t < HANG_S
    assert _outside(pts, a, b, r) <= 0


@pytest.mark.parametrize("name", sorted(_adversarial(10)))
def test_every_fit_finishes_on_1000_adversarial_vertices(name: str) -> None:
    pts = np.ascontiguousarray(_adversarial(1000)[name])
    size = float(np.ptp(pts, axis=0).max())
    for pieces in (1, 2, 8):
        t = time.perf_counter()
        a, b, r = _core.fit_capsules(pts, pieces, 0.0)
        assert time.perf_counter() - t < HANG_S, (name, pieces)
        assert _outside(pts, a, b, r) <= 1e-12 * max(1.0, float(np.abs(pts).max()))
        assert len(r) <= pieces
    t = time.perf_counter()
    verts, excess = _core.hull_vertices(pts)
    assert time.perf_counter() - t < HANG_S, name
    # (GJK's absolute tolerance is 1e-13)
    assert 1 <= len(verts) <= len(pts) and excess <= 1e-6 * size + 1e-12

"""Behaviour of mace.robots, the arm collision checker, the IK scenes and ReachTask."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import torch

import mace
from mace import _core
from mace.baselines import numerical_ik
from mace.robots import Panda, load_mesh_vertices
from mace.scoring import ArmChecker, Box
from mace.tasks import ReachTask, scenes

#: The Panda's usual "ready" pose: free of the floor and of itself.
READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)


@pytest.fixture(scope="module")
def panda() -> Panda:
    return Panda()


# ------------------------------------------------------------------ robot


def test_panda_model(panda: Panda) -> None:
    assert panda.dof == 7
    assert panda.link_names[0] == "panda_link0"
    assert panda.link_names[-1] == "panda_grasptarget"
    assert panda.ee_link == "panda_grasptarget"
    assert panda.lower.shape == panda.upper.shape == (7,)
    assert panda.lower[3] == pytest.approx(-3.1416) and panda.upper[3] == 0.0
    # q = 0: upper arm and forearm straight up (0.333 + 0.316 + 0.384), the flange turned
    # down at link6/7 (0.088 along x), then 0.107 + 0.105 down to the grasp target
    ee = panda.ee(np.zeros(7))
    np.testing.assert_allclose(ee, [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107 - 0.105], atol=1e-9)


def test_single_and_batched_shapes_and_torch(panda: Panda) -> None:
    q = panda.random_configurations(4, seed=0)
    assert panda.fk(q).shape == (4, 13, 4, 4)
    assert panda.fk(q[0]).shape == (13, 4, 4)
    t = torch.tensor(q, dtype=torch.float32)
    out = panda.ee(t)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32 and out.shape == (4, 3)
    np.testing.assert_allclose(out.numpy(), panda.ee(q), atol=1e-6)
    assert panda.within_limits(q).all()
    q[1, 3] = 0.1
    assert panda.within_limits(q).tolist() == [True, False, True, True]
    assert panda.within_limits(q[0]).shape == ()
    c, e = ArmChecker(panda).check(q[0])
    assert c.shape == () and e.shape == (3,)


def _inside(caps, link: int, v: np.ndarray, shrink: float = 0.0) -> np.ndarray:
    """Which points ``v`` lie in the union of link ``link``'s capsules (radii − shrink)."""
    inside = np.zeros(len(v), dtype=bool)
    sel = caps.link == link
    for a, b, r in zip(caps.a[sel], caps.b[sel], caps.radius[sel], strict=True):
        d = b - a
        t = np.clip((v - a) @ d / max(d @ d, 1e-30), 0, 1)
        inside |= np.linalg.norm(a + t[:, None] * d - v, axis=1) <= r - shrink + 1e-9
    return inside


def test_capsules_contain_every_mesh_vertex(panda: Panda) -> None:
    caps = panda.capsules
    # every link with a collision mesh; link7 (a squat flange) gets two
    assert sorted(set(caps.link.tolist())) == [0, 1, 2, 3, 4, 5, 6, 7, 9, 10, 11]
    assert len(caps.link) == 12
    for link in set(caps.link.tolist()):
        v = panda.link_vertices(panda.link_names[link])
        assert v is not None
        assert _inside(caps, link, v, shrink=mace.robots.HULL_MARGIN).all()


def test_capsule_pieces_cover_the_link() -> None:
    robot = Panda(capsule_pieces={"panda_link5": 3})
    caps = robot.capsules
    five = robot.link_index("panda_link5")
    assert len(caps.link) == 13 and int(np.sum(caps.link == five)) == 3
    assert int(np.sum(caps.link == robot.link_index("panda_link7"))) == 1
    v = robot.link_vertices("panda_link5")
    assert v is not None
    assert _inside(caps, five, v).all()


def test_self_collision_pairs_skip_adjacent_and_rigid_links(panda: Panda) -> None:
    pairs = {frozenset(p) for p in panda.self_collision_pairs}
    assert frozenset(("panda_link0", "panda_link1")) not in pairs
    assert frozenset(("panda_link6", "panda_hand")) not in pairs  # hand rides on link7
    assert frozenset(("panda_hand", "panda_leftfinger")) not in pairs
    assert frozenset(("panda_link0", "panda_link2")) in pairs
    assert frozenset(("panda_link1", "panda_hand")) in pairs


def test_mesh_loader_reads_stl(tmp_path) -> None:
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)
    rec = np.zeros(1, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"][0] = tri
    path = tmp_path / "t.stl"
    path.write_bytes(b"\0" * 80 + np.uint32(1).tobytes() + rec.tobytes())
    np.testing.assert_allclose(load_mesh_vertices(path), tri)
    ascii_path = tmp_path / "a.stl"
    ascii_path.write_text(
        "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
        "endloop\nendfacet\nendsolid s\n"
    )
    np.testing.assert_allclose(load_mesh_vertices(ascii_path), tri)


# ------------------------------------------------------------------ checker


def test_checker_verdicts(panda: Panda) -> None:
    q = np.tile(READY, (3, 1))
    q[1, 3] = 0.5  # outside the limits
    q[2, 1] = 1.8  # folded forward to the floor
    chk = ArmChecker(panda)
    collides, ee, verdict = chk.check_detailed(q)
    assert verdict.tolist() == [
        mace.collision.FREE,
        mace.collision.OUT_OF_LIMITS,
        mace.collision.FLOOR,
    ]
    assert collides.tolist() == [False, True, True]
    np.testing.assert_allclose(ee, panda.ee(q), atol=1e-12)
    # a 4 cm cube at the grasp target fits between the open fingers; a 15 cm one does not
    small, big = Box(ee[0], (0.04, 0.04, 0.04)), Box(ee[0], (0.15, 0.15, 0.15))
    assert ArmChecker(panda, [small]).check_detailed(q[:1]).verdict.tolist() == [0]
    _, _, v = ArmChecker(panda, [big]).check_detailed(q[:1])
    assert v.tolist() == [mace.collision.OBSTACLE]
    # torch in, torch out
    c, e = chk.check(torch.tensor(q[:1], dtype=torch.float32))
    assert isinstance(c, torch.Tensor) and c.dtype == torch.bool and e.dtype == torch.float32


def _world_hull_z(robot: Panda, q: np.ndarray) -> tuple[float, float]:
    """Lowest and highest world z of the arm's hulls, grown by their pads, at ``q``."""
    poses = robot.fk(q)
    h = robot.hulls
    lo, hi = np.inf, -np.inf
    for i, link in enumerate(h.link):
        z = h.of(i) @ poses[link, 2, :3] + poses[link, 2, 3]
        lo, hi = min(lo, z.min() - h.pad[i]), max(hi, z.max() + h.pad[i])
    return float(lo), float(hi)


@pytest.mark.parametrize("geometry", ["capsules", "hull"])
def test_margin_grows_the_clearance(panda: Panda, geometry: str) -> None:
    q = np.array(READY)
    if geometry == "capsules":
        caps = ArmChecker(panda).world_capsules(q)
        top = np.max(np.maximum(caps[0][:, 2], caps[1][:, 2]) + caps[2])
    else:
        top = _world_hull_z(panda, q)[1]
    plate = Box((0.0, 0.0, top + 0.02 + 0.005), (2.0, 2.0, 0.01))
    assert not ArmChecker(panda, [plate], margin=0.019, geometry=geometry).check(q)[0]
    assert ArmChecker(panda, [plate], margin=0.021, geometry=geometry).check(q)[0]


def test_hulls_are_the_mesh_hulls(panda: Panda) -> None:
    from scipy.spatial import ConvexHull

    h = panda.hulls
    caps = panda.capsules
    assert h.link.tolist() == sorted(set(caps.link.tolist()))
    margin = mace.robots.HULL_MARGIN
    assert np.all(h.pad >= margin) and np.all(h.pad < margin + 1e-6)
    for i, link in enumerate(h.link):
        v = panda.link_vertices(panda.link_names[link])
        hv = h.of(i)
        # the hull's vertices are mesh vertices, and the mesh lies inside their hull
        assert all((v == p).all(axis=1).any() for p in hv)
        eq = ConvexHull(hv).equations
        assert np.max(v @ eq[:, :3].T + eq[:, 3]) < 1e-6
        # ... and inside the capsules around it: the capsules can serve as the broad phase
        assert _inside(caps, link, hv, shrink=h.pad[i] - 1e-6).all()


def test_hulls_are_tighter_than_capsules(panda: Panda) -> None:
    q = np.array(READY)
    # the arm hangs its fingers down: a floor-wide plate just under the fingertips' hull
    # is within the capsules (hand radius 5 cm) but clear of the hulls
    caps = ArmChecker(panda).world_capsules(q)
    caps_low = float(np.min(np.minimum(caps[0][:, 2], caps[1][:, 2]) - caps[2]))
    hull_low = _world_hull_z(panda, q)[0]
    assert hull_low - caps_low > 0.01
    plate = Box((0.0, 0.0, hull_low - 0.002 - 0.005), (2.0, 2.0, 0.01))
    hull = ArmChecker(panda, [plate], floor=False).check_detailed(q)
    capsules = ArmChecker(panda, [plate], floor=False, geometry="capsules").check_detailed(q)
    assert int(hull.verdict) == mace.collision.FREE
    assert int(capsules.verdict) == mace.collision.OBSTACLE
    raised = Box((0.0, 0.0, hull_low + 0.001 - 0.005), (2.0, 2.0, 0.01))
    assert ArmChecker(panda, [raised], floor=False).check(q)[0]
    # on random configurations the hulls never collide where the capsules are free
    qs = panda.random_configurations(2000, seed=4)
    for kw in ({"obstacles": [plate]}, {"floor": True}, {"self_collision": True}):
        a = ArmChecker(panda, **kw).check(qs)[0]
        b = ArmChecker(panda, geometry="capsules", **kw).check(qs)[0]
        assert not np.any(a & ~b) and np.sum(b & ~a) > 0


def test_box_quaternion_is_normalised() -> None:
    b = Box((0, 0, 0), (1, 1, 1), (0, 0, 2, 2))
    np.testing.assert_allclose(b.quat_xyzw, [0, 0, math.sqrt(0.5), math.sqrt(0.5)])
    np.testing.assert_allclose(b.rotation() @ [1, 0, 0], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "arg", "what"),
    [
        ({"center": (0, 0), "size": (1, 1, 1)}, "center", "3 finite numbers"),
        ({"center": (0, 0, math.nan), "size": (1, 1, 1)}, "center", "3 finite numbers"),
        ({"center": (0, 0, 0), "size": (1, 0, 1)}, "size", "3 edge lengths > 0"),
        ({"center": (0, 0, 0), "size": (1, -1, 1)}, "size", "3 edge lengths > 0"),
        ({"center": (0, 0, 0), "size": (1, 1, math.inf)}, "size", "3 finite numbers"),
        (
            {"center": (0, 0, 0), "size": (1, 1, 1), "quat_xyzw": (0, 0, 0, 0)},
            "quat_xyzw",
            "a non-zero quaternion",
        ),
        (
            {"center": (0, 0, 0), "size": (1, 1, 1), "quat_xyzw": (0, 0, 1)},
            "quat_xyzw",
            "4 finite numbers",
        ),
        ({"center": "abc", "size": (1, 1, 1)}, "center", "3 finite numbers"),
    ],
)
def test_bad_boxes(kwargs: dict, arg: str, what: str) -> None:
    with pytest.raises(mace.InputError, match=rf"^{arg}: expected {what}, got "):
        Box(**kwargs)


def test_bad_configurations(panda: Panda) -> None:
    chk = ArmChecker(panda)
    bad = [np.zeros((2, 6)), np.zeros((2, 7, 1)), np.array([[math.nan] * 7]), np.full(7, np.inf)]
    for q in bad:
        # shapes are checked in Python, finiteness in the Rust core
        expected = r"^q: (expected shape \(B, 7\) or \(7,\)|joint values must be finite)"
        with pytest.raises(mace.InputError, match=expected):
            chk.check(q)
        with pytest.raises(mace.InputError, match=expected):
            panda.fk(q)
    with pytest.raises(mace.InputError, match="^q: expected a real-valued .*, got dtype"):
        chk.check(np.array([["a"] * 7]))
    with pytest.raises(mace.InputError, match="^q: expected finite joint values"):
        panda.within_limits(np.full(7, np.nan))
    with pytest.raises(mace.InputError, match=r"^q: expected shape \(7,\), got shape \(6,\)"):
        chk.world_capsules(np.zeros(6))


def test_bad_checker_and_robot_arguments(panda: Panda) -> None:
    with pytest.raises(mace.InputError, match="^margin: expected a finite number ≥ 0"):
        ArmChecker(panda, margin=-0.01)
    with pytest.raises(mace.InputError, match="^margin: expected a finite number ≥ 0"):
        ArmChecker(panda, margin=math.nan)
    with pytest.raises(mace.InputError, match="^obstacles: expected a Box as item 0"):
        ArmChecker(panda, [((0, 0, 0), (1, 1, 1))])  # type: ignore[list-item]
    with pytest.raises(mace.InputError, match="^robot: expected a mace.robots robot"):
        ArmChecker("panda")  # type: ignore[arg-type]
    for geometry in ("mesh", "Hull", None, 3):
        with pytest.raises(mace.InputError, match="^geometry: expected one of 'hull', 'capsules'"):
            ArmChecker(panda, geometry=geometry)  # type: ignore[arg-type]
    assert isinstance(mace.InputError("x"), ValueError)
    assert "geometry='capsules'" in repr(ArmChecker(panda, geometry="capsules"))
    assert ReachTask((0, 0, 0.5), [], panda).checker.geometry == "hull"
    assert ReachTask((0, 0, 0.5), [], panda, geometry="capsules").checker.geometry == "capsules"
    with pytest.raises(mace.InputError, match="^geometry: expected one of"):
        numerical_ik((0.3, 0, 0.5), [], panda, geometry="spheres", restarts=1)
    with pytest.raises(mace.InputError, match="^base_position: expected 3 finite numbers"):
        Panda(base_position=(0, 0))
    with pytest.raises(mace.InputError, match="^base_position: expected 3 finite numbers"):
        Panda(base_position=(0, math.nan, 0))
    with pytest.raises(mace.InputError, match=r"^finger_opening: expected a number in \[0, 0.04\]"):
        Panda(finger_opening=0.1)
    with pytest.raises(mace.InputError, match="^link: expected the name of a link, got 'nope'"):
        panda.link_index("nope")
    with pytest.raises(mace.InputError, match=r"^link: expected .* an index in \[0, 13\)"):
        panda.link_positions(np.zeros(7), 99)
    with pytest.raises(mace.InputError, match="^target: expected 3 finite numbers"):
        ReachTask((0, 0), [])


def _core_checker(panda: Panda, half: np.ndarray, quat: np.ndarray, *hulls: Any) -> Any:
    """A bare core checker with one box and no capsules."""
    return _core.ArmCollisionChecker(
        panda._chain,
        np.zeros(0, np.int64),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        np.zeros(0),
        np.zeros(13, bool),
        np.zeros((0, 2), np.int64),
        12,
        np.zeros((1, 3)),
        half,
        quat,
        0.0,
        True,
        0.0,
        *hulls,
    )


def test_core_refuses_bad_arrays(panda: Panda) -> None:
    # the Rust layer re-checks what the wrappers hand it
    unit, ones = np.array([[0.0, 0.0, 0.0, 1.0]]), np.ones((1, 3))
    with pytest.raises(mace.InputError, match="box_quats_xyzw"):
        _core_checker(panda, ones, np.array([[0.0, 0.0, 0.0, 2.0]]))
    with pytest.raises(mace.InputError, match="obstacles"):
        _core_checker(panda, -ones, unit)
    i64 = np.int64
    good = (np.array([3], i64), np.array([4], i64), np.eye(4, 3), np.array([0.001]))
    assert _core_checker(panda, ones, unit, *good).has_hulls
    assert not _core_checker(panda, ones, unit).has_hulls
    bad = [
        (good[:3], "hull_links"),  # all four or none
        ((np.array([3], i64), np.array([3], i64), *good[2:]), "hull_sizes"),
        ((np.array([3], i64), np.array([0], i64), *good[2:]), "hull_sizes"),
        ((np.array([3, 4], i64), *good[1:]), "hull_sizes"),
        ((*good[:2], np.full((4, 3), np.nan), good[3]), "hull_vertices"),
        ((*good[:2], np.eye(4), good[3]), "hull_vertices"),
        ((np.array([-1], i64), *good[1:]), "hull_links"),
        ((np.array([13], i64), *good[1:]), "hulls"),
        ((*good[:3], np.array([-0.1])), "hulls"),
    ]
    for args, arg in bad:
        with pytest.raises(mace.InputError, match=arg):
            _core_checker(panda, ones, unit, *args)
    with pytest.raises(mace.InputError, match="q"):
        panda._chain.fk(np.zeros((3, 5)))
    with pytest.raises(mace.InputError, match="points"):
        _core.fit_capsules(np.zeros((0, 3)), 1, 0.0)
    with pytest.raises(mace.InputError, match="pieces"):
        _core.fit_capsules(np.zeros((4, 3)), 0, 0.0)
    with pytest.raises(mace.InputError, match="points"):
        _core.hull_vertices(np.zeros((0, 3)))
    with pytest.raises(mace.InputError, match="points"):
        _core.hull_vertices(np.full((5, 3), np.inf))
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    verts, excess = _core.hull_vertices(np.vstack([cube, np.full((3, 3), 0.5)]))
    assert sorted(map(tuple, verts)) == sorted(map(tuple, cube)) and excess < 1e-9


def test_rust_panic_becomes_runtime_error() -> None:
    with pytest.raises(RuntimeError, match="internal error"):
        _core._panic_for_tests()


# ------------------------------------------------------------------ scenes and task


def test_scenes_match_the_paper() -> None:
    w = scenes.wall(target="reference")
    assert [b.size for b in w.obstacles] == [(0.2, 0.8, 0.01), (0.11, 0.8, 0.6)]
    assert [b.center for b in w.obstacles] == [(-0.1, 0.0, 0.5), (-0.25, 0.0, 0.8)]
    np.testing.assert_allclose(w.target, [-0.17, 0, 0.56])
    assert w.robot.base_position == (-0.6, 0.0, 0.0)
    win = scenes.window()
    assert len(win.obstacles) == 4
    np.testing.assert_allclose(win.target, [0.015, 0, 0.558])
    box = scenes.box()
    assert len(box.obstacles) == 5
    t, w_ = 0.0025, 0.2
    np.testing.assert_allclose(box.target, [-0.1, -0.1, t + w_ / 2])
    # the opening faces local −x turned by −45° about z: world (−1, 1, 0)/√2
    inward = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
    chk_free = [b for b in box.obstacles if _segment_hits(b, box.target, box.target - 0.3 * inward)]
    chk_closed = [
        b for b in box.obstacles if _segment_hits(b, box.target, box.target + 0.3 * inward)
    ]
    assert not chk_free and len(chk_closed) == 1
    bottom = min(b.center[2] - b.half_size[2] for b in box.obstacles if b.size[2] == t)
    assert bottom == pytest.approx(0.0, abs=1e-12)


def _segment_hits(box: Box, a: np.ndarray, b: np.ndarray, n: int = 400) -> bool:
    pts = a + np.linspace(0, 1, n)[:, None] * (b - a)
    local = (pts - np.array(box.center)) @ box.rotation()
    return bool(np.any(np.all(np.abs(local) <= np.array(box.half_size), axis=1)))


def test_reach_task_scores(panda: Panda) -> None:
    scene = scenes.wall()
    task = ReachTask.from_scene(scene)
    q = scene.robot.random_configurations(256, seed=0)
    s = task.score(q)
    assert isinstance(s, torch.Tensor) and s.shape == (256,) and s.dtype == torch.float32
    r = task.check(q)
    ee = scene.robot.ee(q)
    want = np.where(r.collides, 0.0, np.exp(-np.linalg.norm(ee - scene.target, axis=1)))
    np.testing.assert_allclose(s.numpy(), want, rtol=1e-6)
    assert (s[torch.from_numpy(r.collides)] == 0).all() and (s > 0).any()
    s64 = task.score(torch.tensor(q))
    assert s64.dtype == torch.float64 and s64.device.type == "cpu"
    assert ((s64 >= 0) & (s64 <= 1)).all()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.cuda
def test_reach_task_keeps_the_device() -> None:
    task = ReachTask.from_scene(scenes.window())
    q = torch.zeros(8, 7, device="cuda")
    assert task.score(q).device.type == "cuda"

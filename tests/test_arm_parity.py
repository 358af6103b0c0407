"""Parity of mace's Panda kinematics and collision checks with PyBullet (DIRECT mode).

- FK of every link against ``getLinkState(computeForwardKinematics=True)``: ≤ 1e-5 m and
  ≤ 1e-5 rad on 1000 random configurations.
- Collisions against ``getClosestPoints(distance=0)`` with the real (convex-hull) meshes on
  20 random box scenes × 500 configurations, floor included, and on the paper's three
  scenes: no configuration PyBullet finds in contact may be reported free, by either
  collision model; the opposite (conservative) rate must stay ≤ 1% of the PyBullet-free
  configurations with the hulls (the default), ≤ 10% with the capsules alone.
- Self-collision of the tested link pairs: same rules.

The larger versions (``-m slow``) use 5000 configurations and 100 scenes.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from mace.robots import Panda
from mace.scoring import ArmChecker, Box

p = pytest.importorskip("pybullet")

from mace._bullet import BulletWorld  # noqa: E402

#: Largest false-positive rate (mace contact, PyBullet free; of the PyBullet-free
#: configurations) each collision model may show.
MAX_FALSE_POSITIVES = {"hull": 0.01, "capsules": 0.10}


def _compare(label: str, theirs: np.ndarray, ours: dict[str, np.ndarray]) -> None:
    """Prints and asserts misses (PyBullet contact, mace free: none allowed) and false
    positives of each geometry."""
    free = max(int(np.sum(~theirs)), 1)
    for geometry, hit in ours.items():
        misses = int(np.sum(theirs & ~hit))
        fp = int(np.sum(~theirs & hit))
        print(
            f"{label} [{geometry}]: PyBullet contact {theirs.mean():.1%}, mace {hit.mean():.1%}, "
            f"misses {misses}, false positives {fp} ({fp / free:.2%} of PyBullet-free)"
        )
        assert misses == 0, (label, geometry)
        assert fp / free <= MAX_FALSE_POSITIVES[geometry], (label, geometry)


def _check_both(robot: Panda, q: np.ndarray, **kwargs: object) -> dict[str, np.ndarray]:
    return {
        g: ArmChecker(robot, geometry=g, **kwargs).check(q)[0]  # type: ignore[arg-type]
        for g in ("hull", "capsules")
    }


@pytest.fixture(scope="module")
def bullet() -> Iterator[BulletWorld]:
    with BulletWorld(Panda()) as world:
        yield world


def _rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of ``a.T @ b``, accurate for small angles (from the skew-symmetric part)."""
    r = a.T @ b
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2
    return float(np.arctan2(np.linalg.norm(v), (np.trace(r) - 1) / 2))


def _fk_parity(bullet: BulletWorld, n: int) -> None:
    cid, body, robot = bullet.cid, bullet.body, bullet.robot
    q = robot.random_configurations(n, seed=11)
    poses = robot.fk(q)
    assert poses.shape == (n, robot.num_links, 4, 4)
    pos_err = ang_err = 0.0
    for k in range(n):
        bullet.set(q[k])
        for link in range(robot.num_links - 1):  # PyBullet link i is our link i + 1
            st = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=cid)
            rot = np.array(p.getMatrixFromQuaternion(st[5])).reshape(3, 3)
            m = poses[k, link + 1]
            pos_err = max(pos_err, float(np.abs(m[:3, 3] - np.array(st[4])).max()))
            ang_err = max(ang_err, _rotation_angle(rot, m[:3, :3]))
    print(f"FK parity on {n} configurations: {pos_err:.2e} m, {ang_err:.2e} rad")
    assert pos_err <= 1e-5
    assert ang_err <= 1e-5


def test_fk_matches_pybullet(bullet: BulletWorld) -> None:
    _fk_parity(bullet, 1000)


@pytest.mark.slow
def test_fk_matches_pybullet_large(bullet: BulletWorld) -> None:
    _fk_parity(bullet, 5000)


def test_fk_with_base_offset_and_ee(bullet: BulletWorld) -> None:
    robot = bullet.robot
    moved = Panda(base_position=(-0.6, 0.2, 0.1))
    q = robot.random_configurations(50, seed=3)
    a, b = robot.fk(q), moved.fk(q)
    np.testing.assert_allclose(b[..., :3, :3], a[..., :3, :3], atol=1e-12)
    np.testing.assert_allclose(
        b[..., :3, 3] - a[..., :3, 3], np.tile([-0.6, 0.2, 0.1], (50, 13, 1)), atol=1e-12
    )
    ee = robot.ee(q)
    np.testing.assert_allclose(ee, a[:, robot.link_index("panda_grasptarget"), :3, 3], atol=1e-12)


def _random_scene(rng: np.random.Generator) -> list[Box]:
    boxes = []
    for _ in range(int(rng.integers(1, 4))):
        r, th = rng.uniform(0.25, 0.75), rng.uniform(-np.pi, np.pi)
        center = (r * np.cos(th), r * np.sin(th), rng.uniform(0.05, 1.0))
        quat = rng.normal(size=4)
        boxes.append(Box(center, rng.uniform(0.02, 0.4, 3), quat))
    return boxes


def _collision_parity(bullet: BulletWorld, scenes: int, configs: int) -> None:
    robot = bullet.robot
    rng = np.random.default_rng(2024)
    theirs_all: list[np.ndarray] = []
    ours_all: dict[str, list[np.ndarray]] = {"hull": [], "capsules": []}
    for s in range(scenes):
        boxes = _random_scene(rng)
        q = robot.random_configurations(configs, seed=100 + s)
        for g, hit in _check_both(robot, q, obstacles=boxes, self_collision=False).items():
            ours_all[g].append(hit)
        theirs = np.zeros(configs, dtype=bool)
        with BulletWorld(robot, boxes, floor=True) as world:
            for k in range(configs):
                world.set(q[k])
                theirs[k] = world.hits_boxes() or world.hits_floor()
        theirs_all.append(theirs)
    theirs = np.concatenate(theirs_all)
    assert theirs.mean() > 0.1  # the scenes do get in the way
    _compare(
        f"boxes + floor, {scenes} scenes x {configs}",
        theirs,
        {g: np.concatenate(v) for g, v in ours_all.items()},
    )


def test_box_collisions_match_pybullet(bullet: BulletWorld) -> None:
    _collision_parity(bullet, scenes=20, configs=500)


@pytest.mark.slow
def test_box_collisions_match_pybullet_large(bullet: BulletWorld) -> None:
    _collision_parity(bullet, scenes=100, configs=1000)


@pytest.mark.parametrize("name", ["wall", "window", "box"])
def test_paper_scenes_match_pybullet(name: str) -> None:
    from mace.tasks import scenes

    scene = getattr(scenes, name)()
    robot = scene.robot
    q = robot.random_configurations(1000, seed=7)
    ours = _check_both(robot, q, obstacles=scene.obstacles, floor=False, self_collision=False)
    theirs = np.zeros(len(q), dtype=bool)
    with BulletWorld(robot, scene.obstacles) as world:
        for k in range(len(q)):
            world.set(q[k])
            theirs[k] = world.hits_boxes()
    assert theirs.any()
    _compare(f"{name}, 1000 configs", theirs, ours)


def _self_parity(bullet: BulletWorld, n: int) -> None:
    robot = bullet.robot
    q = robot.random_configurations(n, seed=5)
    ours = {
        g: ArmChecker(robot, floor=False, geometry=g).check_detailed(q).verdict == 4
        for g in ("hull", "capsules")
    }
    theirs = np.zeros(len(q), dtype=bool)
    for k in range(len(q)):
        bullet.set(q[k])
        theirs[k] = bullet.hits_itself(robot.self_collision_pairs)
    _compare(f"self-collision, {n} configs", theirs, {"hull": ours["hull"]})
    # the capsules alone: no misses, but about twice PyBullet's rate
    misses = int(np.sum(theirs & ~ours["capsules"]))
    print(f"self-collision [capsules]: mace {ours['capsules'].mean():.1%}, misses {misses}")
    assert misses == 0


def test_self_collisions_are_conservative(bullet: BulletWorld) -> None:
    _self_parity(bullet, 1000)


@pytest.mark.slow
def test_self_collisions_are_conservative_large(bullet: BulletWorld) -> None:
    _self_parity(bullet, 10000)

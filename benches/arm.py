"""Side-by-side timings of mace's arm collision checker against PyBullet.

Scene: the paper's wall (two boxes) plus the floor, Panda base at (−0.6, 0, 0); uniform
random configurations within the joint limits. Contenders, on the same configurations:

- mace ``ArmChecker.check`` (FK + floor + boxes, self-collision on and off), whole batch in
  one call;
- PyBullet (DIRECT mode, the real convex-hull meshes): ``resetJointState`` × 9 and
  ``getClosestPoints(distance=0)`` against each box and the floor per configuration —
  obstacles only, no self-collision pairs (which would cost ~40 more queries each);
- mace forward kinematics alone (end-effector positions), for scale.

Run: ``python benches/arm.py`` (``--quick`` for a smaller batch). Reports configurations
per second, µs per configuration, the ratio to PyBullet, and how often the two agree.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np

import mace
from mace.scoring import ArmChecker
from mace.tasks import scenes


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """Best wall time of ``repeat`` runs after one warm-up."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def pybullet_check(
    robot: mace.robots.Panda, obstacles: list, q: np.ndarray
) -> tuple[float, np.ndarray]:
    """Per-configuration PyBullet checks; returns (seconds, collides)."""
    import pybullet as p

    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(
            str(robot.urdf_path),
            basePosition=robot.base_position,
            useFixedBase=True,
            physicsClientId=cid,
        )
        bodies = []
        for b in obstacles:
            shape = p.createCollisionShape(
                p.GEOM_BOX, halfExtents=list(b.half_size), physicsClientId=cid
            )
            bodies.append(
                p.createMultiBody(
                    0,
                    shape,
                    basePosition=b.center,
                    baseOrientation=b.quat_xyzw,
                    physicsClientId=cid,
                )
            )
        fshape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[3, 3, 0.5], physicsClientId=cid)
        floor = p.createMultiBody(0, fshape, basePosition=[0, 0, -0.5], physicsClientId=cid)
        out = np.zeros(len(q), dtype=bool)
        t0 = time.perf_counter()
        for k in range(len(q)):
            for j in range(7):
                p.resetJointState(body, j, float(q[k, j]), physicsClientId=cid)
            for j in (9, 10):
                p.resetJointState(body, j, robot.finger_opening, physicsClientId=cid)
            hit = False
            for o in bodies:
                if p.getClosestPoints(body, o, 0.0, physicsClientId=cid):
                    hit = True
                    break
            if not hit:
                pts = p.getClosestPoints(body, floor, 0.0, physicsClientId=cid)
                hit = any(pt[3] != -1 for pt in pts)
            out[k] = hit
        return time.perf_counter() - t0, out
    finally:
        p.disconnect(cid)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="100k configurations instead of 1M")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pybullet", type=int, default=2000, help="configurations PyBullet checks")
    args = ap.parse_args()
    n = 100_000 if args.quick else 1_000_000
    scene = scenes.wall()
    robot = scene.robot
    q = robot.random_configurations(n, seed=0)
    print(
        f"mace {mace.__version__}: {mace._core.num_threads()} threads, {os.cpu_count()} CPUs; "
        f"{n} configurations, wall scene ({len(scene.obstacles)} boxes) + floor"
    )
    rows: list[tuple[str, float]] = []
    chk_self = ArmChecker(robot, scene.obstacles, floor=True, self_collision=True)
    chk_noself = ArmChecker(robot, scene.obstacles, floor=True, self_collision=False)
    t = best_of(lambda: chk_self.check(q), args.repeat)
    rows.append(("mace ArmChecker.check (self-collision on)", t / n))
    t = best_of(lambda: chk_noself.check(q), args.repeat)
    rows.append(("mace ArmChecker.check (self-collision off)", t / n))
    t = best_of(lambda: robot.ee(q), args.repeat)
    rows.append(("mace Panda.ee (FK only)", t / n))
    m = min(args.pybullet, n)
    t_pb, pb = pybullet_check(robot, scene.obstacles, q[:m])
    rows.append((f"PyBullet getClosestPoints (obstacles + floor, {m} configs)", t_pb / m))
    pb_per = t_pb / m
    print(f"\n{'contender':62s} {'configs/s':>12s} {'µs/config':>10s} {'PyBullet/x':>11s}")
    for name, per in rows:
        print(f"{name:62s} {1 / per:12.3g} {per * 1e6:10.3f} {pb_per / per:10.1f}x")
    ours, _ = chk_noself.check(q[:m])
    misses = int(np.sum(pb & ~ours))
    fp = np.sum(ours & ~pb) / max(np.sum(~pb), 1)
    print(
        f"\nagreement on {m} configurations (obstacles + floor): PyBullet contact "
        f"{pb.mean():.1%}, mace {ours.mean():.1%}; PyBullet contact but mace free: {misses}; "
        f"mace contact but PyBullet free: {fp:.1%} of PyBullet-free"
    )


if __name__ == "__main__":
    main()

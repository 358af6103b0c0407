"""Is the wall scene's target reachable without collision? Full-pose IK into its pocket.

``scripts/reach_feasibility.py`` solves position-only IK from random starts; this script
aims at the pocket between the wall's block and plate instead: PyBullet's
``calculateInverseKinematics`` with the hand's approach axis pointing down, tilted 0-90° in
10° steps towards 8 azimuths and spun about its axis in 15° steps, 2 random rest poses each
(1920 solves). Every solution within 2 mm of the target and within the joint limits is
checked with mace's ``ArmChecker`` (hull geometry, floor and self-collision on).

Run from the repository root: ``python scripts/wall_pose_feasibility.py`` (needs scipy).
Measured: 449 solutions reach the target within the limits; all 449 hit the block or plate.
"""

from __future__ import annotations

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from mace._bullet import BulletWorld
from mace.scoring import ArmChecker
from mace.tasks import scenes


def main() -> None:
    sc = scenes.wall()
    robot = sc.robot
    checker = ArmChecker(robot, sc.obstacles, floor=True, self_collision=True)
    world = BulletWorld(robot)
    cid, body = world.cid, world.body
    ee_link = robot.link_index("panda_grasptarget") - 1  # PyBullet link i is our link i + 1
    lo, hi = robot.lower, robot.upper
    rng = np.random.default_rng(0)
    sols = []
    for tilt in range(0, 91, 10):
        for spin in range(0, 180, 15):
            for az in range(0, 360, 45):
                t, a = np.radians(tilt), np.radians(az)
                approach = [np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), -np.cos(t)]
                rot = Rotation.align_vectors([approach], [[0.0, 0.0, 1.0]])[0]
                orn = (rot * Rotation.from_euler("z", spin, degrees=True)).as_quat()
                for _ in range(2):
                    q0 = rng.uniform(lo, hi)
                    world.set(q0)
                    q = p.calculateInverseKinematics(
                        body,
                        ee_link,
                        list(sc.target),
                        list(orn),
                        lowerLimits=list(lo),
                        upperLimits=list(hi),
                        jointRanges=list(hi - lo),
                        restPoses=list(q0),
                        maxNumIterations=300,
                        residualThreshold=1e-6,
                        physicsClientId=cid,
                    )
                    sols.append(np.array(q[:7]))
    world.close()
    qs = np.array(sols)
    collides, ee = checker.check(qs)
    d = np.linalg.norm(ee - sc.target, axis=1)
    inside = np.all((qs >= lo) & (qs <= hi), axis=1)
    reach = (d < 2e-3) & inside
    verdicts = np.bincount(checker.check_detailed(qs[reach]).verdict, minlength=5)
    print(f"{len(qs)} solves; {int(reach.sum())} reach the target within 2 mm inside the limits")
    print(
        f"  of those: free {verdicts[0]}, floor {verdicts[2]}, obstacles {verdicts[3]}, "
        f"self {verdicts[4]}"
    )
    free = ~collides
    if free.any():
        print(f"closest collision-free end point: {d[free].min():.4f} m")


if __name__ == "__main__":
    main()

"""Are the IK scenes' targets reachable collision-free — per PyBullet's real meshes, and per
mace's capsules? Solves ee(q) = target with damped least squares from 4000 random starts,
keeps the end points within 1 mm, and checks each against the obstacles with PyBullet
(``getClosestPoints``, the URDF's convex-hull meshes) and with mace's ArmChecker (capsules,
plus self-collision and the floor).

Run from the repository root: ``python scripts/reach_feasibility.py``. Measured
2026-12-14: wall 3607 reach, 0 free per PyBullet, 0 per mace; open box 3475 reach, 21 free per
PyBullet, 0 per mace; window 3629 reach, 307 free per PyBullet, 112 per mace.
"""

import sys

import numpy as np
import pybullet as p

from mace.baselines import damped_least_squares
from mace.scoring import ArmChecker
from mace.tasks import scenes

sys.path.insert(0, "tests")
from test_arm_parity import _set  # noqa: E402

cid = p.connect(p.DIRECT)
for name in ("wall", "open_box", "window"):
    scene = getattr(scenes, name)()
    robot = scene.robot
    q0 = robot.random_configurations(4000, seed=1)
    q, dist = damped_least_squares(robot, scene.target, q0, tol=1e-3)
    ok = dist <= 1e-3
    qs = q[ok]
    ours, _ = ArmChecker(robot, scene.obstacles, floor=True, self_collision=True).check(qs)
    body = p.loadURDF(
        str(robot.urdf_path),
        basePosition=robot.base_position,
        useFixedBase=True,
        physicsClientId=cid,
    )
    bodies = []
    for b in scene.obstacles:
        sh = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(b.half_size), physicsClientId=cid)
        bodies.append(
            p.createMultiBody(
                0, sh, basePosition=b.center, baseOrientation=b.quat_xyzw, physicsClientId=cid
            )
        )
    theirs = np.zeros(len(qs), bool)
    for k in range(len(qs)):
        _set(cid, body, qs[k], robot.finger_opening)
        theirs[k] = any(p.getClosestPoints(body, o, 0.0, physicsClientId=cid) for o in bodies)
    for o in [*bodies, body]:
        p.removeBody(o, physicsClientId=cid)
    print(
        f"{name}: {ok.sum()}/4000 starts reach 1 mm; obstacle-free per PyBullet meshes "
        f"{(~theirs).sum()}, per mace (incl. self/floor) {(~ours).sum()}; "
        f"PyBullet-free but mace-collides {(~theirs & ours).sum()}"
    )

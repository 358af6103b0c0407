"""Are the IK scenes' targets reachable collision-free — per PyBullet's real meshes, per
mace's capsules and per mace's convex hulls? Solves ee(q) = target with damped least
squares from 4000 random starts, keeps the end points within 1 mm, and checks each with
PyBullet (``getClosestPoints``, the URDF's convex-hull meshes) and with mace's ArmChecker
(``geometry="capsules"`` and ``geometry="hull"``): against the obstacles alone, and against
everything (obstacles, the floor, self-collision).

Run from the repository root: ``python scripts/reach_feasibility.py``. Measured (free
end points, obstacles only / everything): wall 3607 reach, free per PyBullet 0 / 0, per
mace capsules 0 / 0, per mace hulls 0 / 0; open box 3475 reach, PyBullet 21 / 17, capsules
0 / 0, hulls 21 / 17; window 3629 reach, PyBullet 307 / 287, capsules 155 / 112, hulls
305 / 285. No end point PyBullet finds in contact is free per either mace model.
"""

import numpy as np
import pybullet as p

from mace._bullet import BulletWorld
from mace.baselines import damped_least_squares
from mace.scoring import ArmChecker
from mace.tasks import scenes

GEOMETRIES = ("capsules", "hull")

cid = p.connect(p.DIRECT)
for name in ("wall", "box", "window"):
    scene = getattr(scenes, name)()
    robot = scene.robot
    q0 = robot.random_configurations(4000, seed=1)
    q, dist = damped_least_squares(robot, scene.target, q0, tol=1e-3)
    ok = dist <= 1e-3
    qs = q[ok]
    ours = {
        (g, full): ArmChecker(
            robot, scene.obstacles, floor=full, self_collision=full, geometry=g
        ).check(qs)[0]
        for g in GEOMETRIES
        for full in (False, True)
    }
    obstacles = np.zeros(len(qs), bool)
    everything = np.zeros(len(qs), bool)
    with BulletWorld(robot, scene.obstacles, floor=True, cid=cid) as world:
        for k in range(len(qs)):
            world.set(qs[k])
            obstacles[k] = world.hits_boxes()
            everything[k] = (
                obstacles[k] or world.hits_floor() or world.hits_itself(robot.self_collision_pairs)
            )
    theirs = {False: obstacles, True: everything}
    counts = ", ".join(
        f"{g} {(~ours[g, False]).sum()} / {(~ours[g, True]).sum()}" for g in GEOMETRIES
    )
    misses = sum(int(np.sum(theirs[full] & ~ours[g, full])) for g in GEOMETRIES for full in theirs)
    print(
        f"{name}: {ok.sum()}/4000 starts reach 1 mm; free (obstacles only / everything) per "
        f"PyBullet {(~obstacles).sum()} / {(~everything).sum()}, per mace {counts}; "
        f"PyBullet contact but mace free: {misses}"
    )

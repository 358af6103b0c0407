"""The wall scene's feasible target: the candidate nearest to the reference target at which
at least 1 % of the damped-least-squares solutions are collision-free per PyBullet.

``scripts/reach_feasibility.py`` shows that the wall's reference target
``scenes.wall(target="reference").target`` = (−0.17, 0, 0.56) has no collision-free
solution (3607 DLS end points within 1 mm, all in contact per PyBullet). This script moves
the target, keeping the obstacles, until one has.

The rule:

* Candidates: the points of a 5 mm grid (``--step``) in the plane y = 0 through the
  reference target, visited outward by their distance from it, one distance shell at a
  time, up to ``--max-radius``. Why only y = 0: it is the scene's plane of symmetry (the
  robot's base and both boxes are centred on it) and the boxes run ±0.4 m along y, so an
  offset along y changes no clearance between the target and the obstacles, only the
  distance to it.
* At each candidate: ``mace.baselines.damped_least_squares`` (mace's own kinematics, its
  default damping, 200 iterations) from ``--starts`` uniform random configurations (the same
  starts at every candidate, ``--seed``), more batches of starts added until at least
  ``--min-solutions`` (1000) end points lie within 1 mm of the candidate (at most 4
  batches); those end points are "the solutions".
* Each solution is checked with PyBullet (:class:`mace._bullet.BulletWorld`, the URDF's
  convex-hull meshes, the reference the project does not control): collision-free means no
  contact with the boxes, the floor, or itself (the Panda's 39 self-collision pairs), the
  same three things the reach task scores. Also reported: free against the boxes alone, and
  mace's own verdict (``ArmChecker(..., geometry="hull")``, floor and self-collision on) on
  the same solutions, with the number PyBullet finds in contact that mace calls free.
* Accepted: the first shell holding a candidate with ≥ ``--min-solutions`` solutions of
  which ≥ 1 % (``--threshold``) are collision-free per PyBullet; within the shell, the
  candidate with the largest such fraction (then the lowest z, then the lowest x).

Run from the repository root: ``python scripts/wall_target_search.py`` (7 min with the
host's load average at 6–7 on the 2 shared cores, 4 min of CPU; ``--workers 2`` runs a
shell's candidates in two processes, with the same results). Prints every candidate tried
and the accepted one. ``--above-plate`` restricts the candidates to the pocket the reference
target sits in (above the plate's top face, z ≥ 0.505 m, on the plate's side of the block's
face, x ≥ −0.195 m).

Measured: accepted (−0.17, 0, 0.48), 80 mm straight down (1.5 cm under the plate): 17 of
1024 solutions free per PyBullet (1.66 %), the same 17 per mace's hulls; the 796 nearer
candidates reach at most 0.68 %; over all 797, PyBullet 154 free, mace 149, and none in
contact per PyBullet is free per mace. ``--above-plate --step 0.01`` (304 candidates,
2.5 min): (−0.03, 0, 0.61), 149 mm away, 12 of 1118 free (1.07 %) per PyBullet and per mace.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import time

import numpy as np

from mace._bullet import BulletWorld
from mace.baselines import damped_least_squares
from mace.scoring import ArmChecker
from mace.tasks import scenes

TOL = 1e-3  # a solution: an end point within 1 mm of the candidate
PLATE_TOP = 0.505  # the wall's plate: z in [0.495, 0.505]
BLOCK_FACE = -0.195  # the wall's block: x in [-0.305, -0.195]


def shells(step: float, max_radius: float, above_plate: bool, reference: np.ndarray):
    """The grid offsets (dx, dz) in units of ``step``, grouped by distance, nearest first."""
    n = int(math.floor(max_radius / step))
    by_r2: dict[int, list[tuple[int, int]]] = {}
    for i in range(-n, n + 1):
        for k in range(-n, n + 1):
            r2 = i * i + k * k
            if r2 * step * step > max_radius**2 + 1e-12:
                continue
            if above_plate and (
                reference[2] + k * step < PLATE_TOP or reference[0] + i * step < BLOCK_FACE
            ):
                continue
            by_r2.setdefault(r2, []).append((i, k))
    for r2 in sorted(by_r2):
        yield math.sqrt(r2) * step, sorted(by_r2[r2], key=lambda ik: (ik[1], ik[0]))


def solutions(robot, target, starts: int, seed: int, minimum: int) -> np.ndarray:
    """DLS end points within ``TOL`` of ``target`` from batches of random starts."""
    found = []
    total = 0
    for b in range(4):
        q0 = robot.random_configurations(starts, seed=seed + b)
        q, dist = damped_least_squares(robot, target, q0, tol=TOL)
        found.append(q[dist <= TOL])
        total += int((dist <= TOL).sum())
        if total >= minimum:
            break
    return np.concatenate(found)


def bullet_verdicts(world: BulletWorld, robot, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per solution: free of the boxes; free of everything (boxes, floor, itself)."""
    boxes = np.zeros(len(qs), bool)
    everything = np.zeros(len(qs), bool)
    pairs = robot.self_collision_pairs
    for k, q in enumerate(qs):
        world.set(q)
        if world.hits_boxes():
            continue
        boxes[k] = True
        everything[k] = not (world.hits_floor() or world.hits_itself(pairs))
    return boxes, everything


_STATE: dict = {}


def _init(starts: int, seed: int, minimum: int) -> None:
    """Per process: the reference scene, a PyBullet world and mace's checker."""
    sc = scenes.wall(target="reference")
    _STATE.update(
        robot=sc.robot,
        world=BulletWorld(sc.robot, sc.obstacles, floor=True),
        checker=ArmChecker(
            sc.robot, sc.obstacles, floor=True, self_collision=True, geometry="hull"
        ),
        starts=starts,
        seed=seed,
        minimum=minimum,
    )


def measure(target: np.ndarray) -> tuple[int, int, int, int, int]:
    """At ``target``: solutions, free per PyBullet (everything), free of the boxes per
    PyBullet, free per mace's hulls, and free per mace but in contact per PyBullet."""
    st = _STATE
    qs = solutions(st["robot"], target, st["starts"], st["seed"], st["minimum"])
    boxes, free = bullet_verdicts(st["world"], st["robot"], qs)
    ours = ~np.asarray(st["checker"].check(qs)[0]) if len(qs) else np.zeros(0, bool)
    return len(qs), int(free.sum()), int(boxes.sum()), int(ours.sum()), int(np.sum(ours & ~free))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--step", type=float, default=0.005, help="grid step, m (default 0.005)")
    ap.add_argument("--max-radius", type=float, default=0.2, help="m (default 0.2)")
    ap.add_argument("--starts", type=int, default=1200, help="random starts a batch (1200)")
    ap.add_argument("--min-solutions", type=int, default=1000, help="(default 1000)")
    ap.add_argument("--threshold", type=float, default=0.01, help="free fraction (0.01)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the starts (default 1)")
    ap.add_argument("--above-plate", action="store_true", help="only the reference's pocket")
    ap.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    args = ap.parse_args()

    reference = np.asarray(scenes.wall(target="reference").target)
    init = (args.starts, args.seed, args.min_solutions)
    pool = mp.Pool(args.workers, _init, init) if args.workers > 1 else None
    if pool is None:
        _init(*init)
    run = pool.map if pool is not None else lambda f, xs: list(map(f, xs))
    print(
        f"reference target {tuple(reference.tolist())}; grid {args.step * 1000:g} mm in y = 0"
        f"{', above the plate' if args.above_plate else ''}; >= {args.min_solutions} "
        f"solutions within {TOL * 1000:g} mm, >= {args.threshold:.0%} free per PyBullet"
    )
    print(
        f"{'dist mm':>7} {'dx mm':>6} {'dz mm':>6} {'x':>7} {'y':>6} {'z':>6} {'sols':>5} "
        f"{'PyB free':>8} {'PyB %':>6} {'boxes':>5} {'mace':>5} {'mace %':>6} {'miss':>4}"
    )
    t0 = time.perf_counter()
    tried = 0
    best = None
    for r, cells in shells(args.step, args.max_radius, args.above_plate, reference):
        targets = [reference + np.array([i * args.step, 0.0, k * args.step]) for i, k in cells]
        passing = []
        for (i, k), target, (n, nfree, nboxes, nours, miss) in zip(
            cells, targets, run(measure, targets), strict=True
        ):
            frac = nfree / n if n else 0.0
            tried += 1
            print(
                f"{r * 1000:7.1f} {i * args.step * 1000:6.0f} {k * args.step * 1000:6.0f} "
                f"{target[0]:7.3f} {target[1]:6.3f} {target[2]:6.3f} {n:5d} {nfree:8d} "
                f"{100 * frac:6.2f} {nboxes:5d} {nours:5d} {100 * nours / max(n, 1):6.2f} "
                f"{miss:4d}",
                flush=True,
            )
            if n >= args.min_solutions and frac >= args.threshold:
                passing.append((frac, k, i, target, n, nfree, nours))
        if passing:
            best = max(passing, key=lambda c: (c[0], -c[1], -c[2]))
            break
    if pool is not None:
        pool.close()
    dt = time.perf_counter() - t0
    if best is None:
        print(
            f"no candidate within {args.max_radius * 1000:g} mm passes ({tried} tried, {dt:.0f} s)"
        )
        return
    frac, k, i, target, n, nfree, nours = best
    dist = float(np.linalg.norm(target - reference))
    print(
        f"accepted: target ({target[0]:.3f}, {target[1]:.3f}, {target[2]:.3f}), "
        f"{dist * 1000:.1f} mm from the reference (dx {i * args.step * 1000:+.0f} mm, "
        f"dz {k * args.step * 1000:+.0f} mm); {nfree}/{n} = {100 * frac:.2f} % free per "
        f"PyBullet, {nours}/{n} = {100 * nours / n:.2f} % per mace's hulls; "
        f"{tried} candidates in {dt:.0f} s"
    )


if __name__ == "__main__":
    main()

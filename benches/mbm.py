"""MotionBenchMaker, the Panda's 7 scenarios: reach each problem's goal hand pose among its
obstacles, five methods side by side in one run.

Run from the repository root::

    python benches/mbm.py                          # all 700 problems (long: see docs/arm.md)
    python benches/mbm.py --per-scenario 10        # the first 10 of each scenario
    python benches/mbm.py --tiny --per-scenario 2  # the CI test's size

The problems are fetched from the package index at run time (``mace.tasks.mbm``; never
shipped). Per problem the target is the hand pose (``panda_grasptarget``) of the request's goal
configuration; the robot is the benchmark's own (``mbm.vamp_panda``: VAMP's Panda, fingers
fixed 6.5 cm out, its SRDF's self-collision pairs); success is a configuration within its
joint limits, collision-free per PyBullet (the scene's boxes and cylinders, and
self-collision over the SRDF's pairs), within 1 mm and 1° of that pose.

Methods (``--methods``, default all). Every refinement is pose DLS (1 mm, 1°) from
``--starts`` starts at a time — collision-free samples, one per joint-space cluster first —
repeated on the next starts (and a new draw) until a success or ``--budget`` seconds:

- ``mace``: the ``panda-pose`` prior conditioned on the target, tuned per problem (MACE,
  ``--steps`` …; all problems through ``mace.tune_many``, ``--executor serial|ray``), then
  refinement from ``--draws`` of its samples and, alternating with them, as many of the
  untuned prior's (a defensive mixture). Time: tuning + drawing + refinement.
- ``mace-tuned``: the same tuned models, refinement from their own samples only.
- ``prior``: the amortised ``panda-pose`` prior alone (no tuning): refinement from
  ``--draws`` of its samples.
- ``subset``: subset simulation from the prior to the level exp(−0.02) (the pose score of
  ``‖Δp‖ + 0.1 m/rad · θ ≤ 2 cm``); refinement from its population. For solution sets.
- ``dls``: damped least squares from random starts + mace's collision check, ``--starts`` at a
  time until a success or ``--budget`` seconds.
- ``pybullet``: ``p.calculateInverseKinematics`` (with the target orientation) from a random
  start, called again from its answer up to ``--pybullet-rounds`` times (PyBullet's "accurate
  IK" loop), answers outside the joint limits refused, + mace's collision check; one start
  at a time until a success or ``--budget`` seconds: the peer a user already has.

Reported per scenario and method: success (the PyBullet-checked answer within 1 mm and 1°),
median and 95th-percentile time per problem, and distinct solutions per problem (successful
configurations' joint-space clusters of radius 0.5 rad, ``mace.domains.reach.clusters``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p
import torch

import mace
from mace import baselines, priors
from mace._bullet import BulletWorld
from mace._machine import machine_line
from mace.collision import Box, Cylinder, Sphere
from mace.domains.reach.domain import _cluster_leaders, clusters
from mace.schedule import Schedule
from mace.tasks import ReachTask, mbm

METHODS = ("mace", "mace-tuned", "prior", "subset", "dls", "pybullet")
TOL, ANGLE_TOL = 1e-3, math.radians(1.0)
#: subset simulation's level: exp(−(‖Δp‖ + ρθ)) ≥ exp(−0.02)
LEVEL = math.exp(-0.02)


class Reference:
    """PyBullet's verdict on answers: the problem's boxes and cylinders (and spheres) as
    PyBullet shapes, the arm's self-collision pairs as mace checks them. The robot is loaded
    once (its visual meshes are large); each problem's obstacles are added and removed."""

    def __init__(self, cid: int, robot: Any) -> None:
        self.cid = cid
        self.world = BulletWorld(robot, (), cid=cid)

    def free(self, problem: mbm.Problem, qs: list[np.ndarray | None]) -> list[bool]:
        """Per configuration of ``qs`` (``None``: no answer, not free), whether PyBullet finds
        it free of the scene's obstacles and of self-collision."""
        scene, w = problem.scene, self.world
        # the problems share one robot object: compare descriptions only when they do not
        if scene.robot is not w.robot and scene.robot.describe() != w.robot.describe():
            raise ValueError(f"{problem.name}: the reference holds another robot")
        shapes = [self._body(o) for o in scene.obstacles]
        w.boxes[:] = [b for b, _ in shapes]
        out = []
        for q in qs:
            if q is None:
                out.append(False)
                continue
            w.set(q)
            out.append(not (w.hits_boxes() or w.hits_itself(scene.robot.self_collision_pairs)))
        for body, shape in shapes:
            p.removeBody(body, physicsClientId=self.cid)
            p.removeCollisionShape(shape, physicsClientId=self.cid)
        w.boxes.clear()
        return out

    def _body(self, o: Any) -> tuple[int, int]:
        pos, quat = list(o.center), list(getattr(o, "quat_xyzw", (0.0, 0.0, 0.0, 1.0)))
        if isinstance(o, Box):
            shape = p.createCollisionShape(
                p.GEOM_BOX, halfExtents=list(o.half_size), physicsClientId=self.cid
            )
        elif isinstance(o, Cylinder):
            shape = p.createCollisionShape(
                p.GEOM_CYLINDER, radius=o.radius, height=o.length, physicsClientId=self.cid
            )
        elif isinstance(o, Sphere):
            shape = p.createCollisionShape(p.GEOM_SPHERE, radius=o.radius, physicsClientId=self.cid)
        else:
            raise TypeError(f"no PyBullet shape for {type(o).__name__}")
        body = p.createMultiBody(
            0, shape, basePosition=pos, baseOrientation=quat, physicsClientId=self.cid
        )
        return body, shape


def _refine(task: ReachTask, starts: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """Pose DLS from every start at once; the first successful end point (per mace's
    checker) and all the successful ones."""
    q, _, _ = baselines.damped_least_squares(
        task.robot, task.target, starts, orientation=task.orientation, tol=TOL, angle_tol=ANGLE_TOL
    )
    ok = task.success(q)
    sols = q[ok]
    return (sols[0] if len(sols) else None), sols


def _ranked_starts(task: ReachTask, q: np.ndarray) -> np.ndarray:
    """The collision-free configurations of ``q`` as refinement starts, in order: the
    best-scoring one of each joint-space cluster (radius 0.5 rad) in score order, then the
    others in score order — diverse starts first, so one colliding basin cannot take every
    start of a batch."""
    s = task.score(q).double().numpy()
    order = np.argsort(-s)
    order = order[s[order] > 0]
    if len(order) == 0:
        return q[:0]
    ranked = q[order]
    leaders = np.asarray(_cluster_leaders(ranked), dtype=np.int64)
    rest = np.ones(len(ranked), dtype=bool)
    rest[leaders] = False
    return ranked[np.concatenate([leaders, np.flatnonzero(rest)])]


def _alternate(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rows of ``a`` and ``b`` taken in turn (``a[0], b[0], a[1], …``), then the rest."""
    n = min(len(a), len(b))
    both = np.stack([a[:n], b[:n]], axis=1).reshape(2 * n, -1)
    return np.concatenate([both, a[n:], b[n:]])


def _draw(model: Any, n: int, seed: int) -> np.ndarray:
    gen = torch.Generator().manual_seed(seed)
    with torch.inference_mode():
        return model.sample(n, generator=gen).double().numpy()


def _answer(answer: Any, sols: np.ndarray, t: float) -> dict[str, Any]:
    return {"answer": answer, "solutions": sols, "time_s": t}


def run_prior(
    model: Any, task: ReachTask, args: Any, seed: int, defensive: Any = None
) -> dict[str, Any]:
    """``--draws`` samples of ``model`` (and, with ``defensive``, as many of that model: a
    defensive mixture); their collision-free cluster leaders refined ``--starts`` at a time
    (then the other free samples, then a new draw) until a success or ``--budget`` seconds."""
    t0 = time.perf_counter()
    found: list[np.ndarray] = []
    for draw in range(64):
        starts = _ranked_starts(task, _draw(model, args.draws, seed + 7919 * draw))
        if defensive is not None:  # alternate: half of every batch from each model
            other = _ranked_starts(task, _draw(defensive, args.draws, seed + 7919 * draw + 1))
            starts = _alternate(starts, other)
        if _refine_batches(task, starts, args, t0, found):
            break
    sols = np.array(found).reshape(-1, task.robot.dof)
    return _answer(sols[0] if len(sols) else None, sols, time.perf_counter() - t0)


def _refine_batches(
    task: ReachTask, starts: np.ndarray, args: Any, t0: float, found: list[np.ndarray]
) -> bool:
    """Refine ``starts`` ``--starts`` at a time, adding the successes to ``found``, until a
    success (unless ``--all-solutions``) or ``--budget`` seconds after ``t0``: whether
    to stop."""
    for b in range(0, len(starts), args.starts):
        _, sols = _refine(task, starts[b : b + args.starts])
        found.extend(sols)
        if (found and not args.all_solutions) or time.perf_counter() - t0 >= args.budget:
            return True
    return False


def run_dls(task: ReachTask, args: Any, seed: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    while not found or args.all_solutions:
        starts = rng.uniform(task.robot.lower, task.robot.upper, (args.starts, task.robot.dof))
        _, sols = _refine(task, starts)
        found.extend(sols)
        if time.perf_counter() - t0 >= args.budget:
            break
    sols = np.array(found).reshape(-1, task.robot.dof)
    return _answer(sols[0] if len(sols) else None, sols, time.perf_counter() - t0)


def run_pybullet(task: ReachTask, args: Any, seed: int, cid: int) -> dict[str, Any]:
    robot = task.robot
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    found: list[np.ndarray] = []
    with BulletWorld(robot, (), cid=cid) as w:
        ee = robot.link_index(robot.ee_link) - 1
        lo, hi = robot.lower, robot.upper
        while not found or args.all_solutions:
            rest = rng.uniform(lo, hi)
            w.set(rest)
            # PyBullet's "accurate IK" loop: solve, move there, solve again from there. Its
            # null-space variant (lowerLimits/upperLimits/jointRanges/restPoses) converged to
            # 1 mm and 1 degree far less often here; out-of-limits answers are refused below.
            for _ in range(args.pybullet_rounds):
                sol = p.calculateInverseKinematics(
                    w.body,
                    ee,
                    list(task.target),
                    list(task.orientation),
                    maxNumIterations=100,
                    residualThreshold=1e-6,
                    physicsClientId=cid,
                )
                q = np.array(sol[: robot.dof])
                w.set(q)
                d, a = task.errors(q[None])
                if d[0] <= TOL and a[0] <= ANGLE_TOL:
                    break
            if task.success(q[None])[0]:
                found.append(q)
            if time.perf_counter() - t0 >= args.budget:
                break
    sols = np.array(found).reshape(-1, robot.dof)
    return _answer(sols[0] if len(sols) else None, sols, time.perf_counter() - t0)


def _schedule(args: Any) -> Schedule:
    return Schedule(
        steps=args.steps,
        samples=args.samples,
        resample_every=4,
        quantile=1 / 16,
        lr=args.lr,
        level=LEVEL,
    )


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=list(mbm.SCENARIOS))
    ap.add_argument("--per-scenario", type=int, default=100)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--executor", default="serial", help="serial | ray (mace's tunings)")
    ap.add_argument("--prior", default="panda-pose", help="a shipped name or a prior file")
    ap.add_argument("--draws", type=int, default=1024, help="samples drawn per problem")
    ap.add_argument("--starts", type=int, default=16, help="DLS starts per refinement")
    ap.add_argument(
        "--budget", type=float, default=0.5, help="seconds for DLS, PyBullet, each refinement"
    )
    ap.add_argument("--steps", type=int, default=60, help="MACE steps per problem")
    ap.add_argument("--samples", type=int, default=256, help="MACE samples per draw")
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--chunk", type=int, default=50, help="MACE tunings per tune_many call")
    ap.add_argument("--subset-samples", type=int, default=512, help="subset population")
    ap.add_argument("--subset-simulations", type=int, default=16384, help="subset budget")
    ap.add_argument("--pybullet-rounds", type=int, default=10, help="IK calls per start")
    ap.add_argument("--all-solutions", action="store_true", help="solvers use their budget")
    ap.add_argument("--tiny", action="store_true", help="a tiny schedule (the CI test)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cache", default=None, help="cache folder (default ~/.cache/mace/...)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.tiny:
        args.steps, args.samples, args.draws = 4, 64, 128
        args.subset_samples, args.subset_simulations = 64, 1024
        args.budget = min(args.budget, 0.2)
    methods = [m for m in args.methods.split(",") if m]
    for m in methods:
        if m not in METHODS:
            ap.error(f"--methods: {m!r} is not one of {', '.join(METHODS)}")
    print(f"machine: {machine_line()}", flush=True)
    torch.set_num_threads(args.threads)
    problems = mbm.problems(args.scenarios, args.per_scenario, cache=args.cache)
    print(
        f"{len(problems)} problems; VAMP vs pybullet_data Panda FK: "
        f"{mbm.vamp_fk_agrees(args.cache):.1e} max difference",
        flush=True,
    )
    tasks = [ReachTask.from_scene(pr.scene) for pr in problems]
    goal_free = [
        bool(not t.check(pr.goal[None]).collides[0]) for t, pr in zip(tasks, problems, strict=True)
    ]

    def prior_for(pr: mbm.Problem) -> Any:
        return priors.load(
            args.prior,
            target=pr.scene.target,
            orientation=pr.scene.orientation,
            base_position=(0.0, 0.0, 0.0),
        )

    cid = p.connect(p.DIRECT)
    ref = Reference(cid, problems[0].scene.robot)
    goal_bullet: list[bool] = []
    out: dict[str, list[dict[str, Any]]] = {m: [] for m in methods}
    mace.tuning.warm_up()
    if {"mace", "mace-tuned"} & set(methods):
        # in chunks: a conditioned prior and its tuned copy hold ~20-35 MB per problem
        t0, chunk = time.perf_counter(), max(1, args.chunk)
        for c0 in range(0, len(problems), chunk):
            idx = range(c0, min(c0 + chunk, len(problems)))
            campaign = mace.tune_many(
                [prior_for(problems[i]) for i in idx],
                [tasks[i] for i in idx],
                seeds=list(idx),
                schedule=_schedule(args),
                executor=args.executor,
                progress=False,
            )
            for j, i in enumerate(idx):
                res = campaign[j]
                for m in [m for m in ("mace", "mace-tuned") if m in methods]:
                    defensive = prior_for(problems[i]) if m == "mace" else None
                    r = run_prior(res.model, tasks[i], args, seed=1000 + i, defensive=defensive)
                    r["time_s"] += res.timings["total"]
                    out[m].append(r)
                campaign[j] = None
            print(f"  mace: {idx.stop}/{len(problems)} problems tuned and refined", flush=True)
        print(f"mace: {len(problems)} problems in {time.perf_counter() - t0:.1f} s")
    for i, (pr, task) in enumerate(zip(problems, tasks, strict=True)):
        if "prior" in methods:
            out["prior"].append(run_prior(prior_for(pr), task, args, seed=i))
        if "subset" in methods:
            t0 = time.perf_counter()
            sched = Schedule(
                steps=1, samples=args.subset_samples, resample_every=1, quantile=0.1, lr=1e-4,
                level=LEVEL,
            )  # fmt: skip
            res = mace.tune(prior_for(pr), task, method="subset", schedule=sched, seed=i,
                            simulations=args.subset_simulations, progress=False)  # fmt: skip
            pop = np.asarray(res.population[0].detach().double()) if res.population else None
            found: list[np.ndarray] = []
            if pop is not None and len(pop):
                _refine_batches(task, _ranked_starts(task, pop), args, time.perf_counter(), found)
            sols = np.array(found).reshape(-1, task.robot.dof)
            answer = sols[0] if len(sols) else None
            out["subset"].append(_answer(answer, sols, time.perf_counter() - t0))
        if "dls" in methods:
            out["dls"].append(run_dls(task, args, seed=i))
        if "pybullet" in methods:
            out["pybullet"].append(run_pybullet(task, args, seed=i, cid=cid))
        if (i + 1) % 10 == 0:
            print(f"  {i + 1}/{len(problems)} problems", flush=True)
    # the reference verdict: PyBullet on every answer (and on the goal configurations)
    for i, pr in enumerate(problems):
        verdicts = ref.free(pr, [out[m][i]["answer"] for m in methods] + [pr.goal])
        for m, ok in zip(methods, verdicts, strict=False):
            r = out[m][i]
            r["success"] = ok
            r["clusters"] = clusters(r["solutions"]) if len(r["solutions"]) else 0
            r["solutions"] = None  # the configurations are not needed any more
        goal_bullet.append(verdicts[-1])
    p.disconnect(cid)
    table = _report(problems, methods, out, goal_free, goal_bullet)
    per_problem = [
        {
            "problem": pr.name,
            **{m: {k: out[m][i][k] for k in ("success", "time_s")} for m in methods},
        }
        for i, pr in enumerate(problems)
    ]
    summary = {
        "machine": machine_line(),
        "args": vars(args),
        "table": table,
        "problems": per_problem,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def _report(
    problems: list[mbm.Problem],
    methods: list[str],
    out: dict[str, list[dict[str, Any]]],
    goal_free: list[bool],
    goal_bullet: list[bool],
) -> dict[str, dict[str, dict[str, float]]]:
    table: dict[str, dict[str, dict[str, float]]] = {}
    scen = sorted({pr.scenario for pr in problems}, key=mbm.SCENARIOS.index)
    for s in [*scen, "all"]:
        idx = [i for i, pr in enumerate(problems) if s in ("all", pr.scenario)]
        table[s] = {}
        for m in methods:
            rows = [out[m][i] for i in idx]
            t = np.array([r["time_s"] for r in rows])
            table[s][m] = {
                "problems": len(rows),
                "success": float(np.mean([r["success"] for r in rows])),
                "median_s": float(np.median(t)),
                "p95_s": float(np.percentile(t, 95)),
                "solutions": float(np.mean([r["clusters"] for r in rows])),
            }
        table[s]["goal"] = {
            "free_mace": float(np.mean([goal_free[i] for i in idx])),
            "free_pybullet": float(np.mean([goal_bullet[i] for i in idx])),
        }
    print("\n| scenario | method | success | median s | p95 s | solutions |")
    print("|---|---|---|---|---|---|")
    for s, row in table.items():
        for m in methods:
            r = row[m]
            print(
                f"| {s} | {m} | {100 * r['success']:.1f}% | {r['median_s']:.3f} | "
                f"{r['p95_s']:.3f} | {r['solutions']:.1f} |"
            )
    print("\ngoal configurations collision-free (mace / PyBullet):")
    for s, row in table.items():
        g = row["goal"]
        print(f"  {s}: {100 * g['free_mace']:.0f}% / {100 * g['free_pybullet']:.0f}%")
    return table


if __name__ == "__main__":
    main(sys.argv[1:])

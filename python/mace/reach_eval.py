"""Evaluation and demo of the inverse-kinematics domain (``mace eval reach``,
``mace demo reach``): the paper's Table-2 protocol on the wall, window and box scenes.

Protocol (:func:`evaluate`, seed appendix B):

1. Tune the shipped ``panda-ik`` prior, conditioned on the scene's target, with the seed's
   schedule (:data:`SCHEDULES`): wall and window T=1500, N=64, K=4, Adam 2e-5, q=1/16;
   box T=500, N=4096, K=4, Adam 1e-4, q=1/128; the minibatch is B = N/2 (SPEC §1; the seed
   gives no other value), so the elites are 2 (wall, window) and 16 (box) per step.
2. From the prior and from the tuned model draw 20 batches of 4096 configurations, check
   each batch for collisions and take its best sample (highest score = collision-free and
   closest to the target); report the end-effector distance of those 20 bests (mean ± std),
   the collision-free fraction and the mean score of all the samples, and the total time
   (sampling + checking).
3. The numerical solver alone (:func:`mace.baselines.numerical_ik`: damped least squares
   from random starts, ``restarts`` per run, collision-checked): 20 runs with different seeds;
   distance of each run's answer, the fraction of runs that found a collision-free solution
   within ``tol``, the total time.
4. MACE + refinement (the paper's "MACE + MoveIt"): per batch of the tuned model, its
   ``refine_starts`` best collision-free samples are the solver's only starts; the time is
   sampling + checking + solving. When no start leads to a collision-free solution within
   ``tol``, the batch's answer is the closer of the solver's best collision-free end point
   and the batch's best sample (refinement never makes MACE's answer worse).

A batch (or a solver run) without any collision-free answer counts in the "answers" row and
is left out of the distance statistics.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

import mace
from mace import priors
from mace.baselines import numerical_ik
from mace.demos import print_table
from mace.errors import InputError
from mace.tasks import ReachTask, scenes
from mace.tuning import warm_up

__all__ = [
    "SCHEDULES",
    "ReachEvaluation",
    "demo",
    "evaluate",
    "get_scene",
    "plot_arms",
    "render_arms",
]

#: The seed's tuning schedules (``mace.tune`` keyword arguments).
SCHEDULES: dict[str, dict[str, Any]] = {
    "wall": {"steps": 1500, "samples": 64, "resample_every": 4, "lr": 2e-5, "quantile": 1 / 16},
    "window": {"steps": 1500, "samples": 64, "resample_every": 4, "lr": 2e-5, "quantile": 1 / 16},
    "box": {"steps": 500, "samples": 4096, "resample_every": 4, "lr": 1e-4, "quantile": 1 / 128},
}

#: Camera ``(distance, yaw, pitch)`` of :func:`render_arms` per scene in ``mace demo reach``:
#: the wall from the side, the window and the box from where their openings show.
CAMERAS: dict[str, tuple[float, float, float]] = {
    "wall": (1.5, 0.0, -20.0),
    "window": (1.5, 200.0, -20.0),
    "box": (1.3, 200.0, -25.0),
}

_SCENES = {"wall": scenes.wall, "window": scenes.window, "box": scenes.open_box}


def get_scene(name: str) -> scenes.Scene:
    """The scene ``"wall"``, ``"window"`` or ``"box"`` (:func:`mace.tasks.scenes.open_box`)."""
    if name not in _SCENES:
        raise InputError(f"scene: expected one of {sorted(_SCENES)}, got {name!r}")
    return _SCENES[name]()


@dataclass
class ReachEvaluation:
    """What :func:`evaluate` measured.

    Attributes:
        scene: the scene's name.
        table: ``{column: {metric: value}}`` (columns prior, MACE, numerical, MACE+refine).
        result: the :class:`~mace.TuneResult` of the tuning.
        tuning_time_s: wall time of ``mace.tune`` (``extras["tuning_cpu_s"]``: its CPU
            time, all threads — the figure that does not depend on other jobs), in a warm
            process: torch's one-time optimiser import is paid before the clock starts
            (:func:`mace.tuning.warm_up`; its seconds are ``extras["warm_up_s"]``).
        best: ``(20, dof)`` the tuned model's best configuration of each batch (NaN rows for
            batches without a collision-free sample).
        prior_best: the same for the prior.
    """

    scene: str
    table: dict[str, dict[str, float]]
    result: Any
    tuning_time_s: float
    best: np.ndarray
    prior_best: np.ndarray
    extras: dict[str, Any] = field(default_factory=dict)


def _stats(dist: list[float]) -> tuple[float, float]:
    d = np.array([x for x in dist if math.isfinite(x)])
    if d.size == 0:
        return math.nan, math.nan
    return float(d.mean()), float(d.std())


def _draw(
    model: Any,
    task: ReachTask,
    batches: int,
    batch_size: int,
    seed: int,
    keep: int = 1,
) -> dict[str, Any]:
    """``batches`` batches from ``model``: each batch's ``keep`` best collision-free samples,
    their distances, the collision-free fraction and mean score of all samples, timings."""
    gen = torch.Generator().manual_seed(seed)
    c0 = time.process_time()
    dists: list[float] = []
    tops: list[np.ndarray] = []
    free_total, score_total, n_total = 0, 0.0, 0
    t_sample = t_check = 0.0
    per_batch: list[float] = []
    for _ in range(batches):
        t0 = time.perf_counter()
        with torch.inference_mode():
            x = model.sample(batch_size, generator=gen)
        t1 = time.perf_counter()
        r = task.check(x.double().numpy())
        d = np.linalg.norm(np.asarray(r.ee, dtype=np.float64) - task.target, axis=1)
        free = ~np.asarray(r.collides)
        t2 = time.perf_counter()
        t_sample += t1 - t0
        t_check += t2 - t1
        per_batch.append(t2 - t0)
        free_total += int(free.sum())
        score_total += float(np.where(free, np.exp(-d), 0.0).sum())
        n_total += len(d)
        idx = np.flatnonzero(free)
        order = idx[np.argsort(d[idx])][:keep]
        q = x.double().numpy()
        top = np.full((keep, q.shape[1]), np.nan)
        top[: len(order)] = q[order]
        tops.append(top)
        dists.append(float(d[order[0]]) if len(order) else math.inf)
    return {
        "dist": dists,
        "top": np.stack(tops),  # (batches, keep, dof)
        "free_fraction": free_total / max(n_total, 1),
        "mean_score": score_total / max(n_total, 1),
        "time": t_sample + t_check,
        "cpu": time.process_time() - c0,
        "t_sample": t_sample,
        "t_check": t_check,
        "per_batch": per_batch,
    }


def _row(
    dist: list[float], tol: float, free: float, score: float, t: float, cpu: float, answers: int
) -> dict[str, float]:
    mean, std = _stats(dist)
    n = len(dist)
    ok = sum(1 for d in dist if d <= tol)
    return {
        "ee dist mean (m)": mean,
        "ee dist std (m)": std,
        "answers (frac)": answers / max(n, 1),
        f"within {tol * 1000:g} mm": ok / max(n, 1),
        "free frac (samples)": free,
        "mean score": score,
        "time (s)": t,
        "cpu time (s)": cpu,
    }


def _sampled_row(d: dict[str, Any], tol: float) -> dict[str, float]:
    answers = sum(1 for x in d["dist"] if math.isfinite(x))
    return _row(d["dist"], tol, d["free_fraction"], d["mean_score"], d["time"], d["cpu"], answers)


def evaluate(
    scene: str = "wall",
    *,
    steps: int | None = None,
    batches: int = 20,
    batch_size: int = 4096,
    restarts: int = 100,
    refine_starts: int = 4,
    tol: float = 1e-3,
    seed: int = 0,
    progress: bool = True,
    prior: Any = None,
    verbose: bool = True,
) -> ReachEvaluation:
    """The Table-2 protocol on one scene (see the module docstring).

    Args:
        scene: ``"wall"``, ``"window"`` or ``"box"``.
        steps: tuning steps (default: the schedule's T).
        batches, batch_size: the evaluation draws (the paper: 20 × 4096).
        restarts: random starts per run of the numerical solver.
        refine_starts: best collision-free samples of a batch used as the solver's starts in
            "MACE + refinement".
        tol: success distance of the solver (m).
        seed: tuning, sampling and solver seed.
        progress: tuning progress bar.
        prior: the model to tune (default ``mace.priors.load("panda-ik").given(target)``).
        verbose: print the table.
    """
    sc = get_scene(scene)
    for name, v in (("batches", batches), ("batch_size", batch_size)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise InputError(f"{name}: expected a positive integer, got {v!r}")
    if isinstance(refine_starts, bool) or not isinstance(refine_starts, int) or refine_starts < 1:
        raise InputError(f"refine_starts: expected a positive integer, got {refine_starts!r}")
    schedule = dict(SCHEDULES[scene])
    if steps is not None:
        schedule["steps"] = steps
    task = ReachTask.from_scene(sc)
    if prior is None:
        prior = priors.load("panda-ik", base_position=sc.robot.base_position).given(sc.target)
    warm = warm_up()
    t0, c0 = time.perf_counter(), time.process_time()
    result = mace.tune(prior, task, seed=seed, progress=progress, **schedule)
    tuning = time.perf_counter() - t0
    tuning_cpu = time.process_time() - c0

    p = _draw(prior, task, batches, batch_size, seed + 1)
    m = _draw(result.model, task, batches, batch_size, seed + 1, keep=refine_starts)

    num_dist, num_ok, num_time = [], 0, 0.0
    c0 = time.process_time()
    for i in range(batches):
        s = numerical_ik(sc.target, checker=task.checker, restarts=restarts, tol=tol, seed=seed + i)
        num_time += s.time_s
        num_dist.append(s.distance)
        num_ok += s.q is not None
    num_cpu = time.process_time() - c0

    ref_dist, ref_ok, ref_time = [], 0, 0.0
    c0 = time.process_time()
    for i in range(batches):
        starts = m["top"][i]
        starts = starts[np.all(np.isfinite(starts), axis=1)]
        ref_time += m["per_batch"][i]
        if len(starts) == 0:
            ref_dist.append(math.inf)
            continue
        s = numerical_ik(
            sc.target, checker=task.checker, restarts=len(starts), tol=tol, initial=starts
        )
        ref_time += s.time_s
        # a failed refinement keeps the better of its free end point and the MACE sample
        ref_dist.append(min(s.distance, m["dist"][i]))
        ref_ok += 1
    ref_cpu = time.process_time() - c0 + m["cpu"]

    table = {
        "prior": _sampled_row(p, tol),
        "MACE": _sampled_row(m, tol),
        "numerical": _row(num_dist, tol, math.nan, math.nan, num_time, num_cpu, num_ok),
        "MACE+refine": _row(ref_dist, tol, math.nan, math.nan, ref_time, ref_cpu, ref_ok),
    }
    for col in table.values():
        col["tuning (s)"] = math.nan
        col["tuning cpu (s)"] = math.nan
    for c in ("MACE", "MACE+refine"):
        table[c]["tuning (s)"] = tuning
        table[c]["tuning cpu (s)"] = tuning_cpu
    if verbose:
        s = schedule
        print_table(
            table,
            f"reach, scene {scene}: tuned T={s['steps']}, N={s['samples']}, "
            f"K={s['resample_every']}, "
            f"Adam {s['lr']:g}, q=1/{round(1 / s['quantile'])}; {batches} batches x {batch_size}; "
            f"numerical: DLS, {restarts} restarts, tol {tol * 1000:g} mm",
        )
    return ReachEvaluation(
        scene=scene,
        table=table,
        result=result,
        tuning_time_s=tuning,
        best=m["top"][:, 0],
        prior_best=p["top"][:, 0],
        extras={
            "prior": p,
            "posterior": m,
            "schedule": schedule,
            "timings": result.timings,
            "tuning_cpu_s": tuning_cpu,
            "warm_up_s": warm,
        },
    )


# ---------------------------------------------------------------- figures


def _box_faces(box: Any) -> list[np.ndarray]:
    h = np.asarray(box.half_size)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    world = corners @ box.rotation().T + np.asarray(box.center)
    quads = [
        [0, 1, 3, 2],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 3, 7, 5],
    ]
    return [world[q] for q in quads]


def plot_arms(
    checker: Any,
    configs: Any,
    target: Any = None,
    title: str = "",
    ncols: int = 2,
    view: tuple[float, float] = (20.0, -110.0),
) -> tuple[Any, Any]:
    """The arm in each configuration of ``configs`` ``(n, dof)`` as its collision capsules
    (segments drawn as thick lines, width ∝ radius), the checker's boxes, the target (red).
    Returns ``(fig, axes)``."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from mace.plots import _pyplot

    plt = _pyplot()
    q = configs.detach().cpu().numpy() if hasattr(configs, "detach") else np.asarray(configs)
    q = np.asarray(q, dtype=np.float64).reshape(-1, checker.robot.dof)
    n = max(len(q), 1)
    nrows = math.ceil(n / ncols)
    fig = plt.figure(figsize=(4.2 * min(n, ncols), 4.0 * nrows))
    axes = []
    # a cube around the base, the obstacles and the target
    pts = [np.asarray(checker.robot.base_position, dtype=np.float64)]
    for box in checker.obstacles:
        pts.extend(f for f in _box_faces(box))
    if target is not None:
        pts.append(np.asarray(target, dtype=np.float64))
    allp = np.vstack([np.reshape(p, (-1, 3)) for p in pts])
    lo, hi = allp.min(0), allp.max(0)
    center = (lo + hi) / 2
    half = max(float((hi - lo).max()) / 2 + 0.3, 0.5)
    center[2] = max(center[2], half)  # the floor at the bottom
    points_per_m = 0.45 * 72 * 3.0 / (2 * half)  # ~3 inches per cube edge, shrunk by the 3D view
    for i in range(n):
        ax = fig.add_subplot(nrows, min(n, ncols), i + 1, projection="3d")
        for box in checker.obstacles:
            ax.add_collection3d(
                Poly3DCollection(_box_faces(box), facecolor="#9a9a9a", alpha=0.35, edgecolor="k")
            )
        if i < len(q):
            a, b, r = checker.world_capsules(q[i])
            for j in range(len(r)):
                ax.plot(
                    [a[j, 0], b[j, 0]],
                    [a[j, 1], b[j, 1]],
                    [a[j, 2], b[j, 2]],
                    color="#f28e2b",
                    linewidth=max(1.0, 2 * r[j] * points_per_m),
                    alpha=0.6,
                    solid_capstyle="round",
                )
        if target is not None:
            t = np.asarray(target, dtype=np.float64)
            ax.scatter([t[0]], [t[1]], [t[2]], color="red", s=30, depthshade=False)
        ax.set_xlim(center[0] - half, center[0] + half)
        ax.set_ylim(center[1] - half, center[1] + half)
        ax.set_zlim(center[2] - half, center[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(*view)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
        axes.append(ax)
    if title:
        fig.suptitle(title)
    return fig, axes


def render_arms(
    robot: Any,
    obstacles: Sequence[Any],
    configs: Any,
    target: Any = None,
    title: str = "",
    ncols: int = 2,
    size: tuple[int, int] = (480, 400),
    camera: tuple[float, float, float] = (1.6, 35.0, -25.0),
) -> tuple[Any, Any]:
    """The arm in each configuration of ``configs`` ``(n, dof)`` as PyBullet draws it — its
    visual meshes, the boxes (grey) and the target (a small red sphere) — rendered with
    PyBullet's software renderer (``getCameraImage`` in DIRECT mode, no display needed), one
    panel per configuration. ``camera`` is ``(distance, yaw, pitch)`` in degrees, looking at
    the middle of the obstacles and the target. Returns ``(fig, axes)``."""
    import pybullet as pb

    from mace._bullet import BulletWorld
    from mace.plots import _pyplot

    plt = _pyplot()
    q = configs.detach().cpu().numpy() if hasattr(configs, "detach") else np.asarray(configs)
    q = np.asarray(q, dtype=np.float64).reshape(-1, robot.dof)
    with BulletWorld(robot) as world:
        cid = world.cid
        look = [np.asarray(b.center, dtype=np.float64) for b in obstacles]
        for b in obstacles:
            shape = pb.createVisualShape(
                pb.GEOM_BOX,
                halfExtents=list(b.half_size),
                rgbaColor=[0.62, 0.62, 0.62, 1.0],
                physicsClientId=cid,
            )
            pb.createMultiBody(
                0,
                baseVisualShapeIndex=shape,
                basePosition=list(b.center),
                baseOrientation=list(b.quat_xyzw),
                physicsClientId=cid,
            )
        if target is not None:
            t = np.asarray(target, dtype=np.float64)
            look.append(t)
            dot = pb.createVisualShape(
                pb.GEOM_SPHERE, radius=0.015, rgbaColor=[0.9, 0.1, 0.1, 1], physicsClientId=cid
            )
            pb.createMultiBody(
                0, baseVisualShapeIndex=dot, basePosition=list(t), physicsClientId=cid
            )
        # between the base and the obstacles, at the arm's height
        base = np.asarray(robot.base_position, dtype=np.float64)
        focus = (np.mean(look, axis=0) + base) / 2 if look else base + [0.3, 0.0, 0.0]
        focus[2] = base[2] + 0.4
        dist, yaw, pitch = camera
        w, h = size
        view = pb.computeViewMatrixFromYawPitchRoll(
            list(focus), dist, yaw, pitch, 0.0, 2, physicsClientId=cid
        )
        proj = pb.computeProjectionMatrixFOV(50.0, w / h, 0.05, 10.0, physicsClientId=cid)
        images = []
        for k in range(len(q)):
            world.set(q[k])
            img = pb.getCameraImage(
                w, h, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid
            )[2]
            images.append(np.reshape(np.asarray(img, dtype=np.uint8), (h, w, 4))[..., :3])
    n = max(len(images), 1)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(
        nrows, min(n, ncols), figsize=(4.2 * min(n, ncols), 3.6 * nrows), squeeze=False
    )
    flat = list(axes.ravel())
    for ax, img in zip(flat, images, strict=False):
        ax.imshow(img)
    for ax in flat:
        ax.set_axis_off()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig, flat


def demo(
    scene: str = "wall",
    out: str | Path = "mace-demo/reach",
    *,
    steps: int | None = None,
    batches: int = 20,
    batch_size: int = 4096,
    restarts: int = 100,
    seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """``mace demo reach``: :func:`evaluate` on one scene, then PNG figures in ``out``:
    ``<scene>_prior.png`` and ``<scene>_posterior.png`` (the arm in 4 of the best
    configurations of the prior's and the tuned model's batches as its collision geometry,
    with the obstacles and the target), ``<scene>_{prior,posterior}_render.png`` (the same
    configurations rendered by PyBullet's software renderer) and ``<scene>_scores.png``
    (the tuning's score curve)."""
    from mace import plots

    ev = evaluate(
        scene,
        steps=steps,
        batches=batches,
        batch_size=batch_size,
        restarts=restarts,
        seed=seed,
        progress=progress,
    )
    sc = get_scene(scene)
    checker = ReachTask.from_scene(sc).checker
    out = Path(out)

    def firsts(best: np.ndarray) -> np.ndarray:
        ok = best[np.all(np.isfinite(best), axis=1)]
        return ok[:4]

    files = []
    for name, best in (("prior", ev.prior_best), ("posterior", ev.best)):
        q = firsts(best)
        title = f"{scene}: {name} — best of {batch_size}, {len(q)} batches"
        if len(q) == 0:
            title += " (no collision-free sample)"
        fig, _ = plot_arms(checker, q, sc.target, title=title)
        files.append(plots.save(fig, out / f"{scene}_{name}.png"))
        fig, _ = render_arms(
            sc.robot, sc.obstacles, q, sc.target, title=title, camera=CAMERAS[scene]
        )
        files.append(plots.save(fig, out / f"{scene}_{name}_render.png"))
    files.append(plots.save(ev.result.plot()[0], out / f"{scene}_scores.png"))
    print(
        f"\ntuning: {ev.tuning_time_s:.2f} s ("
        + ", ".join(f"{k} {v:.2f}" for k, v in ev.result.timings.items())
        + ")"
    )
    print("figures: " + ", ".join(files))
    return {"table": ev.table, "evaluation": ev, "figures": files}

"""The baselines the paper compares MACE against.

- :func:`load` ``("airplanes-cvae")``: the grasping domain's CVAE baseline
  (:class:`mace.models.ContactCVAE`, frozen: not a tunable prior, so not in
  :mod:`mace.priors`), trained on (airplane, contacts under the default layout) pairs;
  reproduce with ``mace train airplanes-cvae``. ``model.sample(condition, n)`` draws clouds
  for a contact condition (:func:`mace.models.cvae.contact_condition`).
- :func:`numerical_ik`: the inverse-kinematics domain's numerical solver.

:func:`numerical_ik` is the numerical solver the paper compares against (its "MoveIt"
column; MoveIt itself does not run here): damped least squares (Levenberg–Marquardt style)
on mace's own forward kinematics, from random initial configurations (or given ones), each
result collision-checked with :class:`~mace.scoring.ArmChecker`, stopping at the first
solution that is collision-free and within ``tol`` of the target.

Why our own kinematics rather than PyBullet's ``calculateInverseKinematics``: the solution is
then checked by exactly the kinematics and collision model the task scores with (FK is
identical to PyBullet's to 1e-5 m, see ``tests/test_arm_parity.py``); the solver runs on many
starts at once (the Jacobian by central differences from one batched Rust FK call per
iteration), and it respects the joint limits by clipping every step.

"MACE + refinement" (the paper's "MACE + MoveIt") is the same solver started from the tuned
model's best samples: pass them as ``initial``.

The update of one start, with ``e = target − ee(q)`` and the 3 × dof Jacobian ``J``:
``Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e``, its norm capped at ``max_step`` rad, ``q ← clip(q + Δq)``; a
start stops when ``‖e‖ ≤ tol`` or after ``iterations`` updates.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mace import _validate
from mace.collision import ArmChecker, Box
from mace.errors import InputError
from mace.robots import BASE_POSITION, Panda, UrdfRobot

__all__ = ["SHIPPED", "IKSolution", "damped_least_squares", "load", "numerical_ik"]

#: The shipped baseline models :func:`load` knows.
SHIPPED = ("airplanes-cvae",)


def load(name: str) -> Any:
    """A fresh copy of the shipped baseline model ``name`` (one of :data:`SHIPPED`): for
    ``"airplanes-cvae"`` the frozen :class:`~mace.models.ContactCVAE` in eval mode."""
    from mace import _validate
    from mace._weights import build_model
    from mace.models.cvae import WEIGHTS_KIND, ContactCVAE
    from mace.priors import WEIGHTS_DIR, read_file

    _validate.choice("name", name, SHIPPED)
    filename = f"{name}.pt"
    config, state, metadata = read_file(filename, WEIGHTS_KIND)
    model = build_model(ContactCVAE, config, state, WEIGHTS_DIR / filename)
    model.metadata = dict(metadata)
    model.requires_grad_(False)
    return model.eval()


@dataclass(frozen=True)
class IKSolution:
    """Result of :func:`numerical_ik`.

    Attributes:
        q: ``(dof,)`` float64: the first valid solution; when none was found, the
            collision-free end point closest to the target (``None`` if every end point
            collides).
        distance: ‖ee(q) − target‖ (m; ``inf`` when ``q`` is ``None``).
        success: ``q`` is collision-free and within ``tol``.
        tries: starts used, counting in order up to and including the successful one
            (all of them on a failure).
        time_s: wall-clock time of the call.
    """

    q: np.ndarray | None
    distance: float
    success: bool
    tries: int
    time_s: float


def _jacobian(robot: UrdfRobot, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """``(B, 3, dof)`` end-effector Jacobians by central differences (one FK call)."""
    b, d = q.shape
    eye = np.eye(d) * h
    pert = np.concatenate([q[:, None, :] + eye, q[:, None, :] - eye], axis=1)  # (B, 2d, d)
    ee = np.asarray(robot.ee(pert.reshape(-1, d))).reshape(b, 2, d, 3)
    return np.transpose((ee[:, 0] - ee[:, 1]) / (2 * h), (0, 2, 1))


def damped_least_squares(
    robot: UrdfRobot,
    target: np.ndarray,
    q0: np.ndarray,
    *,
    tol: float = 1e-3,
    iterations: int = 200,
    damping: float = 0.05,
    max_step: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Solve ``ee(q) = target`` from every start ``q0`` ``(B, dof)`` at once.

    Returns the end points ``(B, dof)`` (within the joint limits) and their distances
    ``(B,)`` to the target (m)."""
    q = np.clip(np.array(q0, dtype=np.float64), robot.lower, robot.upper)
    t = np.asarray(target, dtype=np.float64)
    active = np.ones(len(q), dtype=bool)
    lam2 = damping**2
    dist = np.full(len(q), np.inf)
    for _ in range(iterations):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        qa = q[idx]
        e = t - np.asarray(robot.ee(qa))
        dist[idx] = np.linalg.norm(e, axis=1)
        done = dist[idx] <= tol
        active[idx[done]] = False
        keep = ~done
        if not keep.any():
            break
        idx, qa, e = idx[keep], qa[keep], e[keep]
        jac = _jacobian(robot, qa)
        jjt = jac @ np.transpose(jac, (0, 2, 1)) + lam2 * np.eye(3)
        dq = np.einsum("bij,bi->bj", jac, np.linalg.solve(jjt, e[..., None])[..., 0])
        norm = np.linalg.norm(dq, axis=1, keepdims=True)
        dq *= np.minimum(1.0, max_step / np.maximum(norm, 1e-12))
        q[idx] = np.clip(qa + dq, robot.lower, robot.upper)
    rest = np.flatnonzero(active)
    if rest.size:
        dist[rest] = np.linalg.norm(t - np.asarray(robot.ee(q[rest])), axis=1)
    return q, dist


def numerical_ik(
    target: Sequence[float] | np.ndarray,
    obstacles: Iterable[Box] = (),
    robot: UrdfRobot | None = None,
    *,
    restarts: int = 100,
    tol: float = 1e-3,
    seed: int | None = 0,
    initial: Any = None,
    iterations: int = 200,
    damping: float = 0.05,
    chunk: int = 8,
    floor: bool = True,
    self_collision: bool = True,
    geometry: str = "hull",
    checker: ArmChecker | None = None,
) -> IKSolution:
    """A collision-free inverse-kinematics solution by damped least squares with restarts.

    Starts are the ``initial`` configurations (in order), then uniform random ones within the
    joint limits, ``restarts`` starts in all (``max(restarts, len(initial))``). They are
    solved ``chunk`` at a time (one batched FK call per iteration for the chunk); the answer
    is the first start, in order, whose end point is collision-free (obstacles, floor,
    self-collision) and within ``tol`` of the target — the same answer as trying them one by
    one.

    Args:
        target: ``(3,)`` end-effector target (world frame, m).
        obstacles: :class:`~mace.scoring.Box` obstacles.
        robot: default ``Panda(base_position=BASE_POSITION)`` (the scenes').
        restarts: number of starts (≥ 1).
        tol: success distance (m, > 0).
        seed: seed of the random starts.
        initial: ``(n, dof)`` starting configurations tried first (e.g. MACE samples).
        iterations, damping: of :func:`damped_least_squares`.
        chunk: starts solved together.
        floor, self_collision, geometry: as for :class:`~mace.scoring.ArmChecker`.
        checker: a ready checker (its robot and obstacles replace ``robot``/``obstacles``).

    Raises:
        InputError: a bad argument (the message names it).
    """
    t0 = time.perf_counter()
    t = _validate.vector("target", target)
    restarts = _validate.positive_int("restarts", restarts)
    iterations = _validate.positive_int("iterations", iterations)
    chunk = _validate.positive_int("chunk", chunk)
    tol = _validate.positive_real("tol", tol)
    damping = _validate.positive_real("damping", damping)
    if checker is None:
        robot = robot if robot is not None else Panda(base_position=BASE_POSITION)
        checker = ArmChecker(
            robot, obstacles, floor=floor, self_collision=self_collision, geometry=geometry
        )
    robot = checker.robot
    if initial is None:
        init = np.zeros((0, robot.dof))
    else:
        if hasattr(initial, "detach"):
            initial = initial.detach().cpu().numpy()
        init = np.asarray(initial, dtype=np.float64)
        if init.ndim == 1:
            init = init[None]
        if init.ndim != 2 or init.shape[1] != robot.dof:
            raise _validate.fail_shape("initial", f"shape (n, {robot.dof})", np.shape(initial))
        if not np.all(np.isfinite(init)):
            raise InputError("initial: expected finite configurations, got NaN or inf")
    total = max(int(restarts), len(init))
    rng = _validate.rng("seed", seed)
    best_q, best_d = None, np.inf
    done = 0
    while done < total:
        m = min(int(chunk), total - done)
        starts = init[done : done + m]
        if len(starts) < m:
            extra = rng.uniform(robot.lower, robot.upper, size=(m - len(starts), robot.dof))
            starts = np.concatenate([starts, extra])
        q, dist = damped_least_squares(
            robot, t, starts, tol=tol, iterations=iterations, damping=damping
        )
        collides = np.asarray(checker.check(q)[0])
        ok = ~collides & (dist <= tol)
        if ok.any():
            i = int(np.flatnonzero(ok)[0])
            return IKSolution(q[i], float(dist[i]), True, done + i + 1, time.perf_counter() - t0)
        free = np.flatnonzero(~collides)
        if free.size:
            j = free[np.argmin(dist[free])]
            if dist[j] < best_d:
                best_q, best_d = q[j], float(dist[j])
        done += m
    return IKSolution(best_q, best_d, False, total, time.perf_counter() - t0)

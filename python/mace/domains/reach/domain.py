"""The reach domain: the paper's Table-2 protocol on the wall, window and box scenes.

Observations: the scenes of :attr:`ReachDomain.scenes` (:mod:`mace.tasks.scenes`), each an
end-effector target among obstacles — the paper's scenes by name, or scene files (mace's
JSON / YAML format or a MoveIt planning scene, :func:`mace.tasks.scenes.read`); they are the
same for every ``seed`` of ``observations(n, seed)``. Task:
:class:`mace.tasks.ReachTask` (``1[collision-free] · exp(−‖ee − target‖)``; a scene with an
orientation is scored as a pose, ``exp(−(‖Δp‖ + ρθ))``). Prior: the shipped ``panda-ik``
model conditioned on the scene's target (``mace.priors.load("panda-ik", target=...)``), or
:attr:`ReachDomain.prior_source` — another shipped IK prior or a trained prior's file
(``mace demo|eval|infer reach --prior PATH``); a scene file that names no robot then gets
the prior's robot (:func:`mace.priors.robot`), and so do the paper's scenes.

Protocol (seed appendix B):

1. Tune with the seed's schedule (:data:`SCHEDULES`): wall and window T=1500, N=64, K=4,
   Adam 2e-5, q=1/16; box T=500, N=4096, K=4, Adam 1e-4, q=1/128; B = N/2 (SPEC §1), so 2
   (wall, window) and 16 (box) elites per step.
2. From the prior and from the tuned model draw :attr:`~ReachDomain.batches` batches of
   :attr:`~ReachDomain.batch_size` configurations; each batch's answer is its best sample
   (collision-free and closest to the target).
3. ``"numerical"``: the numerical solver alone (:func:`mace.baselines.numerical_ik`, damped
   least squares from ``restarts`` random starts, collision-checked), one run per batch
   with seeds ``seed + i``; its answer is the solution, or the closest collision-free end
   point.
4. ``"mace+refine"`` (the paper's "MACE + MoveIt"): per batch of the tuned model, its
   ``refine_starts`` best collision-free samples are the solver's only starts; when they
   lead to no solution within ``tol`` the answer is the closer of the solver's best
   collision-free end point and the batch's best sample (refinement never makes MACE's
   answer worse). Its time is the drawing + checking + solving.

Metrics over the batches: the end-effector distance of the answers (mean, std; batches
without a collision-free answer are left out and counted in "answers"), the fraction of
batches answered within ``tol`` (1 mm), the collision-free fraction and mean score of all the
configurations drawn (not defined for the solvers, whose samples are one answer per batch).
Pose scenes report the two errors separately, as IKFlow does — the position error (m) and the
angle error (degrees) of each batch's answer, the one of least ``‖Δp‖ + ρθ`` among the
collision-free samples — and success as within ``tol`` *and* ``angle_tol`` (1 mm and 1°).
"time s" is the inference: tuning + drawing for MACE, drawing for the prior, solving for the
numerical baseline, drawing + checking + solving for MACE + refinement.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from mace import _validate as v
from mace import baselines, metrics, plots, priors
from mace._samples import float64_numpy
from mace.domains._base import Domain, Observation, Run, file_part
from mace.domains._common import count_arg, observation_seed, real_arg
from mace.schedule import Schedule
from mace.tasks import ReachTask, Scene, scenes
from mace.tasks.reach import DEFAULT_RHO

__all__ = [
    "CAMERAS",
    "CLUSTER_RADIUS",
    "DOMAIN",
    "LEVEL",
    "SCENES",
    "SCHEDULES",
    "Reach",
    "ReachDomain",
    "clusters",
]

#: The level of the event "collision-free and within 1 cm of the target" under the score
#: 1[free] · exp(−‖ee − target‖): exp(−0.01).
LEVEL = math.exp(-0.01)
_NARROW = Schedule(steps=1500, samples=64, resample_every=4, quantile=1 / 16, lr=2e-5, level=LEVEL)
#: The seed's tuning schedules per scene (with :data:`LEVEL`).
SCHEDULES: dict[str, Schedule] = {
    "wall": _NARROW,
    "window": _NARROW,
    "box": Schedule(
        steps=500, samples=4096, resample_every=4, quantile=1 / 128, lr=1e-4, level=LEVEL
    ),
}
#: Joint-space radius (rad, Euclidean over the 7 joints) of the clusters counted in a
#: subset-simulation population (greedy leader clustering, in score order;
#: :func:`mace.metrics.cluster_leaders`).
CLUSTER_RADIUS = metrics.CLUSTER_RADIUS
#: The paper's scenes, by the name the CLI, :mod:`mace.tasks.scenes` and ``Scene.name`` use.
SCENES = ("wall", "window", "box")
#: The file suffixes of scene files (:func:`mace.tasks.scenes.read`).
SCENE_SUFFIXES = (".json", ".yaml", ".yml")
#: The prior of the paper's reach domain (the default of :attr:`ReachDomain.prior_source`).
DEFAULT_PRIOR = "panda-ik"
#: The most configurations one evaluation draws per model, ``batches · batch_size`` (the
#: paper's 20 × 4096 is 81,920; 2^22 float64 configurations of 7 joints are 235 MB).
MAX_DRAWN = 2**22
#: Upper bounds of the reach domain's command-line counts (see ``mace demo reach --help``).
MAX_COUNTS = {
    "batches": 1000,
    "batch_size": 65536,
    "restarts": 10_000,
    "refine_starts": 1000,
    "mace_restarts": 100,
}
#: Camera ``(distance, yaw, pitch)`` of the rendered figures per scene: the wall from the
#: side, the window and the box from where their openings show.
CAMERAS: dict[str, tuple[float, float, float]] = {
    "wall": (1.5, 0.0, -20.0),
    "window": (1.5, 200.0, -20.0),
    "box": (1.3, 200.0, -25.0),
}


@dataclass(frozen=True)
class Reach(Observation):
    """A scene: obstacles, the target and the robot placed for them."""

    scene: Scene = field(default=None, repr=False)  # type: ignore[assignment]


@dataclass(frozen=True)
class ReachDomain(Domain):
    """Inverse kinematics around obstacles (see the module doc).

    Attributes:
        scenes: the scenes of the observations.
        batches, batch_size: the evaluation draws (the paper: 20 × 4096).
        restarts: random starts per run of the numerical solver.
        mace_restarts: independent MACE tunings per observation, the best kept
            (``mace.tune(restarts=...)``: the highest final working level). The default 3
            is the reach domain's documented default method: on the box scene a single
            tuning settled 11 cm away on 3 of 20 seeds (17/20 solved within 1 mm); with 3
            restarts 20/20 (``docs/arm.md``).
        refine_starts: best collision-free samples per batch that start the refinement.
        tol: success distance (m).
        angle_tol: success angle of a pose scene (degrees).
        rho: the rotation weight ρ of a pose scene's score (m/rad).
        prior_source: the prior: ``"panda-ik"`` (the paper's), another shipped IK prior's
            name (``"panda-pose"``, ``"kuka-ik"``) or the path of a trained prior's file
            (:func:`mace.priors.load`). A pose prior needs pose scenes (with an orientation).

    ``scenes`` holds the paper's scene names and scene files' paths (mace's format or MoveIt
    YAML, read when the observations are made).
    """

    name: ClassVar[str] = "reach"
    title: ClassVar[str] = "inverse kinematics around obstacles: collision-free Panda poses"
    schedule: ClassVar[Schedule] = _NARROW
    methods: ClassVar[tuple[str, ...]] = ("prior", "mace", "subset", "numerical", "mace+refine")
    baselines: ClassVar[tuple[str, ...]] = ("numerical", "mace+refine")
    sample_distance: ClassVar[str] = "euclidean"  # joint space
    _conditional_prior: ClassVar[bool] = True
    #: ``mace eval reach`` tunes each scene with 20 seeds: how many give a collision-free
    #: solution within 1 mm ("solved") is the figure that says whether a method is robust.
    eval_seeds: ClassVar[int] = 20

    scenes: tuple[str, ...] = SCENES
    batches: int = 20
    batch_size: int = 4096
    restarts: int = 100
    mace_restarts: int = 3
    refine_starts: int = 4
    tol: float = 1e-3
    angle_tol: float = 1.0
    rho: float = DEFAULT_RHO
    prior_source: str = DEFAULT_PRIOR

    observation_help: ClassVar[str] = (
        'FILE: a scene as JSON or YAML, {"name": ..., "target": [x, y, z], "orientation": '
        '[x, y, z, w] (optional: a pose), "robot": {"urdf": ..., "ee_link": ..., '
        '"base_position": [..]} (optional: the Panda, or the prior\'s robot), "floor": true, '
        '"obstacles": [{"type": "box", "center": [..], "size": [..]}, ...]}, or a MoveIt '
        "planning-scene YAML; see mace.tasks.scenes.read."
    )

    def add_arguments(self, parser: Any, command: str) -> None:
        if command in ("demo", "eval"):
            default = "wall" if command == "demo" else "all three"
            parser.add_argument(
                "--scene",
                type=_scene_arg,
                default=None,
                metavar="NAME|FILE",
                help=f"one of {', '.join(SCENES)} or a scene file (mace's JSON/YAML or a MoveIt "
                f"planning scene; default {default})",
            )
        parser.add_argument(
            "--prior",
            default=None,
            metavar="NAME|PATH",
            help=f"the IK prior: a shipped name (panda-ik, panda-pose, kuka-ik) or a trained "
            f"prior's file (mace train ik's OUT/ik.pt); default {DEFAULT_PRIOR}",
        )
        parser.add_argument(
            "--rho",
            type=real_arg(0.0),
            default=None,
            help=f"pose scenes: the score's rotation weight, m/rad (default {DEFAULT_RHO:g})",
        )
        parser.add_argument(
            "--angle-tol",
            type=real_arg(0.0, lo_open=True),
            default=None,
            help=f"pose scenes: success angle, degrees (default {self.angle_tol:g})",
        )
        counts = {
            "batches": "evaluation batches",
            "batch_size": "configurations per batch",
            "restarts": "numerical solver restarts",
            "refine_starts": "starts of the refinement",
            "mace_restarts": "independent MACE tunings, the best kept",
        }
        for name, what in counts.items():
            top = MAX_COUNTS[name]
            more = f"; batches x batch size at most {MAX_DRAWN}" if name == "batch_size" else ""
            parser.add_argument(
                "--" + name.replace("_", "-"),
                type=count_arg(1, top),
                default=None,
                help=f"{what} (default {getattr(self, name)}, at most {top}{more})",
            )
        parser.add_argument(
            "--tol",
            type=real_arg(0.0, lo_open=True),
            default=None,
            help=f"solver tolerance, m (default {self.tol:g})",
        )
        parser.add_argument(
            "--threads",
            type=count_arg(1, 1024),
            default=1,
            help="torch threads (default 1: on a busy 2-core CPU two threads ran 3-6x slower)",
        )

    def from_arguments(self, args: Any, command: str) -> tuple[Domain, dict[str, Any]]:
        torch.set_num_threads(v.int_in("--threads", args.threads, 1, 1024))
        scenes_ = None if getattr(args, "scene", None) is None else (args.scene,)
        d = self.configured(
            scenes=scenes_,
            batches=args.batches,
            batch_size=args.batch_size,
            restarts=args.restarts,
            refine_starts=args.refine_starts,
            tol=args.tol,
            mace_restarts=args.mace_restarts,
            rho=getattr(args, "rho", None),
            angle_tol=getattr(args, "angle_tol", None),
            prior_source=getattr(args, "prior", None),
        )
        return d, {}

    def __post_init__(self) -> None:
        if isinstance(self.scenes, str) or not isinstance(self.scenes, (tuple, list)):
            raise v.fail("scenes", "a tuple of scene names or scene files", self.scenes)
        for s in self.scenes:
            if not (s in SCENES or _is_scene_file(s)):
                raise v.fail("scene", f"one of {', '.join(map(repr, SCENES))} or a scene file", s)
        if not isinstance(self.prior_source, str) or not self.prior_source:
            raise v.fail("prior_source", "a prior's name or file", self.prior_source)
        v.nonneg_real("rho", self.rho)
        v.real_in("angle_tol", self.angle_tol, 0.0, 180.0, lo_open=True)
        for name, top in MAX_COUNTS.items():
            v.bounded_int(name, getattr(self, name), 1, top, f"an integer ≤ {top}")
        if self.batches * self.batch_size > MAX_DRAWN:
            raise v.fail(
                "batch_size",
                f"batches · batch_size ≤ {MAX_DRAWN} (batches = {self.batches})",
                self.batch_size,
            )
        v.positive_real("tol", self.tol)

    @property  # type: ignore[misc]
    def eval_observations(self) -> int:  # type: ignore[override]
        return len(self.scenes)

    @property  # type: ignore[misc]
    def max_observations(self) -> int:  # type: ignore[override]
        return len(self.scenes)

    def label(self, method: str) -> str:
        return {"mace+refine": "MACE+refine"}.get(method, super().label(method))

    def schedule_for(self, observation: Observation) -> Schedule:
        return SCHEDULES.get(_reach(observation).scene.name, _NARROW)

    def prior(self, observation: Observation | None = None) -> Any:
        if self.prior_source == DEFAULT_PRIOR:  # the paper's prior, loaded as it always was
            if observation is None:
                return priors.load(DEFAULT_PRIOR)
            sc = _reach(observation).scene
            return priors.load(
                DEFAULT_PRIOR, target=sc.target, base_position=sc.robot.base_position
            )
        if observation is None:
            return priors.load(self.prior_source)
        sc = _reach(observation).scene
        model = priors.load(
            self.prior_source, base_position=sc.robot.base_position, urdf=sc.robot.urdf_path
        )
        if getattr(model, "condition", "position") == "pose":
            if sc.orientation is None:
                raise v.fail(
                    "prior",
                    "a position prior for a scene without an orientation (this prior "
                    "conditions on a hand pose)",
                    self.prior_source,
                )
            model.set_target(sc.target, orientation=sc.orientation)
        else:
            model.set_target(sc.target)
        return model

    def _robot_maker(self) -> Any:
        """``None`` for the paper's prior (the scenes' Panda); else a function of a base
        position making the prior's robot there (:func:`mace.priors.robot`)."""
        if self.prior_source == DEFAULT_PRIOR:
            return None
        model = priors.load(self.prior_source)
        return lambda base: priors.robot(model, base_position=base)

    def observations(self, n: int, seed: int = 0) -> list[Observation]:
        """The first ``n`` scenes of :attr:`scenes`. They hold nothing random: every seed
        gives the same scenes (``seed`` is checked as every domain's is, and recorded on the
        observations, whose :attr:`~mace.domains.Observation.index` is None — so an
        evaluation tunes every scene with the same seeds, as the paper's Table 2 does)."""
        import dataclasses

        n = v.positive_int("n", n)
        seed = observation_seed(seed)
        if n > len(self.scenes):
            raise v.fail("n", f"at most {len(self.scenes)} (the scenes {self.scenes})", n)
        maker = self._robot_maker()
        out: list[Observation] = []
        for name in self.scenes[:n]:
            if name in SCENES:
                sc = scenes.get(name)
                if maker is not None:  # the paper's scene with the prior's robot in it
                    sc = dataclasses.replace(sc, robot=maker(sc.robot.base_position))
                out.append(Reach(name=f"scene {name}", group=name, seed=seed, scene=sc))
            else:
                sc = scenes.read(name, robot=maker)
                out.append(Reach(name=f"scene {sc.name}", group=sc.name, seed=seed, scene=sc))
        return out

    def task(self, observation: Observation) -> ReachTask:
        return ReachTask.from_scene(_reach(observation).scene, rho=self.rho)

    def draw(self, model: Any, observation: Observation, seed: int) -> np.ndarray:
        """``(batches, batch_size, dof)`` configurations from one generator seeded ``seed + 1``."""
        gen = torch.Generator().manual_seed(seed + 1)
        out = []
        with torch.inference_mode():
            for _ in range(self.batches):
                out.append(model.sample(self.batch_size, generator=gen).double().cpu().numpy())
        return np.stack(out)

    def _answers(self, samples: Any, task: ReachTask) -> dict[str, np.ndarray]:
        q = np.asarray(samples, dtype=np.float64)
        if q.ndim == 2:
            q = q[None]
        b, n, dof = q.shape
        flat = q.reshape(-1, dof)
        ok: np.ndarray = np.all(np.isfinite(flat), axis=1)
        dist: np.ndarray = np.full(len(flat), np.inf)
        angle: np.ndarray = np.full(len(flat), np.nan)
        free: np.ndarray = np.zeros(len(flat), dtype=bool)
        if ok.any():
            r = task.check(flat[ok])
            dist[ok] = np.linalg.norm(np.asarray(r.ee, dtype=np.float64) - task.target, axis=1)
            free[ok] = ~np.asarray(r.collides)
            if task.is_pose:
                angle[ok] = task.errors(flat[ok])[1]
        dist, free, ok = dist.reshape(b, n), free.reshape(b, n), ok.reshape(b, n)
        angle = angle.reshape(b, n)
        # a pose's answer: the least ‖Δp‖ + ρθ (the score's exponent); a position's: ‖Δp‖
        cost = (
            dist + task.rho * np.where(np.isfinite(angle), angle, np.inf) if task.is_pose else dist
        )
        masked = np.where(free, cost, np.inf)
        best = masked.argmin(axis=1)
        rows = np.arange(b)
        found = np.isfinite(masked[rows, best])
        return {
            "q": q,
            "dist": dist,
            "angle": angle,
            "free": free,
            "valid": ok,
            "best": best,
            "cost": masked,
            "best_cost": masked[rows, best],
            "best_dist": np.where(found, dist[rows, best], np.inf),
            "best_angle": np.where(found, angle[rows, best], np.nan),
        }

    def _solved(self, a: dict[str, np.ndarray], task: ReachTask) -> np.ndarray:
        """``(batches,)`` bool: the batch's answer is within ``tol`` (and, for a pose, within
        ``angle_tol``)."""
        ok = a["best_dist"] <= self.tol
        if task.is_pose:
            ok &= np.nan_to_num(a["best_angle"], nan=np.inf) <= math.radians(self.angle_tol)
        return ok

    def sample_metrics(self, samples: Any, observation: Observation) -> dict[str, float]:
        task = self.task(observation)
        a = self._answers(samples, task)
        best = a["best_dist"]
        finite = best[np.isfinite(best)]
        valid = a["valid"]
        nvalid = max(int(valid.sum()), 1)
        if task.is_pose:
            exponent = a["dist"] + task.rho * np.nan_to_num(a["angle"], nan=0.0)
        else:
            exponent = a["dist"]
        score = np.where(a["free"], np.exp(-np.where(np.isfinite(exponent), exponent, 0)), 0.0)
        answers_only = a["q"].shape[1] == 1  # a solver's answers, not a model's draw
        mm = f"{self.tol * 1000:g} mm"
        solved = self._solved(a, task)
        row: dict[str, float] = {}
        if task.is_pose:
            deg = f"{self.angle_tol:g}°"
            angles = np.degrees(a["best_angle"][np.isfinite(best)])
            row[f"solved (≤ {mm}, {deg})"] = float(bool(solved.any()))
            row["ee dist mean (m)"] = float(finite.mean()) if finite.size else math.nan
            row["ee dist std (m)"] = float(finite.std()) if finite.size else math.nan
            row["angle mean (deg)"] = float(angles.mean()) if angles.size else math.nan
            row["angle std (deg)"] = float(angles.std()) if angles.size else math.nan
            row["answers (frac)"] = finite.size / len(best)
            row[f"within {mm} & {deg}"] = float(np.mean(solved))
            row[f"within {mm}"] = float(np.mean(best <= self.tol))
        else:
            row[f"solved (≤ {mm})"] = float(bool(np.any(best <= self.tol)))
            row["ee dist mean (m)"] = float(finite.mean()) if finite.size else math.nan
            row["ee dist std (m)"] = float(finite.std()) if finite.size else math.nan
            row["answers (frac)"] = finite.size / len(best)
            row[f"within {mm}"] = float(np.mean(best <= self.tol))
        row["free frac (samples)"] = math.nan if answers_only else float(a["free"].sum() / nvalid)
        row["mean score"] = math.nan if answers_only else float(score[valid].sum() / nvalid)
        return row

    def tune_kwargs(self, method: str) -> dict[str, Any]:
        return {"restarts": self.mace_restarts} if method == "mace" else {}

    def population_metrics(self, population: Any, observation: Observation) -> dict[str, float]:
        """The population's size and mean score, the fraction within ``tol`` (1 mm) and the
        number of distinct joint-space clusters it covers (:func:`clusters`)."""
        row = super().population_metrics(population, observation)
        q = float64_numpy(population)
        task = self.task(observation)
        a = self._answers(q[None], task)
        ok = a["free"][0] & (a["dist"][0] <= self.tol)
        if task.is_pose:
            ok &= np.nan_to_num(a["angle"][0], nan=np.inf) <= math.radians(self.angle_tol)
            row[f"pop. within {self.tol * 1000:g} mm & {self.angle_tol:g}°"] = float(ok.mean())
        else:
            row[f"pop. within {self.tol * 1000:g} mm"] = float(ok.mean())
        row["pop. clusters"] = float(clusters(q))
        return row

    def best_configurations(self, samples: Any, observation: Observation) -> np.ndarray:
        """``(batches, dof)``: each batch's best collision-free configuration (NaN rows for
        batches without one)."""
        a = self._answers(samples, self.task(observation))
        q = a["q"][np.arange(len(a["best"])), a["best"]].copy()
        q[~np.isfinite(a["best_cost"])] = np.nan
        return q

    def baseline(
        self, method: str, observation: Observation, task: Any, seed: int, runs: Mapping[str, Run]
    ) -> Run:
        dof = task.robot.dof
        pose: dict[str, Any] = {}
        if task.is_pose:
            pose = {"orientation": task.orientation, "angle_tol": math.radians(self.angle_tol)}
        if method == "numerical":
            answers = np.full((self.batches, 1, dof), np.nan)
            total = 0.0
            for i in range(self.batches):
                s = baselines.numerical_ik(
                    task.target,
                    checker=task.checker,
                    restarts=self.restarts,
                    tol=self.tol,
                    seed=seed + i,
                    **pose,
                )
                total += s.time_s
                if s.q is not None:
                    answers[i, 0] = s.q
            return Run(method, answers, total)
        if method == "mace+refine":
            if "mace" not in runs:
                raise v.fail("methods", "'mace' listed before 'mace+refine'", tuple(runs))
            mace_run = runs["mace"]
            draw = self.samples(mace_run, observation, seed)
            a = self._answers(draw, task)
            t0 = time.perf_counter()
            answers = np.full((self.batches, 1, dof), np.nan)
            for i in range(len(draw)):
                masked = a["cost"][i]
                order = np.argsort(masked)[: self.refine_starts]
                order = order[np.isfinite(masked[order])]
                if order.size == 0:
                    continue
                s = baselines.numerical_ik(
                    task.target,
                    checker=task.checker,
                    restarts=len(order),
                    tol=self.tol,
                    initial=a["q"][i, order],
                    **pose,
                )
                cost = s.distance + (task.rho * s.angle if task.is_pose else 0.0)
                # a failed refinement keeps the better of its free end point and MACE's sample
                if s.q is not None and cost <= masked[order[0]]:
                    answers[i, 0] = s.q
                else:
                    answers[i, 0] = a["q"][i, order[0]]
            # drawing and checking the tuned model's batches is part of this method's time
            return Run(method, answers, mace_run.draw_s + time.perf_counter() - t0)
        return super().baseline(method, observation, task, seed, runs)

    def describe(self, observation: Observation, schedule: Schedule) -> str:
        sc = _reach(observation).scene
        pose = ""
        if sc.orientation is not None:
            pose = f" & {self.angle_tol:g}° (a pose: score exp(-(|dp| + {self.rho:g} m/rad·θ)))"
        prior = "" if self.prior_source == DEFAULT_PRIOR else f"; prior {self.prior_source}"
        return (
            f"reach, {observation.name}: tuned {schedule.describe()}; "
            f"{self.batches} batches x {self.batch_size}; numerical: DLS, {self.restarts} "
            f"restarts, tol {self.tol * 1000:g} mm{pose}{prior}"
        )

    def figures(self, observation: Observation, runs: Mapping[str, Run], out: Path) -> list[str]:
        o = _reach(observation)
        sc = o.scene
        checker = self.task(o).checker
        # the paper's scenes prefix their figures with their name; a scene read from a file
        # never names a file (its "name" could be "../elsewhere"): plain prior.png, ...
        prefix = f"{sc.name}_" if sc.name in SCENES else ""
        files = []
        for m, r in runs.items():
            if r.samples is None or not callable(getattr(r.output, "sample", None)):
                continue  # the figures show the models' draws
            q = self.best_configurations(r.samples, o)
            q = q[np.all(np.isfinite(q), axis=1)][:4]
            name = (
                "prior"
                if m == "prior"
                else ("posterior" if m == "mace" else f"posterior-{file_part(m)}")
            )
            what = "prior" if m == "prior" else f"posterior ({self.label(m)})"
            goal = f"{self.tol * 1000:g} mm"
            if sc.orientation is not None:
                goal += f" & {self.angle_tol:g}°"
            within = self.sample_metrics(r.samples, o)[f"within {goal}"]
            title = (
                f"{sc.name}: {what} — best of {self.batch_size} in {len(q)} batches "
                f"({within:.0%} of {self.batches} within {goal})"
            )
            if len(q) == 0:
                title += " (no collision-free sample)"
            fig, _ = plots.plot_arms(checker, q, sc.target, title=title)
            files.append(plots.save(fig, out / f"{prefix}{name}.png"))
            fig, _ = plots.render_arms(
                sc.robot,
                sc.obstacles,
                q,
                sc.target,
                title=title,
                camera=CAMERAS.get(sc.name, (1.6, 35.0, -25.0)),
            )
            files.append(plots.save(fig, out / f"{prefix}{name}_render.png"))
        for m, pop, _level in self.populations(runs):
            q = float64_numpy(pop)
            lead = _cluster_leaders(q)[:4]
            title = (
                f"{sc.name}: {self.label(m)} population — {len(lead)} of its "
                f"{clusters(q)} distinct solutions (free, within 1 cm; {len(q)} samples)"
            )
            fig, _ = plots.plot_arms(checker, q[lead], sc.target, title=title)
            files.append(plots.save(fig, out / f"{prefix}population-{file_part(m)}.png"))
        files += self.score_figures(runs, out, f"reach, {sc.name}", prefix=prefix)
        return files

    def view_arrays(self, observation: Observation, out: Path) -> dict[str, Any]:
        from mace.view._data import VIEW_SCENE

        sc = _reach(observation).scene
        scenes.write(sc, out / VIEW_SCENE)
        target = (
            sc.target if sc.orientation is None else np.concatenate([sc.target, sc.orientation])
        )
        return {"target": target}

    def view_samples(
        self, samples: Any, observation: Observation, cap: bool = True
    ) -> dict[str, Any] | None:
        from mace.view._data import MAX_VIEW_CONFIGURATIONS

        q = float64_numpy(samples)
        if q.ndim < 2:
            return None
        flat = q.reshape(-1, q.shape[-1])
        if cap:
            flat = flat[:MAX_VIEW_CONFIGURATIONS]
        out: dict[str, Any] = {"samples": flat, "scores": self.task(observation).score(flat)}
        if cap and q.ndim == 3:
            out["best"] = self.best_configurations(q, observation)
        return out

    def load_observation(self, path: str | Path, **options: Any) -> Observation:
        """A scene file — mace's JSON / YAML format or a MoveIt planning scene
        (:func:`mace.tasks.scenes.read`); a file that names no robot gets the prior's."""
        sc = scenes.read(path, robot=self._robot_maker())
        return Reach(name=f"scene {sc.name}", group=sc.name, scene=sc)

    def save_samples(self, samples: Any, observation: Observation, out: Path) -> list[str]:
        import json

        out.mkdir(parents=True, exist_ok=True)
        q = np.asarray(samples, dtype=np.float64)
        np.save(out / "samples.npy", q.reshape(-1, q.shape[-1]).astype(np.float32))
        task = self.task(observation)
        a = self._answers(q, task)
        ranked: list[tuple[float, dict[str, Any]]] = []
        for i, d in enumerate(a["best_dist"]):
            if not math.isfinite(d):
                continue
            entry: dict[str, Any] = {
                "q": a["q"][i, a["best"][i]].tolist(),
                "ee distance (m)": float(d),
            }
            if task.is_pose:
                entry["angle (deg)"] = float(np.degrees(a["best_angle"][i]))
            ranked.append((float(a["best_cost"][i]), entry))
        ranked.sort(key=lambda r: r[0])
        best = [e for _, e in ranked]
        (out / "best.json").write_text(json.dumps(best, indent=1))
        return [str(out / "samples.npy"), str(out / "best.json")]


def clusters(q: Any, radius: float = CLUSTER_RADIUS) -> int:
    """Distinct solutions among configurations ``q`` ``(n, dof)``: greedy leader clustering —
    the first configuration not yet covered leads a cluster that covers every configuration
    within ``radius`` (rad, Euclidean over the joints) of it; repeat. Returns the number of
    clusters (one vectorised pass per cluster)."""
    return len(_cluster_leaders(q, radius))


_cluster_leaders = metrics.cluster_leaders


def _is_scene_file(text: Any) -> bool:
    return isinstance(text, str) and Path(text).suffix.lower() in SCENE_SUFFIXES


def _scene_arg(text: str) -> str:
    """``--scene``: a paper scene's name, or a scene file that exists."""
    import argparse

    if text in SCENES:
        return text
    if not _is_scene_file(text):
        raise argparse.ArgumentTypeError(
            f"expected one of {', '.join(SCENES)} or a scene file (.json, .yaml, .yml), "
            f"got {text!r}"
        )
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"expected an existing scene file, got {text!r}")
    return text


def _reach(observation: Observation) -> Reach:
    if not isinstance(observation, Reach):
        raise v.fail("observation", "a reach observation (Reach)", type(observation).__name__)
    return observation


#: The reach domain with the paper's settings.
DOMAIN = ReachDomain()

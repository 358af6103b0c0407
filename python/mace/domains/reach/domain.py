"""The reach domain: the paper's Table-2 protocol on the wall, window and box scenes.

Observations: the scenes of :attr:`ReachDomain.scenes` (:mod:`mace.tasks.scenes`), each an
end-effector target among box obstacles. Task: :class:`mace.tasks.ReachTask`
(``1[collision-free] · exp(−‖ee − target‖)``). Prior: the shipped ``panda-ik`` model
conditioned on the scene's target (``mace.priors.load("panda-ik", target=...)``).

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
from mace import baselines, data, plots, priors
from mace.domains._base import Domain, Observation, Run, file_part
from mace.domains._common import count_arg, real_arg
from mace.schedule import Schedule
from mace.tasks import ReachTask, Scene, scenes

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
#: subset-simulation population (greedy leader clustering, in score order).
CLUSTER_RADIUS = 0.5
#: The paper's scenes, by the name the CLI, :mod:`mace.tasks.scenes` and ``Scene.name`` use.
SCENES = ("wall", "window", "box")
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

    observation_help: ClassVar[str] = (
        'FILE: a scene as JSON or YAML, {"name": ..., "target": [x, y, z], "base_position": '
        '[x, y, z], "boxes": [{"center": [..], "size": [..] (full edges), "quat_xyzw": [..]}]}; '
        "see mace.data.read_scene."
    )

    def add_arguments(self, parser: Any, command: str) -> None:
        if command in ("demo", "eval"):
            default = "wall" if command == "demo" else "all three"
            parser.add_argument("--scene", choices=SCENES, default=None, help=f"default {default}")
        parser.add_argument(
            "--batches",
            type=count_arg(1, MAX_COUNTS["batches"]),
            default=None,
            help=f"evaluation batches (default {self.batches}, at most {MAX_COUNTS['batches']})",
        )
        parser.add_argument(
            "--batch-size",
            type=count_arg(1, MAX_COUNTS["batch_size"]),
            default=None,
            help=f"configurations per batch (default {self.batch_size}, at most "
            f"{MAX_COUNTS['batch_size']}; batches x batch size at most {MAX_DRAWN})",
        )
        parser.add_argument(
            "--restarts",
            type=count_arg(1, MAX_COUNTS["restarts"]),
            default=None,
            help=f"numerical solver restarts (default {self.restarts}, at most "
            f"{MAX_COUNTS['restarts']})",
        )
        parser.add_argument(
            "--refine-starts",
            type=count_arg(1, MAX_COUNTS["refine_starts"]),
            default=None,
            help=f"starts of the refinement (default {self.refine_starts}, at most "
            f"{MAX_COUNTS['refine_starts']})",
        )
        parser.add_argument(
            "--tol",
            type=real_arg(0.0, lo_open=True),
            default=None,
            help=f"solver tolerance, m (default {self.tol:g})",
        )
        parser.add_argument(
            "--mace-restarts",
            type=count_arg(1, MAX_COUNTS["mace_restarts"]),
            default=None,
            help=f"independent MACE tunings, the best kept (default {self.mace_restarts}, at "
            f"most {MAX_COUNTS['mace_restarts']})",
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
        )
        return d, {}

    def __post_init__(self) -> None:
        for s in self.scenes:
            v.choice("scene", s, SCENES)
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
        if observation is None:
            return priors.load("panda-ik")
        sc = _reach(observation).scene
        return priors.load("panda-ik", target=sc.target, base_position=sc.robot.base_position)

    def observations(self, n: int, seed: int = 0) -> list[Observation]:
        n = v.positive_int("n", n)
        seed = v.nonneg_int("seed", seed)
        if n > len(self.scenes):
            raise v.fail("n", f"at most {len(self.scenes)} (the scenes {self.scenes})", n)
        out: list[Observation] = []
        for name in self.scenes[:n]:
            sc = scenes.get(name)
            out.append(Reach(name=f"scene {name}", group=name, seed=seed, scene=sc))
        return out

    def task(self, observation: Observation) -> ReachTask:
        return ReachTask.from_scene(_reach(observation).scene)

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
        ok = np.all(np.isfinite(flat), axis=1)
        dist = np.full(len(flat), np.inf)
        free = np.zeros(len(flat), dtype=bool)
        if ok.any():
            r = task.check(flat[ok])
            dist[ok] = np.linalg.norm(np.asarray(r.ee, dtype=np.float64) - task.target, axis=1)
            free[ok] = ~np.asarray(r.collides)
        dist, free, ok = dist.reshape(b, n), free.reshape(b, n), ok.reshape(b, n)
        masked = np.where(free, dist, np.inf)
        best = masked.argmin(axis=1)
        return {
            "q": q,
            "dist": dist,
            "free": free,
            "valid": ok,
            "best": best,
            "best_dist": masked[np.arange(b), best],
        }

    def sample_metrics(self, samples: Any, observation: Observation) -> dict[str, float]:
        a = self._answers(samples, self.task(observation))
        best = a["best_dist"]
        finite = best[np.isfinite(best)]
        valid = a["valid"]
        nvalid = max(int(valid.sum()), 1)
        score = np.where(a["free"], np.exp(-np.where(np.isfinite(a["dist"]), a["dist"], 0)), 0.0)
        answers_only = a["q"].shape[1] == 1  # a solver's answers, not a model's draw
        return {
            f"solved (≤ {self.tol * 1000:g} mm)": float(bool(np.any(best <= self.tol))),
            "ee dist mean (m)": float(finite.mean()) if finite.size else math.nan,
            "ee dist std (m)": float(finite.std()) if finite.size else math.nan,
            "answers (frac)": finite.size / len(best),
            f"within {self.tol * 1000:g} mm": float(np.mean(best <= self.tol)),
            "free frac (samples)": math.nan if answers_only else float(a["free"].sum() / nvalid),
            "mean score": math.nan if answers_only else float(score[valid].sum() / nvalid),
        }

    def tune_kwargs(self, method: str) -> dict[str, Any]:
        return {"restarts": self.mace_restarts} if method == "mace" else {}

    def population_metrics(self, population: Any, observation: Observation) -> dict[str, float]:
        """The population's size and mean score, the fraction within ``tol`` (1 mm) and the
        number of distinct joint-space clusters it covers (:func:`clusters`)."""
        row = super().population_metrics(population, observation)
        q = np.asarray(torch.as_tensor(population).detach().cpu().double())
        a = self._answers(q[None], self.task(observation))
        ok = a["free"][0] & (a["dist"][0] <= self.tol)
        row[f"pop. within {self.tol * 1000:g} mm"] = float(ok.mean())
        row["pop. clusters"] = float(clusters(q))
        return row

    def best_configurations(self, samples: Any, observation: Observation) -> np.ndarray:
        """``(batches, dof)``: each batch's best collision-free configuration (NaN rows for
        batches without one)."""
        a = self._answers(samples, self.task(observation))
        q = a["q"][np.arange(len(a["best"])), a["best"]].copy()
        q[~np.isfinite(a["best_dist"])] = np.nan
        return q

    def baseline(
        self, method: str, observation: Observation, task: Any, seed: int, runs: Mapping[str, Run]
    ) -> Run:
        dof = task.robot.dof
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
                masked = np.where(a["free"][i], a["dist"][i], np.inf)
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
                )
                # a failed refinement keeps the better of its free end point and MACE's sample
                if s.q is not None and s.distance <= masked[order[0]]:
                    answers[i, 0] = s.q
                else:
                    answers[i, 0] = a["q"][i, order[0]]
            # drawing and checking the tuned model's batches is part of this method's time
            return Run(method, answers, mace_run.draw_s + time.perf_counter() - t0)
        return super().baseline(method, observation, task, seed, runs)

    def describe(self, observation: Observation, schedule: Schedule) -> str:
        return (
            f"reach, {observation.name}: tuned {schedule.describe()}; "
            f"{self.batches} batches x {self.batch_size}; numerical: DLS, {self.restarts} "
            f"restarts, tol {self.tol * 1000:g} mm"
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
            within = self.sample_metrics(r.samples, o)[f"within {self.tol * 1000:g} mm"]
            title = (
                f"{sc.name}: {what} — best of {self.batch_size} in {len(q)} batches "
                f"({within:.0%} of {self.batches} within {self.tol * 1000:g} mm)"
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
            q = np.asarray(torch.as_tensor(pop).detach().cpu().double())
            lead = _cluster_leaders(q)[:4]
            title = (
                f"{sc.name}: {self.label(m)} population — {len(lead)} of its "
                f"{clusters(q)} distinct solutions (free, within 1 cm; {len(q)} samples)"
            )
            fig, _ = plots.plot_arms(checker, q[lead], sc.target, title=title)
            files.append(plots.save(fig, out / f"{prefix}population-{file_part(m)}.png"))
        files += self.score_figures(runs, out, f"reach, {sc.name}", prefix=prefix)
        return files

    def load_observation(self, path: str | Path, **options: Any) -> Observation:
        """A scene (target, boxes, robot base) from JSON or YAML (:func:`mace.data.read_scene`)."""
        sc = data.read_scene(path)
        return Reach(name=f"scene {sc.name}", group=sc.name, scene=sc)

    def save_samples(self, samples: Any, observation: Observation, out: Path) -> list[str]:
        import json

        out.mkdir(parents=True, exist_ok=True)
        q = np.asarray(samples, dtype=np.float64)
        np.save(out / "samples.npy", q.reshape(-1, q.shape[-1]).astype(np.float32))
        a = self._answers(q, self.task(observation))
        best = [
            {"q": a["q"][i, a["best"][i]].tolist(), "ee distance (m)": float(d)}
            for i, d in enumerate(a["best_dist"])
            if math.isfinite(d)
        ]
        best.sort(key=lambda r: r["ee distance (m)"])
        (out / "best.json").write_text(json.dumps(best, indent=1))
        return [str(out / "samples.npy"), str(out / "best.json")]


def clusters(q: Any, radius: float = CLUSTER_RADIUS) -> int:
    """Distinct solutions among configurations ``q`` ``(n, dof)``: greedy leader clustering —
    the first configuration not yet covered leads a cluster that covers every configuration
    within ``radius`` (rad, Euclidean over the joints) of it; repeat. Returns the number of
    clusters (one vectorised pass per cluster)."""
    return len(_cluster_leaders(q, radius))


def _cluster_leaders(q: Any, radius: float = CLUSTER_RADIUS) -> list[int]:
    x = torch.as_tensor(np.asarray(q, dtype=np.float64)).reshape(len(q), -1)
    left = torch.ones(len(x), dtype=torch.bool)
    leaders = []
    while bool(left.any()):
        i = int(torch.nonzero(left)[0])
        leaders.append(i)
        left &= (x - x[i]).norm(dim=1) > radius
    return leaders


def _reach(observation: Observation) -> Reach:
    if not isinstance(observation, Reach):
        raise v.fail("observation", "a reach observation (Reach)", type(observation).__name__)
    return observation


#: The reach domain with the paper's settings.
DOMAIN = ReachDomain()

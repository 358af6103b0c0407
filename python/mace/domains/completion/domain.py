"""The completion domain: held-out boxes cut by random planes, the shipped ``boxes`` prior.

Observations: observation ``i`` of ``observations(n, seed)`` is a box
(``mace.data.boxes(1, seed=rng_box)``) cut by ``mace.data.random_cut(box, seed=rng_cut)``,
its two generators the children 0 and 1 of its own seed sequence, derived from
(``"completion"``, seed, i) alone and disjoint from every training seed
(:func:`mace.domains._common.observation_sequence`): any seed in [0, 2**64) costs the same.
With ``observation="view"`` (``mace demo|eval completion --views``) the same boxes are seen
by a virtual depth camera instead, drawn from child 2 (:func:`view_camera`: 160 × 120
pixels, 50° field of view, 2 m from the box's centre, from a random direction 10°–60° above
the horizon, depth noise 2 mm; the partial cloud is what it measures,
:func:`mace.data.depth_view`, cut to a random :data:`VIEW_POINTS` of its points).
Task: :class:`mace.tasks.CompletionTask` — the seed's ``exp(−τ·CD_k(cut sample, partial))``
with k = 5, τ = 0.1; a scan read from a file without its cut plane is scored with the
one-sided Chamfer from the observation to the whole sample (see
:class:`~mace.tasks.CompletionTask`). A view (held out, or a depth image read with
``mace infer completion --depth FILE --camera FILE``) is scored by
:class:`mace.tasks.ViewTask`: the same one-sided Chamfer plus, with ``free_space=True`` (the
default), the free space in front of the measured depth.
Metrics (of 256 samples): mean score; Chamfer (k = 1) to the truth of the first 64, mean and
best; diversity (mean pairwise Chamfer) of the first 16.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mace import _validate as v
from mace import data, plots, priors, tasks
from mace._samples import points_of
from mace.data.io import LargeCloudWarning, subsample
from mace.domains import _objects
from mace.domains._base import Domain, Observation, Run, file_part
from mace.domains._common import (
    SUBSET_FITS,
    CloudDomainMixin,
    cloud_metrics,
    observation_rngs,
    observation_seed,
    real_arg,
    save_clouds,
    seeded_sample,
)
from mace.errors import InputError
from mace.schedule import Schedule

__all__ = [
    "DOMAIN",
    "LEVEL",
    "OBJECTS_LEVEL",
    "OBJECTS_VIEW_LEVEL",
    "OBJECT_VIEWS",
    "MAX_OBSERVED_POINTS",
    "SCHEDULE",
    "VIEW_LEVEL",
    "VIEW_POINTS",
    "CompletionDomain",
    "CutBox",
    "ViewedBox",
    "view_camera",
]

#: The level of the event S ≥ level that ``method="subset"`` conditions on, by the rule of
#: ``scripts/domain_levels.py``: the largest level whose prior probability is ≥ 1e-3 on 95%
#: of held-out observations (the 20 observations of seed 0 × 20,000 prior draws: the 5th
#: percentile of the per-observation (1 − 1e-3) quantiles is 0.4732; their median 0.716).
#: (On the held-out stream before observations had seeds of their own it was 0.57.)
LEVEL = 0.47
#: The level of a view's event (:class:`ViewedBox`; the score is another one,
#: :class:`mace.tasks.ViewTask`), by the same rule on the 20 views of seed 0 × 20,000 prior
#: draws: the 5th percentile of the per-view (1 − 1e-3) quantiles is 0.5952, their median
#: 0.727.
VIEW_LEVEL = 0.59
#: The levels of a folder prior's held-out objects (``prior_source="objects"`` or ``data``),
#: plane cuts and views, by the same rule on the shipped ``objects`` prior
#: (``scripts/domain_levels.py --domains objects objects-views``): cuts, 10 observations ×
#: 4096 draws, 5th percentile 0.0122 (median 0.158); views, 20 × 10,000, 5th percentile
#: 0.0187 (median 0.080, min 0.0004). The objects' scores spread over two decades from one
#: observation to the next (their Chamfer sums are larger than the boxes'), so a level that
#: holds on 95% of them is loose on most: ``benches/objects.py`` conditions each view on the
#: 99th percentile of its own prior scores instead.
OBJECTS_LEVEL = 0.01
OBJECTS_VIEW_LEVEL = 0.01
#: Observations per held-out object: observation ``i`` of a folder prior's objects is
#: held-out object ``i // OBJECT_VIEWS``, cut or seen from observation ``i``'s own seed.
OBJECT_VIEWS = 2
#: The objects' camera distance, in prior units (the median object's radius is 1; 50° of
#: view at 3.5 spans ±1.6, the largest training object's radius).
OBJECT_CAMERA_DISTANCE = 3.5
#: The seed's completion schedule (appendix C), with :data:`LEVEL`.
SCHEDULE = Schedule(
    steps=4000, samples=256, resample_every=128, batch=128, quantile=1 / 32, lr=1e-3, level=LEVEL
)

#: The most points of an observed cloud that :meth:`CompletionDomain.load_observation` keeps
#: (``mace infer completion``): a bigger scan is cut to a random subset of this many points
#: (seeded, the same file gives the same subset), with a warning. The samples have 2048
#: points; 8192 observed points keep a tuning step's cost near the held-out observations'
#: (a 10^6-point scan made ``infer --steps 1`` run for minutes).
MAX_OBSERVED_POINTS = 8192


@dataclass(frozen=True)
class CutBox(Observation):
    """A partial cloud ``(M, 3)`` and the plane that cut it (None for a real scan)."""

    partial: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]
    plane: data.Plane | None = None


#: The most points of a held-out view that its task compares (a seeded random subset of
#: the pixels with a return): about the density of the prior's 2048-point clouds on the
#: half of a box a camera sees, as a plane cut's partial cloud has it (a box near the camera
#: gives over 6000 returns, and the one-sided Chamfer, a sum over the observed points, would
#: grow with them).
VIEW_POINTS = 1024


@dataclass(frozen=True)
class ViewedBox(CutBox):
    """A depth camera's view: ``partial`` holds the points its task compares (at most
    :data:`VIEW_POINTS` of a held-out view's, :data:`MAX_OBSERVED_POINTS` of a file's), no
    plane."""

    view: data.DepthView | None = field(default=None, repr=False)


def view_camera(
    seed: int | np.random.Generator, target: Any = (0.0, 0.0, 0.0), distance: float = 2.0
) -> data.Camera:
    """The held-out views' camera: 160 × 120 pixels, 50° horizontal field of view,
    ``distance`` (2 m) from ``target`` (the box's centre), looking at it from a direction at
    a uniform azimuth and 10°–60° above the horizon, 2 mm depth noise (its own seed), all
    drawn from ``seed`` (a generator, or an integer) alone."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng([seed, 0x5EE])
    azimuth = rng.uniform(-np.pi, np.pi)
    elevation = np.radians(rng.uniform(10.0, 60.0))
    direction = np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )
    target = np.asarray(target, dtype=np.float64)
    return data.Camera.look_at(
        target + float(distance) * direction,
        target,
        fov=50.0,
        noise=0.002,
        seed=int(rng.integers(2**31)),
    )


@dataclass(frozen=True)
class CompletionDomain(CloudDomainMixin, Domain):
    """Point-cloud completion (see the module doc).

    Attributes:
        k, tau: of the Chamfer score (seed: 5, 0.1).
        draws: samples drawn per model for the metrics.
        subset_fit: the model ``method="subset"`` fits to its population
            (:meth:`subset_model`): ``"kernel"`` (the default), a kernel density with one
            component per member (:class:`mace.models.LatentKernelVAE`), or ``"mixture"``,
            a latent mixture of ``components`` Gaussians fitted by k-means and Adam steps.
        components: the mixture's components when ``subset_fit="mixture"``.
        observation: ``"cut"`` (the seed's plane cuts) or ``"view"`` (depth-camera views)
            for the held-out observations.
        free_space: whether a view's task uses the free space in front of the measured
            depth (:class:`mace.tasks.ViewTask`).
    """

    name: ClassVar[str] = "completion"
    title: ClassVar[str] = "point-cloud completion: a whole box from a partial cloud"
    schedule: ClassVar[Schedule] = SCHEDULE
    methods: ClassVar[tuple[str, ...]] = ("prior", "mace", "subset")
    baselines: ClassVar[tuple[str, ...]] = ("retrieval",)
    sample_distance: ClassVar[str] = "chamfer"

    k: int = 5
    tau: float = 0.1
    draws: int = 256
    subset_fit: str = "kernel"
    components: int = 8
    #: The prior: the shipped ``"boxes"`` or a shape prior's file (``mace train shapes``'
    #: ``OUT/shapes.pt``; ``--prior PATH``), :func:`mace.priors.load`.
    prior_source: str = "boxes"
    #: The folder a ``mace train shapes`` prior was trained on: the held-out observations are
    #: then its held-out objects (:mod:`mace.domains._objects`; the shipped ``"objects"``
    #: prior finds pybullet_data's ``random_urdfs`` itself), and ``"retrieval"`` searches its
    #: training objects.
    data: str | None = None
    observation: str = "cut"
    free_space: bool = True
    #: ``mace infer completion`` reads a depth image (--depth, --camera) instead of a cloud.
    observation_required: ClassVar[bool] = False

    observation_help: ClassVar[str] = (
        "FILE: a partial cloud, .ply / .pcd / .xyz / .npy. Give the cut plane with --plane "
        "NX NY NZ OFFSET (kept side: normal · p > offset) if it is known; without it the score "
        "is exp(-tau * one-sided Chamfer from the scan to the whole sample). A cloud of more "
        f"than {MAX_OBSERVED_POINTS} points is cut to a random {MAX_OBSERVED_POINTS} of them "
        "(with a warning). Or, instead: --depth FILE (a 16-bit PNG or an .npy in metres) "
        "with --camera FILE (JSON: fx, fy, cx, cy, depth_scale; see mace.data.read_depth)."
    )

    def __post_init__(self) -> None:
        for name in ("k", "draws", "components"):
            v.positive_int(name, getattr(self, name))
        v.positive_real("tau", self.tau)
        v.choice("subset_fit", self.subset_fit, SUBSET_FITS)
        v.choice("observation", self.observation, ("cut", "view"))
        if not isinstance(self.free_space, (bool, np.bool_)):
            raise v.fail("free_space", "True or False", self.free_space)

    def add_arguments(self, parser: Any, command: str) -> None:
        if command == "infer":
            parser.add_argument(
                "--plane",
                nargs=4,
                type=real_arg(),
                default=None,
                metavar=("NX", "NY", "NZ", "OFFSET"),
                help="the cut plane of the scan, if known",
            )
            parser.add_argument(
                "--depth",
                default=None,
                metavar="FILE",
                help="a depth image instead of --observation: a 16-bit PNG or an .npy in metres",
            )
            parser.add_argument(
                "--camera",
                default=None,
                metavar="FILE",
                help="with --depth: the camera's JSON (fx, fy, cx, cy, depth_scale, optional "
                "position and quaternion)",
            )
        else:
            parser.add_argument(
                "--views",
                action="store_true",
                help="held-out observations are depth-camera views instead of plane cuts",
            )
            parser.add_argument(
                "--data",
                default=None,
                metavar="DIR",
                help="the folder --prior was trained on (mace train shapes): the held-out "
                "observations are its held-out objects",
            )
        parser.add_argument(
            "--no-free-space",
            action="store_true",
            help="a view's score ignores the free space in front of the measured depth",
        )

    def from_arguments(self, args: Any, command: str) -> tuple[Domain, dict[str, Any]]:
        d = self.configured(
            observation="view" if getattr(args, "views", False) else None,
            data=getattr(args, "data", None),
            free_space=False if getattr(args, "no_free_space", False) else None,
        )
        options: dict[str, Any] = {}
        plane = getattr(args, "plane", None)
        if plane is not None:
            options["plane"] = (plane[:3], plane[3])
        for name in ("depth", "camera"):
            if getattr(args, name, None) is not None:
                options[name] = getattr(args, name)
        return d, options

    def prior(self, observation: Observation | None = None) -> Any:
        return priors.load(self.prior_source)

    @property
    def objects(self) -> bool:
        """Whether the held-out observations are a folder prior's objects (``data`` given, or
        the shipped ``"objects"`` prior)."""
        return self.data is not None or self.prior_source == _objects.OBJECTS_PRIOR

    def schedule_for(self, observation: Observation) -> Schedule:
        """The seed's schedule; a view's event has its own level (:data:`VIEW_LEVEL`), a
        folder prior's objects theirs (:data:`OBJECTS_LEVEL`, :data:`OBJECTS_VIEW_LEVEL`)."""
        view = isinstance(observation, ViewedBox)
        if self.objects:
            return self.schedule.replace(level=OBJECTS_VIEW_LEVEL if view else OBJECTS_LEVEL)
        return self.schedule.replace(level=VIEW_LEVEL) if view else self.schedule

    def observations(self, n: int, seed: int = 0) -> list[Observation]:
        """``n`` held-out boxes, each cut by a random plane; observation ``i`` is made from
        its own seed sequence of (``"completion"``, ``seed``, ``i``) (see the module doc)."""
        n = v.positive_int("n", n)
        seed = observation_seed(seed)
        if self.objects:
            return [self._object(seed, i) for i in range(n)]
        out: list[Observation] = []
        for i in range(n):
            box_rng, cut_rng, view_rng = observation_rngs(self.name, seed, i, 3)
            clouds, params = data.boxes(1, seed=box_rng, return_params=True)
            truth = clouds[0]
            if self.observation == "view":
                out.append(_view(truth, params, seed, i, view_rng))
                continue
            partial, plane = data.random_cut(truth, seed=cut_rng)
            out.append(
                CutBox(
                    name=f"box {i} of seed {seed}",
                    group="cut boxes",
                    truth=truth,
                    seed=seed,
                    index=i,
                    partial=partial,
                    plane=plane,
                )
            )
        return out

    def _object(self, seed: int, i: int) -> CutBox:
        """Observation ``i`` of ``seed`` of a folder prior: held-out object
        ``i // OBJECT_VIEWS``, cut by a random plane or seen by :func:`view_camera` at
        :data:`OBJECT_CAMERA_DISTANCE`, from observation ``i``'s own generators."""
        _, cut_rng, view_rng = observation_rngs(self.name, seed, i, 3)
        obj = _objects.heldout_object(self.prior_source, i // OBJECT_VIEWS, self.data)
        what = f"object {obj.file} ({i % OBJECT_VIEWS + 1} of {OBJECT_VIEWS})"
        if self.observation == "cut":
            partial, plane = data.random_cut(obj.truth, seed=cut_rng)
            return CutBox(name=f"{what} of seed {seed}", group="cut objects", truth=obj.truth,
                          seed=seed, index=i, partial=partial, plane=plane)  # fmt: skip
        camera = view_camera(view_rng, distance=OBJECT_CAMERA_DISTANCE)
        view = data.depth_view(obj.mesh, camera)
        return _viewed(view, obj.truth, f"{what} of seed {seed}, view", "viewed objects",
                       seed, i, view_rng)  # fmt: skip

    def baseline(
        self, method: str, observation: Observation, task: Any, seed: int, runs: Mapping[str, Run]
    ) -> Run:
        """``"retrieval"``: the training objects of a folder prior ranked by the one-sided
        Chamfer from the observation (the task's, without its free-space term), best first
        (:attr:`draws` of them) — the nearest-neighbour baseline a completion must beat."""
        if method != "retrieval":
            return super().baseline(method, observation, task, seed, runs)
        if not self.objects:
            raise v.fail("methods", "retrieval only on a folder prior's objects (data=DIR or "
                         "the 'objects' prior)", method)  # fmt: skip
        import time

        import torch

        t0 = time.perf_counter()
        train = _objects.training_clouds(self.prior_source, self.data)
        o = _cut(observation)
        if isinstance(o, ViewedBox) and o.view is not None:
            judge: Any = tasks.ViewTask(o.view, k=self.k, tau=self.tau, free_space=False,
                                        points=o.partial)  # fmt: skip
        else:
            judge = tasks.CompletionTask(o.partial, o.plane, k=self.k, tau=self.tau)
        score = torch.as_tensor(judge.score(train)).double()
        order = torch.argsort(score, descending=True, stable=True)[: self.draws]
        picked = torch.from_numpy(np.ascontiguousarray(train[order.numpy()]))
        return Run(method, picked, time.perf_counter() - t0)

    def task(self, observation: Observation) -> tasks.CompletionTask | tasks.ViewTask:
        o = _cut(observation)
        if isinstance(o, ViewedBox) and o.view is not None:
            return tasks.ViewTask(
                o.view,
                k=self.k,
                tau=self.tau,
                free_space=self.free_space,
                points=o.partial,
            )
        return tasks.CompletionTask(o.partial, o.plane, k=self.k, tau=self.tau)

    def draw(self, model: Any, observation: Observation, seed: int) -> Any:
        return seeded_sample(model, self.draws, seed)

    def sample_metrics(self, samples: Any, observation: Observation) -> dict[str, float]:
        points = points_of(samples)
        return cloud_metrics(self.task(observation).score(samples), points, observation.truth)

    def describe(self, observation: Observation, schedule: Schedule) -> str:
        o = _cut(observation)
        return (
            f"completion, {o.name}: {len(o.partial)} observed points, tuned {schedule.describe()}"
        )

    def figures(self, observation: Observation, runs: Mapping[str, Run], out: Path) -> list[str]:
        o = _cut(observation)
        files = []
        if o.truth is not None:
            fig, _ = plots.plot_clouds(
                o.truth,
                observation=o.partial,
                suptitle=f"ground truth ({o.name}) with the observation ({len(o.partial)} points)",
            )
        else:
            fig, _ = plots.plot_clouds(
                o.partial[None], suptitle=f"observation ({o.name}, {len(o.partial)} points)"
            )
        files.append(plots.save(fig, out / "truth.png"))
        task = self.task(o)
        for m, r in runs.items():
            if r.samples is None:
                continue
            score = float(task.score(r.samples).mean())
            what = "prior" if m == "prior" else f"posterior ({self.label(m)})"
            fig, _ = plots.plot_clouds(
                r.samples,
                observation=o.partial,
                suptitle=f"{what}: 8 samples, mean score {score:.3f}",
            )
            name = {"prior": "prior", "mace": "posterior"}.get(m, f"posterior-{file_part(m)}")
            files.append(plots.save(fig, out / f"{name}.png"))
        for m, pop, level in self.populations(runs):
            fig, _ = plots.plot_clouds(
                pop,
                observation=o.partial,
                suptitle=f"{self.label(m)} population: 8 of {len(pop)} samples of the prior "
                f"given score ≥ {level:.3g}",
            )
            files.append(plots.save(fig, out / f"population-{file_part(m)}.png"))
        files += self.score_figures(runs, out, f"completion, {o.name}")
        return files

    def view_arrays(self, observation: Observation, out: Path) -> dict[str, Any]:
        o = _cut(observation)
        arrays: dict[str, Any] = {"observation": o.partial}
        if o.truth is not None:
            arrays["truth"] = o.truth
        if o.plane is not None:
            arrays["plane"] = np.array([*o.plane.normal, o.plane.offset])
        view = getattr(o, "view", None)
        if view is not None:
            cam = view.camera
            arrays["camera"] = np.array([*cam.position, *cam.quaternion])
        return arrays

    def load_observation(
        self,
        path: str | Path | None,
        plane: Any = None,
        *,
        max_points: int = MAX_OBSERVED_POINTS,
        depth: str | Path | None = None,
        camera: str | Path | None = None,
        **options: Any,
    ) -> Observation:
        """A partial cloud from a .ply / .pcd / .xyz / .npy file. ``plane`` — a
        :class:`mace.data.Plane` or ``(normal, offset)`` — is the cut that produced it, when
        known; without it the score is the one-sided Chamfer from the scan to the sample.
        A cloud of more than ``max_points`` points (:data:`MAX_OBSERVED_POINTS`) is cut to a
        random ``max_points`` of them (the same file gives the same subset), with a warning
        on stderr; reading a file over 16 MB says so first.

        Or, with ``path=None``, a depth image ``depth`` (16-bit PNG or .npy) and its camera
        file ``camera`` (:func:`mace.data.read_depth`): a :class:`ViewedBox`, scored by
        :class:`mace.tasks.ViewTask`."""
        max_points = v.positive_int("max_points", max_points)
        if depth is not None or camera is not None or path is None:
            return self._load_view(path, plane, depth, camera, max_points, options)
        if plane is not None and not isinstance(plane, data.Plane):
            normal, offset = plane
            plane = data.Plane(np.asarray(normal, dtype=np.float64), float(offset))
        path = Path(path)
        try:
            size = path.stat().st_size if path.is_file() else 0
        except OSError:
            size = 0
        if size > 16 * 2**20:
            print(f"reading {path} ({size / 2**20:.0f} MB) ...", file=sys.stderr, flush=True)
        with warnings.catch_warnings():  # a big cloud is cut below, saying so
            warnings.simplefilter("ignore", LargeCloudWarning)
            partial = data.read_cloud(path, **options)
        if len(partial) > max_points:  # the subset read_cloud(max_points=...) keeps
            print(
                f"warning: {path.name}: {len(partial)} points, more than the {max_points} "
                f"mace tunes to: using a random {max_points} of them",
                file=sys.stderr,
                flush=True,
            )
            partial = subsample(partial, max_points, options.get("seed", 0))
        return CutBox(name=path.name, group="observed", partial=partial, plane=plane)

    def _load_view(
        self,
        path: Any,
        plane: Any,
        depth: Any,
        camera: Any,
        max_points: int,
        options: dict[str, Any],
    ) -> ViewedBox:
        if path is not None:
            raise InputError("--observation: give either a cloud file or --depth, not both")
        if depth is None:
            raise InputError("--observation: expected a cloud file, or --depth FILE --camera FILE")
        if camera is None:
            raise InputError("--camera: expected the camera's JSON file with --depth")
        if plane is not None:
            raise InputError("--plane: a depth image has no cut plane")
        if options:
            raise InputError(f"{next(iter(options))}: not an option of a depth image")
        view = data.read_depth(depth, camera)
        partial = view.points
        if len(partial) > max_points:
            partial = subsample(partial, max_points, 0)
        return ViewedBox(name=Path(depth).name, group="observed", partial=partial, view=view)

    def save_samples(self, samples: Any, observation: Observation, out: Path) -> list[str]:
        return save_clouds(samples, out)


def _view(
    truth: np.ndarray, params: data.BoxParams, seed: int, i: int, rng: np.random.Generator
) -> ViewedBox:
    """Held-out box ``params`` (its cloud ``truth``), observation ``i`` of ``seed``, seen by
    :func:`view_camera` drawn from ``rng``."""
    centre = (0.0, 0.0, float(params.size[0, 2]) / 2)
    view = data.depth_view(data.box_mesh(params), view_camera(rng, centre))
    return _viewed(view, truth, f"box {i} of seed {seed}, view", "viewed boxes", seed, i, rng)


def _viewed(
    view: data.DepthView,
    truth: np.ndarray,
    name: str,
    group: str,
    seed: int,
    i: int,
    rng: np.random.Generator,
) -> ViewedBox:
    """A held-out view: its returns cut to a random :data:`VIEW_POINTS` of them."""
    partial = view.points
    if len(partial) > VIEW_POINTS:
        partial = subsample(partial, VIEW_POINTS, int(rng.integers(2**63)))
    if len(partial) == 0:
        raise InputError(f"{name}: the camera saw nothing of the object")
    return ViewedBox(name=name, group=group, truth=truth, seed=seed, index=i, partial=partial,
                     view=view)  # fmt: skip


def _cut(observation: Observation) -> CutBox:
    if not isinstance(observation, CutBox):
        raise v.fail("observation", "a completion observation (CutBox)", type(observation).__name__)
    return observation


#: The completion domain with the paper's settings.
DOMAIN = CompletionDomain()

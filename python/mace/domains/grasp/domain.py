"""The grasping domain: held-out procedural airplanes grasped by five fingers.

Observations: observation ``i`` of ``observations(n, seed)`` is a procedural airplane (as
:func:`mace.data.airplanes` makes them, in its canonical pose, as ShapeNet's test objects
are), its shape and its 2048 surface points drawn from the children 0 and 1 of its own seed
sequence, derived from (``"grasp"``, seed, i) alone and disjoint from every training seed
(:func:`mace.domains._common.observation_sequence`): any seed in [0, 2**64) costs one
airplane. Each is grasped with every finger layout of :attr:`GraspDomain.layouts`:
``"default"`` (the training layout) and ``"ood"`` (a finger onto the tail, where the
training layout never had one).
Task: :class:`mace.tasks.GraspTask` (depth form, radius 0.04).
Methods: the shipped ``airplanes`` prior; MACE with the seed's schedule (T=2500, N=256, K=32,
B=128, Adam 2e-4, q=1/16, latent proxy); the CVAE baseline (``mace.baselines.load(
"airplanes-cvae")``) conditioned on the observed contacts — trained with the default layout
only, so under ``"ood"`` its condition is out of distribution.
Metrics (of 64 samples): mean grasp score; Chamfer (k = 1) to the truth, mean and best;
diversity (mean pairwise Chamfer) of the first 16.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import torch

from mace import _validate as v
from mace import baselines, data, plots, priors, tasks
from mace._samples import points_of
from mace.domains import _objects
from mace.domains._base import Domain, Observation, Run, file_part
from mace.domains._common import (
    SUBSET_FITS,
    CloudDomainMixin,
    cloud_metrics,
    count_arg,
    observation_rngs,
    observation_seed,
    save_clouds,
    seeded_sample,
)
from mace.models.cvae import contact_condition
from mace.schedule import Schedule

__all__ = ["DOMAIN", "LAYOUTS", "LEVEL", "OBJECTS_LEVEL", "SCHEDULE", "Grasp", "GraspDomain"]

#: The seed's grasping schedule (appendix A).
#: The level of the event S ≥ level that ``method="subset"`` conditions on, by the rule of
#: ``scripts/domain_levels.py``: the largest level whose prior probability is ≥ 1e-3 on 95%
#: of held-out observations (the 20 airplanes of seed 0 × both layouts × 20,000 prior draws:
#: the 5th percentile of the per-observation (1 − 1e-3) quantiles is 0.6875; their median
#: 0.763). (On the held-out stream before observations had seeds of their own it was 0.53.)
LEVEL = 0.68
#: The level of a folder prior's held-out objects (``prior_source="objects"`` or ``data``),
#: by the same rule on the shipped ``objects`` prior (``scripts/domain_levels.py --domains
#: grasp-objects``, 10 objects × both layouts × 4096 draws: the 5th percentile of the
#: quantiles is 0.0545, their median 0.486).
OBJECTS_LEVEL = 0.05
SCHEDULE = Schedule(
    steps=2500, samples=256, resample_every=32, batch=128, quantile=1 / 16, lr=2e-4, level=LEVEL
)
#: The finger layouts of the experiments.
LAYOUTS = ("default", "ood")
#: The most samples per method and object of ``mace eval grasp --samples``.
MAX_DRAWS = 4096


@dataclass(frozen=True)
class Grasp(Observation):
    """A grasp: the layout's finger directions and, for a real grasp read from a file, the
    observed contacts (:class:`mace.data.Contacts`; None when ``truth`` is grasped)."""

    layout: Any = "default"
    radius: float = 0.04
    contacts: Any = field(default=None, repr=False)
    #: ``(vertices, faces)`` of a folder prior's held-out object: the fingers close on the
    #: mesh itself (None: on ``truth``, the cloud).
    mesh: Any = field(default=None, repr=False)


@dataclass(frozen=True)
class GraspDomain(CloudDomainMixin, Domain):
    """Shape from grasping (see the module doc).

    Attributes:
        layouts: finger layouts of the observations (``"default"``, ``"ood"``).
        draws: samples drawn per model for the metrics.
        radius: finger radius.
        subset_fit: the model ``method="subset"`` fits to its population
            (:meth:`subset_model`): ``"kernel"`` (the default), a kernel density with one
            component per member (:class:`mace.models.LatentKernelVAE`), or ``"mixture"``,
            a latent mixture of ``components`` Gaussians fitted by k-means and Adam steps.
        components: the mixture's components when ``subset_fit="mixture"``.
    """

    name: ClassVar[str] = "grasp"
    title: ClassVar[str] = "shape from grasping: an airplane from five finger contacts"
    schedule: ClassVar[Schedule] = SCHEDULE
    methods: ClassVar[tuple[str, ...]] = ("prior", "mace", "subset", "cvae")
    baselines: ClassVar[tuple[str, ...]] = ("cvae",)
    sample_distance: ClassVar[str] = "chamfer"
    eval_observations: ClassVar[int] = 20

    layouts: tuple[str, ...] = ("default",)
    draws: int = 64
    subset_fit: str = "kernel"
    components: int = 8
    #: The prior: the shipped ``"airplanes"`` or a shape prior's file (``mace train shapes``'
    #: ``OUT/shapes.pt``; ``--prior PATH``), :func:`mace.priors.load`.
    prior_source: str = "airplanes"
    radius: float = 0.04
    #: The folder a ``mace train shapes`` prior was trained on: the held-out observations are
    #: then its held-out objects, the fingers closing on their meshes
    #: (:mod:`mace.domains._objects`; the shipped ``"objects"`` prior finds pybullet_data's
    #: ``random_urdfs`` itself). The CVAE baseline (trained on airplanes) is not run there.
    data: str | None = None

    def __post_init__(self) -> None:
        for layout in self.layouts:
            v.choice("layouts", layout, LAYOUTS)
        v.positive_int("draws", self.draws)
        v.positive_int("components", self.components)
        v.choice("subset_fit", self.subset_fit, SUBSET_FITS)
        v.positive_real("radius", self.radius)

    def label(self, method: str) -> str:
        return "CVAE" if method == "cvae" else super().label(method)

    observation_help: ClassVar[str] = (
        'FILE: finger contacts as JSON, {"fingers": "default" | "ood" | [[dx, dy, dz], ...], '
        '"radius": 0.04, "contacts": [[x, y, z] or null per finger]} (or "depths" instead of '
        '"contacts"); see mace.data.read_contacts.'
    )

    def add_arguments(self, parser: Any, command: str) -> None:
        if command in ("demo", "eval"):
            parser.add_argument(
                "--data",
                default=None,
                metavar="DIR",
                help="the folder --prior was trained on (mace train shapes): the held-out "
                "observations are its held-out objects, grasped on their meshes",
            )
        if command == "demo":
            parser.add_argument(
                "--ood", action="store_true", help="the out-of-distribution finger layout"
            )
        elif command == "eval":
            parser.add_argument(
                "--layouts",
                nargs="+",
                default=list(LAYOUTS),
                choices=LAYOUTS,
                help="finger layouts (default: both)",
            )
            parser.add_argument(
                "--samples",
                type=count_arg(1, MAX_DRAWS),
                default=None,
                help=f"samples per method and object (default {self.draws}, at most {MAX_DRAWS})",
            )

    def from_arguments(self, args: Any, command: str) -> tuple[Domain, dict[str, Any]]:
        d = self.configured(data=getattr(args, "data", None))
        if command == "demo":
            return d.configured(layouts=("ood",) if args.ood else ("default",)), {}
        if command == "eval":
            return d.configured(layouts=tuple(args.layouts), draws=args.samples), {}
        return d, {}

    def prior(self, observation: Observation | None = None) -> Any:
        return priors.load(self.prior_source)

    @property
    def objects(self) -> bool:
        """Whether the held-out observations are a folder prior's objects."""
        return self.data is not None or self.prior_source == _objects.OBJECTS_PRIOR

    def schedule_for(self, observation: Observation) -> Schedule:
        """The seed's schedule; a folder prior's objects have their level
        (:data:`OBJECTS_LEVEL`)."""
        if self.objects:
            return self.schedule.replace(level=OBJECTS_LEVEL)
        return self.schedule

    def _check_methods(self, methods: Any = None, default: Any = None) -> tuple[str, ...]:
        """As the base class; on a folder prior's objects the default leaves out the CVAE
        baseline (trained on airplanes only)."""
        if self.objects:
            if methods is None and default is None:
                default = tuple(m for m in self.methods if m != "cvae")
            elif methods is None:
                default = tuple(m for m in default if m != "cvae")
        return super()._check_methods(methods, default)

    def observations(self, n: int, seed: int = 0) -> list[Observation]:
        """``n`` held-out airplanes, each grasped with every layout of :attr:`layouts` (all
        the airplanes with the first layout, then with the next); airplane ``i`` is made from
        its own seed sequence of (``"grasp"``, ``seed``, ``i``) (see the module doc)."""
        n = v.positive_int("n", n)
        seed = observation_seed(seed)
        for layout in self.layouts:
            v.choice("layouts", layout, LAYOUTS)
        if self.objects:
            return self._objects(n, seed)
        clouds = [_heldout_airplane(seed, i) for i in range(n)]
        return [
            Grasp(
                name=f"airplane {i} of seed {seed}, {layout} fingers",
                group=f"{layout} fingers",
                truth=clouds[i],
                seed=seed,
                index=i,
                layout=layout,
                radius=self.radius,
            )
            for layout in self.layouts
            for i in range(n)
        ]

    def _objects(self, n: int, seed: int) -> list[Observation]:
        """Held-out objects ``0 .. n − 1`` (modulo their number) of a folder prior, each
        grasped with every layout, the fingers closing on its mesh. (No randomness: the
        objects are in their files' pose, as the training clouds are; ``seed`` only names
        them.)"""
        objs = [_objects.heldout_object(self.prior_source, i, self.data) for i in range(n)]
        return [
            Grasp(
                name=f"object {obj.file} of seed {seed}, {layout} fingers",
                group=f"{layout} fingers (objects)",
                truth=obj.truth,
                seed=seed,
                index=i,
                layout=layout,
                radius=self.radius,
                mesh=obj.mesh,
            )  # fmt: skip
            for layout in self.layouts
            for i, obj in enumerate(objs)
        ]

    def task(self, observation: Observation) -> tasks.GraspTask:
        o = _grasp(observation)
        if o.contacts is not None:
            return tasks.GraspTask.from_observation(o.contacts)
        truth = o.mesh if o.mesh is not None else o.truth
        return tasks.GraspTask(truth, fingers=o.layout, radius=o.radius)

    def draw(self, model: Any, observation: Observation, seed: int) -> Any:
        return seeded_sample(model, self.draws, seed)

    def sample_metrics(self, samples: Any, observation: Observation) -> dict[str, float]:
        points = points_of(samples)
        return cloud_metrics(self.task(observation).score(points), points, observation.truth)

    def baseline(
        self, method: str, observation: Observation, task: Any, seed: int, runs: Mapping[str, Run]
    ) -> Run:
        if method != "cvae":
            return super().baseline(method, observation, task, seed, runs)
        if self.objects:
            raise v.fail("methods", "no CVAE on a folder prior's objects (the baseline is "
                         "trained on airplanes)", method)  # fmt: skip
        model = _shipped_cvae()
        t0 = time.perf_counter()
        c = contact_condition(task.contacts, task.observation[1])
        gen = torch.Generator().manual_seed(seed)
        with torch.inference_mode():
            points = model.sample(c, self.draws, generator=gen)
        return Run("cvae", points, time.perf_counter() - t0)

    def describe(self, observation: Observation, schedule: Schedule) -> str:
        task = self.task(observation)
        hits = int(task.observation[1].sum())
        return (
            f"grasp, {observation.name} ({hits}/{task.fingers} touched): "
            f"tuned {schedule.describe()}"
        )

    def figures(self, observation: Observation, runs: Mapping[str, Run], out: Path) -> list[str]:
        o = _grasp(observation)
        task = self.task(o)
        fingers = (task.contacts, task.directions, task.radius)
        files = []
        if o.truth is not None:
            fig, _ = plots.plot_clouds(
                o.truth, fingers=fingers, suptitle=f"ground truth ({o.name}) and the grasp"
            )
            files.append(plots.save(fig, out / "truth.png"))
        names = {"prior": "prior", "mace": "posterior", "cvae": "cvae"}
        for m, r in runs.items():
            if r.samples is None:
                continue
            points = getattr(r.samples, "points", r.samples)
            score = float(task.score(points).mean())
            what = {"prior": "prior", "cvae": "CVAE baseline"}.get(
                m, f"posterior ({self.label(m)})"
            )
            fig, _ = plots.plot_clouds(
                points,
                fingers=fingers,
                suptitle=f"{what}, {o.group}: 8 samples, mean score {score:.3f}",
            )
            files.append(plots.save(fig, out / f"{names.get(m, f'posterior-{file_part(m)}')}.png"))
        for m, pop, level in self.populations(runs):
            fig, _ = plots.plot_clouds(
                points_of(pop),
                fingers=fingers,
                suptitle=f"{self.label(m)} population, {o.group}: 8 of {len(pop)} samples of "
                f"the prior given score ≥ {level:.3g}",
            )
            files.append(plots.save(fig, out / f"population-{file_part(m)}.png"))
        files += self.score_figures(runs, out, f"grasp, {o.name}")
        return files

    def view_arrays(self, observation: Observation, out: Path) -> dict[str, Any]:
        o = _grasp(observation)
        task = self.task(o)
        arrays: dict[str, Any] = {
            "contacts": task.contacts,
            "directions": task.directions,
            "touched": task.observation[1],
        }
        if o.truth is not None:
            arrays["truth"] = o.truth
        return arrays

    def load_observation(self, path: str | Path, **options: Any) -> Observation:
        """Finger contacts from a JSON file (:func:`mace.data.read_contacts`)."""
        c = data.read_contacts(path)
        return Grasp(
            name=Path(path).name,
            group="observed",
            layout=c.directions,
            radius=c.radius,
            contacts=c,
        )

    def save_samples(self, samples: Any, observation: Observation, out: Path) -> list[str]:
        return save_clouds(samples, out)


def _heldout_airplane(seed: int, i: int) -> Any:
    """Held-out airplane ``i`` of ``seed``: its shape from the first generator of its
    :func:`~mace.domains._common.observation_rngs`, its surface points from the second
    (as :func:`mace.data.airplanes` makes each airplane from its own two streams)."""
    planes = importlib.import_module("mace.data.airplanes")  # the module, not the function
    shape_rng, point_rng = observation_rngs(GraspDomain.name, seed, i, 2)
    mesh = planes.airplane_mesh(planes.random_params(shape_rng))
    return planes.sample_surface(mesh, 2048, point_rng).astype("float32")


_CVAE: list[Any] = []


def _shipped_cvae() -> Any:
    if not _CVAE:
        _CVAE.append(baselines.load("airplanes-cvae"))
    return _CVAE[0]


def _grasp(observation: Observation) -> Grasp:
    if not isinstance(observation, Grasp):
        raise v.fail("observation", "a grasp observation (Grasp)", type(observation).__name__)
    return observation


#: The grasping domain with the paper's settings.
DOMAIN = GraspDomain()

"""The shape every domain has, and the one evaluation, demo and inference path over it.

A domain is a frozen dataclass deriving from :class:`Domain`. It fixes the paper's choices for
one experiment — the tuning :class:`~mace.Schedule`, the shipped prior, the held-out
observations, the task of an observation, the metrics, the baselines, the figures — and
inherits :meth:`Domain.run`, :meth:`Domain.evaluate`, :meth:`Domain.demo` and
:meth:`Domain.infer`, which are the same for every domain. Its settings (e.g. the grasp
domain's finger layouts, the reach domain's scenes and batch sizes) are dataclass fields:
``domain.configured(layouts=("ood",))`` is a copy with other settings.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mace import _validate as v
from mace import report
from mace._machine import machine_line
from mace._samples import points_numpy
from mace.domains import _reference
from mace.domains._outputs import (
    OUTPUT_MARKER,
    claimed_output,
    file_part,
    prepare_json,
    prepare_output,
)
from mace.domains._records import Evaluation, Observation, Run
from mace.domains._reference import Reference
from mace.schedule import Schedule

__all__ = [
    "OUTPUT_MARKER",
    "TUNE_METHODS",
    "Domain",
    "Evaluation",
    "Observation",
    "Reference",
    "Run",
    "claimed_output",
    "file_part",
    "prepare_json",
    "prepare_output",
]

#: Methods that :func:`mace.tune` runs (every other method is a domain baseline).
TUNE_METHODS = ("mace", "is", "best", "subset")
#: How methods are labelled in tables and figures.
LABELS = {"prior": "prior", "mace": "MACE", "is": "IS", "best": "best-of-N", "subset": "subset"}


@dataclass(frozen=True)
class Domain:
    """Base of the three domains; see the module doc. Subclasses set the class attributes and
    implement the methods that raise :class:`NotImplementedError`."""

    #: The domain's name (``mace.domains.get(name)``, ``mace demo <name>``).
    name: ClassVar[str] = ""
    #: One line saying what the domain infers.
    title: ClassVar[str] = ""
    #: The seed's tuning schedule.
    schedule: ClassVar[Schedule]
    #: Methods compared by default (``"prior"``, ``"mace"`` and the domain's baselines):
    #: what :meth:`evaluate` runs, and ``methods="all"`` of :meth:`demo`.
    methods: ClassVar[tuple[str, ...]] = ("prior", "mace")
    #: Methods of :meth:`demo` by default: MACE, with the untouched prior as its reference.
    demo_methods: ClassVar[tuple[str, ...]] = ("prior", "mace")
    #: Baselines the domain provides (method keys).
    baselines: ClassVar[tuple[str, ...]] = ()
    #: Held-out observations of ``mace eval <domain>`` by default.
    eval_observations: ClassVar[int] = 5
    #: Seeds per observation of ``mace eval <domain>`` by default.
    eval_seeds: ClassVar[int] = 1
    #: The most held-out observations :meth:`evaluate` takes (``mace eval -n``).
    max_observations: ClassVar[int] = 1000

    # ------------------------------------------------------------------ to implement

    def prior(self, observation: Observation | None = None) -> Any:
        """The shipped prior, as a :class:`mace.Model` (conditioned on ``observation`` where
        the prior is conditional)."""
        raise NotImplementedError

    def observations(self, n: int, seed: int = 0) -> list[Observation]:
        """``n`` held-out observations; ``seed`` (an integer in [0, 2**64)) picks which.

        Observation ``i`` is made from its own seed sequence, derived from (domain, ``seed``,
        ``i``) alone and disjoint from the training data's seeds
        (:func:`mace.domains._common.observation_sequence`): the same seed gives the same
        observations, the first ``k`` of ``n`` are ``observations(k, seed)``, another seed
        gives others, and the cost is that of ``n`` observations whatever the seed. A bad
        ``seed`` (negative, too large, not an integer, a bool) is an
        :class:`~mace.InputError` naming ``seed``."""
        raise NotImplementedError

    def task(self, observation: Observation) -> Any:
        """The :class:`mace.Task` that scores samples against ``observation``."""
        raise NotImplementedError

    def draw(self, model: Any, observation: Observation, seed: int) -> Any:
        """The samples of ``model`` that :meth:`metrics` and the figures use."""
        raise NotImplementedError

    def sample_metrics(self, samples: Any, observation: Observation) -> dict[str, float]:
        """The domain's figures of merit of ``samples`` against ``observation``."""
        raise NotImplementedError

    def figures(self, observation: Observation, runs: Mapping[str, Run], out: Path) -> list[str]:
        """Write the demo's PNG figures into ``out``; returns their paths."""
        raise NotImplementedError

    def load_observation(self, path: str | Path, **options: Any) -> Observation:
        """An observation read from a file (``mace infer <domain> --observation FILE``)."""
        raise NotImplementedError

    def save_samples(self, samples: Any, observation: Observation, out: Path) -> list[str]:
        """Write posterior samples into ``out`` (``mace infer``); returns the paths."""
        out.mkdir(parents=True, exist_ok=True)
        arr = np.asarray(points_numpy(samples), dtype=np.float32)
        path = out / "samples.npy"
        np.save(path, arr)
        return [str(path)]

    def view_arrays(self, observation: Observation, out: Path) -> dict[str, Any]:
        """The observation's arrays for ``mace view`` (:mod:`mace.view`): the cloud, the
        truth, the fingers, the target; a domain may also write files into ``out``."""
        return {}

    def view_samples(
        self, samples: Any, observation: Observation, cap: bool = True
    ) -> dict[str, Any] | None:
        """``{"samples": (n, ...), "scores": (n,)}`` of a run's draw for ``mace view``
        (``cap``: at most :data:`mace.view._data.MAX_VIEW_SAMPLES`), or None to leave the
        run out."""
        return None

    def baseline(
        self, method: str, observation: Observation, task: Any, seed: int, runs: Mapping[str, Run]
    ) -> Run:
        """Run the baseline ``method`` (one of :attr:`baselines`) on ``observation``; ``runs``
        holds the methods run before it on the same observation (e.g. the tuned model)."""
        raise v.fail("methods", f"one of {self.all_methods()}", method)

    # ------------------------------------------------------------------ command line

    #: What ``mace infer <domain> --observation FILE`` reads.
    observation_help: ClassVar[str] = ""
    #: Whether ``mace infer <domain>`` needs ``--observation FILE`` (False: the domain's own
    #: options may give the observation instead, e.g. the completion domain's --depth).
    observation_required: ClassVar[bool] = True

    def add_arguments(self, parser: Any, command: str) -> None:
        """Add the domain's own options to the ``mace <command> <domain>`` parser."""

    def from_arguments(self, args: Any, command: str) -> tuple[Domain, dict[str, Any]]:
        """The domain configured by the parsed options, and the keyword arguments of
        :meth:`load_observation` (``mace infer``)."""
        return self, {}

    # ------------------------------------------------------------------ shared

    def schedule_for(self, observation: Observation) -> Schedule:
        """The schedule for one observation (the reach domain's depends on the scene)."""
        return self.schedule

    def subset_model(self, prior: Any) -> Any:
        """The model ``method="subset"`` starts from and fits to its population: the prior
        itself by default; the point-cloud domains use a latent mixture
        (:class:`mace.models.LatentMixtureVAE`) that starts as exactly the prior but, unlike
        the diagonal latent Gaussian, can hold a multi-modal population."""
        return prior

    def tune_kwargs(self, method: str) -> dict[str, Any]:
        """Further :func:`mace.tune` keyword arguments of the domain for ``method`` (e.g. the
        reach domain's MACE restarts)."""
        return {}

    def all_methods(self) -> tuple[str, ...]:
        """Every method name :meth:`run` accepts."""
        return ("prior", *TUNE_METHODS, *self.baselines)

    def configured(self, **settings: Any) -> Domain:
        """A copy with other settings (``None`` values are ignored)."""
        return dataclasses.replace(self, **{k: x for k, x in settings.items() if x is not None})

    def label(self, method: str) -> str:
        """The method's name in tables and figures."""
        return LABELS.get(method, method)

    def metrics(self, model_or_samples: Any, observation: Observation, seed: int = 0) -> dict:
        """:meth:`sample_metrics` of samples, or of :meth:`draw` when given a model."""
        x = model_or_samples
        if callable(getattr(x, "sample", None)) and not hasattr(x, "points"):
            x = self.draw(x, observation, seed)
        return self.sample_metrics(x, observation)

    def _check_methods(
        self, methods: Sequence[str] | str | None, default: Sequence[str] | None = None
    ) -> tuple[str, ...]:
        """The methods to run: ``None`` gives ``default`` (:attr:`methods`), ``"all"`` gives
        :attr:`methods`, a string is split at commas; every name must be a method."""
        if methods is None:
            methods = self.methods if default is None else default
        if isinstance(methods, str):
            methods = [m.strip() for m in methods.split(",")]
        out: list[str] = []
        for m in methods:
            for x in self.methods if m == "all" else (m,):
                if x not in out:
                    out.append(v.choice("methods", x, self.all_methods()))
        if not out:
            raise v.fail("methods", "at least one method", methods)
        return tuple(out)

    def run(
        self,
        observation: Observation,
        methods: Sequence[str] | None = None,
        *,
        seed: int = 0,
        steps: int | None = None,
        schedule: Schedule | None = None,
        prior: Any = None,
        progress: bool = False,
    ) -> dict[str, Run]:
        """Run ``methods`` (default :attr:`methods`) on one observation.

        ``"prior"`` is the untouched prior; ``"mace"``, ``"is"`` and ``"best"`` are
        :func:`mace.tune` with :meth:`schedule_for` (``steps`` overrides its T); anything
        else is a :meth:`baseline`. The prior is loaded once (or ``prior`` is used) and never
        changed. Returns ``{method: Run}`` in the order given.
        """
        from mace.inference.tune import tune

        methods = self._check_methods(methods)
        seed = v.seed("seed", seed)
        sched = (schedule or self.schedule_for(observation)).replace(steps=steps)
        task = self.task(observation)
        base = prior if prior is not None else self.prior(observation)
        runs: dict[str, Run] = {}
        for m in methods:
            if m == "prior":
                runs[m] = Run(m, base)
            elif m in TUNE_METHODS:
                t0 = time.perf_counter()
                start = self.subset_model(base) if m == "subset" else base
                result = tune(
                    start, task, schedule=sched, method=m, seed=seed, progress=progress,
                    **self.tune_kwargs(m),
                )  # fmt: skip
                runs[m] = Run(m, result.model, time.perf_counter() - t0, result)
            else:
                runs[m] = self.baseline(m, observation, task, seed, runs)
        return runs

    def samples(self, run: Run, observation: Observation, seed: int) -> Any:
        """The run's draw for metrics and figures (drawn once, then kept on the run)."""
        if run.samples is None:
            out = run.output
            if callable(getattr(out, "sample", None)) and not hasattr(out, "points"):
                t0 = time.perf_counter()
                run.samples = self.draw(out, observation, seed)
                run.draw_s = time.perf_counter() - t0
            else:
                run.samples = out
        return run.samples

    def run_metrics(self, run: Run, observation: Observation, seed: int) -> dict[str, float]:
        """:meth:`sample_metrics` of a run's draw plus its time (inference + drawing); for
        subset simulation also its population's figures (:meth:`population_metrics`), the
        simulations it spent and whether it reached the level (1 or 0)."""
        row = dict(self.sample_metrics(self.samples(run, observation, seed), observation))
        row["time s"] = run.time_s + run.draw_s
        result = run.result
        if result is not None and getattr(result, "population", None) is not None:
            row.update(self.population_metrics(result.population[0], observation))
            row["simulations"] = float(result.simulations)
            row["level reached"] = float(bool(result.reached))
        return row

    def populations(self, runs: Mapping[str, Run]) -> list[tuple[str, Any, float]]:
        """``(method, population samples, final level)`` of the subset-simulation runs."""
        out = []
        for m, r in runs.items():
            pop = getattr(r.result, "population", None) if r.result is not None else None
            if pop is not None and len(pop[1]):
                out.append((m, pop[0], r.result.levels[-1] if r.result.levels else math.nan))
        return out

    def population_metrics(self, population: Any, observation: Observation) -> dict[str, float]:
        """Figures of a subset-simulation population (the samples of the prior conditioned
        on the level): its size and mean score (domains add e.g. its diversity)."""
        scores = self.task(observation).score(population)
        return {"population": float(len(scores)), "pop. mean score": float(scores.mean())}

    def score_figures(
        self, runs: Mapping[str, Run], out: Path, what: str, prefix: str = ""
    ) -> list[str]:
        """The score curve of every tuned run: ``<prefix>scores.png`` for MACE,
        ``<prefix>scores-<method>.png`` for the others, titled ``"<what>: <method> ..."``."""
        from mace import plots

        files = []
        for m, r in runs.items():
            if r.result is not None:
                fig, _ = r.result.plot()
                fig.suptitle(f"{what}: {self.label(m)} score per step")
                name = "scores" if m == "mace" else f"scores-{file_part(m)}"
                files.append(plots.save(fig, out / f"{prefix}{name}.png"))
        return files

    def describe(self, observation: Observation, schedule: Schedule) -> str:
        """The title of a demo's table."""
        return f"{self.name}, {observation.name}: tuned {schedule.describe()}"

    def evaluate(
        self,
        n: int | None = None,
        seeds: Sequence[int] = (0,),
        methods: Sequence[str] | None = None,
        *,
        steps: int | None = None,
        progress: bool = True,
        verbose: bool = True,
        keep_runs: bool = False,
        json_path: str | Path | None = None,
        reference_draws: int | None = None,
        reference_n: int = 48,
        executor: Any = None,
    ) -> Evaluation:
        """Every method on ``n`` held-out observations (default :attr:`eval_observations`) ×
        ``seeds``; mean ± std of each metric over them, one table per observation group.

        The observations are ``observations(n, seed=0)``. Observation ``i``
        (:attr:`Observation.index`) is tuned and drawn with seed ``s + i`` for each ``s`` in
        ``seeds``; one without an index with ``s`` plus its :attr:`Observation.seed` (a reach
        scene: ``s``), or plus its position in the list when it has neither.

        With ``reference_draws``, each observation also gets a rejection reference of the
        prior conditioned on the schedule's level (:meth:`reference`, that many prior
        draws), and every method its energy distance to it ("ED to reference", on
        ``reference_n`` samples each side), next to the noise floor (two halves of the
        reference at the same count) and, for subset simulation, its population's ("ED pop.
        to reference"). Observations whose event is too rare for ``2·reference_n``
        accepted samples get NaN there.

        ``executor`` (:mod:`mace.executors`: ``None``/``"serial"``, ``"ray"``, an executor
        object) runs the observation × seed runs (and the references) where it runs them;
        the tables are the same on every executor."""
        from tqdm.auto import tqdm

        from mace.executors import get_executor

        top = self.max_observations
        n = v.bounded_int(
            "n", self.eval_observations if n is None else n, 1, top,
            f"at most {top} held-out observations (the domain's max_observations)",
        )  # fmt: skip
        seeds = tuple(v.seed("seeds", s) for s in seeds)
        if not seeds:
            raise v.fail("seeds", "at least one seed", seeds)
        methods = self._check_methods(methods)
        if reference_draws is not None:
            reference_draws = v.positive_int("reference_draws", reference_draws)
            reference_n = v.int_at_least("reference_n", reference_n, 2)
        if json_path is not None:
            json_path = prepare_json(json_path)
        ex = get_executor(executor)
        obs = self.observations(n)
        prior = None if self._conditional_prior else self.prior()
        refs: dict[str, Any] = {}
        if reference_draws is not None:
            first = list({o.name: o for o in obs}.values())
            items = [(o, reference_draws, reference_n) for o in first]
            for i, ref in ex.map(_reference_unit, items, shared=self):
                refs[first[i].name] = ref
        units = [(i, s + _offset(o, i)) for i, o in enumerate(obs) for s in seeds]
        items = [
            (obs[i], sd, methods, steps, refs.get(obs[i].name), reference_draws is not None,
             reference_n, keep_runs)
            for i, sd in units
        ]  # fmt: skip
        done: dict[int, tuple[dict[str, dict[str, float]], Any]] = {}
        bar = tqdm(total=len(units), desc=f"eval {self.name} ({ex.name})", disable=not progress)
        for u, out in ex.map(_evaluate_unit, items, shared=(self, prior)):
            done[u] = out
            bar.update(1)
        bar.close()
        per: dict[str, dict[str, dict[str, list[float]]]] = {}
        kept: dict[str, dict[int, dict[str, Run]]] = {}
        for u, (i, _) in enumerate(units):
            rows, runs = done[u]
            group = per.setdefault(obs[i].group, {})
            for label, row in rows.items():
                col = group.setdefault(label, {})
                for k, x in row.items():
                    col.setdefault(k, []).append(float(x))
            if keep_runs:
                kept.setdefault(obs[i].name, {})[seeds[u % len(seeds)]] = runs
        summary = {
            g: {m: {k: _mean_std(x) for k, x in cols.items()} for m, cols in t.items()}
            for g, t in per.items()
        }
        ev = Evaluation(self.name, summary, per, len(obs), seeds, kept)
        if verbose:
            print("\n" + ev.tables(), flush=True)
            print(f"machine: {machine_line()}", flush=True)
        if json_path is not None:
            tmp = json_path.parent / f".{json_path.name}.{os.getpid()}.tmp"
            tmp.write_text(json.dumps(ev.to_dict(), indent=1))
            os.replace(tmp, json_path)
            if verbose:
                print(f"\nwrote {json_path}")
        return ev

    def _evaluate_one(
        self,
        prior: Any,
        o: Observation,
        seed: int,
        methods: tuple[str, ...],
        steps: int | None,
        ref: Any,
        with_reference: bool,
        reference_n: int,
    ) -> tuple[dict[str, dict[str, float]], dict[str, Run]]:
        """One observation and seed of :meth:`evaluate`: ``{label: metrics}`` and the runs."""
        runs = self.run(o, methods, seed=seed, steps=steps, prior=prior)
        rows = {}
        for m, r in runs.items():
            row = self.run_metrics(r, o, seed)
            if with_reference:
                row.update(self._reference_rows(r, o, ref, reference_n, seed))
            rows[self.label(m)] = row
        return rows, runs

    def _reference_or_none(self, o: Observation, draws: int, n: int) -> Any:
        level = self.schedule_for(o).level
        if level is None:
            raise v.fail("reference_draws", "a domain whose schedule has a level", draws)
        ref = self.reference(o, level, draws, strict=False)
        return ref if len(ref) >= 2 * n else None

    def _reference_rows(
        self, run: Run, o: Observation, ref: Any, n: int, seed: int
    ) -> dict[str, float]:
        if ref is None:
            return {"ED to reference": math.nan, "noise floor": math.nan}
        row = {
            "ED to reference": self.energy_distance(self.samples(run, o, seed), ref, n, seed),
            "noise floor": self.noise_floor(ref, n, seed),
        }
        result = run.result
        if result is not None and getattr(result, "population", None) is not None:
            pop = result.population[0]
            if len(pop) >= 2:
                row["ED pop. to reference"] = self.energy_distance(pop, ref, n, seed)
        return row

    #: Whether :meth:`prior` depends on the observation (then it is loaded per observation).
    _conditional_prior: ClassVar[bool] = False

    def demo(
        self,
        seed: int = 0,
        out: str | Path | None = None,
        *,
        steps: int | None = None,
        methods: Sequence[str] | str | None = None,
        progress: bool = True,
    ) -> dict[str, Any]:
        """One held-out observation: the methods (default :attr:`demo_methods`, MACE and the
        prior; ``"all"``: every compared method, :attr:`methods`; a list or a comma-separated
        string picks; the prior, the reference, always runs first), the table, the tuning's
        time split and the figures (written to ``out``, default ``mace-demo/<name>``; see
        :func:`prepare_output`).

        Returns ``{"observation", "table", "runs", "timing", "figures", "out"}``."""
        seed = v.seed("seed", seed)
        methods = self._check_methods(methods, self.demo_methods)
        if "prior" not in methods:  # the reference every demo shows
            methods = ("prior", *methods)
        folder = Path(out) if out is not None else Path("mace-demo") / file_part(self.name)
        with claimed_output(folder):
            o = self.observations(1, seed=seed)[0]
            return self._report(o, methods, seed, steps, progress, folder, "demo")

    def infer(
        self,
        observation: Observation | str | Path,
        *,
        method: str = "mace",
        seed: int = 0,
        steps: int | None = None,
        out: str | Path | None = None,
        progress: bool = True,
    ) -> dict[str, Any]:
        """Tune the prior to one observation (an :class:`Observation` or a file for
        :meth:`load_observation`), compare with the prior, write the tuned model
        (``model/``, :meth:`mace.TuneResult.save`), posterior samples and the figures
        into ``out`` (default ``mace-infer/<name>``)."""
        v.choice("method", method, self.all_methods())
        seed = v.seed("seed", seed)
        methods = ("prior", method) if method != "prior" else ("prior",)
        folder = Path(out) if out is not None else Path("mace-infer") / file_part(self.name)
        with claimed_output(folder):
            o = observation
            if not isinstance(o, Observation):
                o = self.load_observation(o)
            r = self._report(o, methods, seed, steps, progress, folder, "infer")
            run = r["runs"][method]
            files = []
            if run.result is not None:
                files.append(str(run.result.save(folder / "model")))
            files += self.save_samples(run.samples, o, folder)
            print("saved: " + ", ".join(files))
            r["files"] = files
            return r

    def _report(
        self,
        o: Observation,
        methods: Sequence[str] | None,
        seed: int,
        steps: int | None,
        progress: bool,
        out: str | Path | None,
        kind: str,
    ) -> dict[str, Any]:
        folder = Path(out) if out is not None else Path(f"mace-{kind}") / file_part(self.name)
        t0 = time.perf_counter()
        runs = self.run(o, methods, seed=seed, steps=steps, progress=progress)
        table = {self.label(m): self.run_metrics(r, o, seed) for m, r in runs.items()}
        sched = self.schedule_for(o).replace(steps=steps)
        report.print_table(table, self.describe(o, sched))
        for m, r in runs.items():
            if r.result is not None and r.result.method == "subset":
                print(f"\n{self.label(m)}: {r.result.message}")
        timing: dict[str, float] = {}
        tuned = [r for r in runs.values() if r.result is not None]
        if tuned:
            timing = report.tuning_timing(tuned[0].result, time.perf_counter() - t0)
            print("\n" + report.format_timing(f"{self.label(tuned[0].method)} time", timing))
            print(f"machine: {machine_line()}")
        files = self.figures(o, runs, folder)
        print("figures: " + ", ".join(files), flush=True)
        from mace.view._data import write_view

        write_view(self, o, runs, folder, table=table, timing=timing, schedule=sched, seed=seed)
        print(f"in 3D: mace view {folder}  (pip install 'mace[view]')", flush=True)
        return {
            "observation": o,
            "table": table,
            "runs": runs,
            "timing": timing,
            "figures": files,
            "out": str(folder),
        }

    # ------------------------------------------------------------------ reference
    # Rejection-sampling references of the posterior "prior conditioned on S(x) ≥ level" and
    # the energy distance that measures samples against them.

    #: The base distance of :meth:`energy_distance` between two samples of the domain:
    #: ``"chamfer"`` for clouds, ``"euclidean"`` for vectors (e.g. joint configurations).
    sample_distance: ClassVar[str] = "euclidean"

    # The methods are the functions of mace.domains._reference (the domain is their first
    # argument, so they bind as methods).
    reference = _reference.draw_reference
    energy_distance = _reference.energy_distance
    noise_floor = _reference.noise_floor
    _reference_samples = _reference.reference_samples


def _reference_unit(domain: Domain, item: tuple[Observation, int, int]) -> Any:
    """An executor unit of :meth:`Domain.evaluate`: one observation's reference."""
    return domain._reference_or_none(*item)


def _evaluate_unit(shared: tuple[Domain, Any], item: tuple) -> tuple[dict, Any]:
    """An executor unit of :meth:`Domain.evaluate`: one observation and seed (the runs are
    sent back only when they are kept)."""
    domain, prior = shared
    *args, keep_runs = item
    rows, runs = domain._evaluate_one(prior, *args)
    return rows, (runs if keep_runs else None)


def _offset(o: Observation, i: int) -> int:
    """What :meth:`Domain.evaluate` adds to its seeds for observation ``o`` at position ``i``."""
    for x in (o.index, o.seed):
        if x is not None:
            return x
    return i


def _mean_std(values: list[float]) -> tuple[float, float]:
    x = np.array([a for a in values if math.isfinite(a)])
    if x.size == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std())

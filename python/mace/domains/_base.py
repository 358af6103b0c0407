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
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mace import _validate as v
from mace import report
from mace.schedule import Schedule

__all__ = ["Domain", "Evaluation", "Observation", "Run", "TUNE_METHODS"]

#: Methods that :func:`mace.tune` runs (every other method is a domain baseline).
TUNE_METHODS = ("mace", "is", "best")
#: How methods are labelled in tables and figures.
LABELS = {"prior": "prior", "mace": "MACE", "is": "IS", "best": "best-of-N"}


@dataclass(frozen=True)
class Observation:
    """One observation of a domain (the domains subclass it with their own fields).

    Attributes:
        name: a short label (``"box 2000003, cut 3"``).
        group: evaluations report one table per group (a finger layout, a scene).
        truth: what produced the observation, when known (a cloud, ...); None for a real one.
        seed: the seed that made it (None for a loaded one).
    """

    name: str
    group: str
    truth: Any = field(default=None, repr=False)
    seed: int | None = None


@dataclass
class Run:
    """What one method produced on one observation.

    Attributes:
        method: the method's key (``"prior"``, ``"mace"``, a baseline's name).
        output: a model (anything with ``sample``) or samples.
        time_s: wall time of the inference (tuning, solving; 0 for the prior).
        result: the :class:`~mace.TuneResult` when the method tunes.
        samples: the draw the metrics and figures use (filled by :meth:`Domain.samples`).
        draw_s: seconds that draw took.
    """

    method: str
    output: Any
    time_s: float = 0.0
    result: Any = None
    samples: Any = None
    draw_s: float = 0.0


@dataclass
class Evaluation:
    """What :meth:`Domain.evaluate` measured.

    Attributes:
        domain: the domain's name.
        summary: ``{group: {method label: {metric: (mean, std)}}}`` over observations × seeds.
        per_observation: ``{group: {method label: {metric: [values]}}}``.
        observations: how many observations, and ``seeds``: the seeds of each.
        runs: ``{observation name: {seed: {method: Run}}}`` when ``keep_runs`` was set.
    """

    domain: str
    summary: dict[str, dict[str, dict[str, tuple[float, float]]]]
    per_observation: dict[str, dict[str, dict[str, list[float]]]]
    observations: int
    seeds: tuple[int, ...]
    runs: dict[str, dict[int, dict[str, Run]]] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """The summary and per-observation values (JSON-serialisable)."""
        return {
            "domain": self.domain,
            "observations": self.observations,
            "seeds": list(self.seeds),
            "summary": self.summary,
            "per_observation": self.per_observation,
        }

    def tables(self) -> str:
        """One text table per group."""
        out = []
        for g, t in self.summary.items():
            first = next(iter(self.per_observation[g].values()))
            runs = len(next(iter(first.values()), []))
            n = runs // max(len(self.seeds), 1)
            title = f"{self.domain}, {g}: {n} observation(s) × {len(self.seeds)} seed(s)"
            out.append(report.format_table(t, title))
        return "\n\n".join(out)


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
    #: Methods compared by default (``"prior"``, ``"mace"`` and the domain's baselines).
    methods: ClassVar[tuple[str, ...]] = ("prior", "mace")
    #: Baselines the domain provides (method keys).
    baselines: ClassVar[tuple[str, ...]] = ()
    #: Held-out observations of ``mace eval <domain>`` by default.
    eval_observations: ClassVar[int] = 5

    # ------------------------------------------------------------------ to implement

    def prior(self, observation: Observation | None = None) -> Any:
        """The shipped prior, as a :class:`mace.Model` (conditioned on ``observation`` where
        the prior is conditional)."""
        raise NotImplementedError

    def observations(self, n: int, seed: int = 0) -> list[Observation]:
        """``n`` held-out observations; ``seed`` picks which (the same seed, the same ones)."""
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
        arr = np.asarray(_numpy(samples), dtype=np.float32)
        path = out / "samples.npy"
        np.save(path, arr)
        return [str(path)]

    def baseline(
        self, method: str, observation: Observation, task: Any, seed: int, runs: Mapping[str, Run]
    ) -> Run:
        """Run the baseline ``method`` (one of :attr:`baselines`) on ``observation``; ``runs``
        holds the methods run before it on the same observation (e.g. the tuned model)."""
        raise v.fail("methods", f"one of {self.all_methods()}", method)

    # ------------------------------------------------------------------ command line

    #: What ``mace infer <domain> --observation FILE`` reads.
    observation_help: ClassVar[str] = ""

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

    def _check_methods(self, methods: Sequence[str] | None) -> tuple[str, ...]:
        methods = tuple(self.methods if methods is None else methods)
        if not methods:
            raise v.fail("methods", "at least one method", methods)
        for m in methods:
            v.choice("methods", m, self.all_methods())
        return methods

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
        import mace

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
                result = mace.tune(
                    base, task, schedule=sched, method=m, seed=seed, progress=progress
                )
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
        """:meth:`sample_metrics` of a run's draw plus its time (inference + drawing)."""
        row = dict(self.sample_metrics(self.samples(run, observation, seed), observation))
        row["time s"] = run.time_s + run.draw_s
        return row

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
                name = "scores" if m == "mace" else f"scores-{m}"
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
    ) -> Evaluation:
        """Every method on ``n`` held-out observations (default :attr:`eval_observations`) ×
        ``seeds``; mean ± std of each metric over them, one table per observation group.

        An observation made with seed ``i`` (:attr:`Observation.seed`; its index when it has
        none) is tuned and drawn with seed ``s + i`` for each ``s`` in ``seeds``."""
        from tqdm.auto import tqdm

        n = v.positive_int("n", self.eval_observations if n is None else n)
        seeds = tuple(v.seed("seeds", s) for s in seeds)
        if not seeds:
            raise v.fail("seeds", "at least one seed", seeds)
        methods = self._check_methods(methods)
        obs = self.observations(n)
        prior = None if self._conditional_prior else self.prior()
        per: dict[str, dict[str, dict[str, list[float]]]] = {}
        kept: dict[str, dict[int, dict[str, Run]]] = {}
        bar = tqdm(total=len(obs) * len(seeds), desc=f"eval {self.name}", disable=not progress)
        for i, o in enumerate(obs):
            offset = o.seed if o.seed is not None else i
            for s in seeds:
                runs = self.run(o, methods, seed=s + offset, steps=steps, prior=prior)
                group = per.setdefault(o.group, {})
                for m, r in runs.items():
                    row = self.run_metrics(r, o, s + offset)
                    col = group.setdefault(self.label(m), {})
                    for k, x in row.items():
                        col.setdefault(k, []).append(float(x))
                if keep_runs:
                    kept.setdefault(o.name, {})[s] = runs
                bar.update(1)
        bar.close()
        summary = {
            g: {m: {k: _mean_std(x) for k, x in cols.items()} for m, cols in t.items()}
            for g, t in per.items()
        }
        ev = Evaluation(self.name, summary, per, len(obs), seeds, kept)
        if verbose:
            print("\n" + ev.tables(), flush=True)
        if json_path is not None:
            path = Path(json_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(ev.to_dict(), indent=1))
            if verbose:
                print(f"\nwrote {path}")
        return ev

    #: Whether :meth:`prior` depends on the observation (then it is loaded per observation).
    _conditional_prior: ClassVar[bool] = False

    def demo(
        self,
        seed: int = 0,
        out: str | Path | None = None,
        *,
        steps: int | None = None,
        methods: Sequence[str] | None = None,
        progress: bool = True,
    ) -> dict[str, Any]:
        """One held-out observation: every method, the table, the tuning's time split and
        the figures (written to ``out``, default ``mace-demo/<name>``).

        Returns ``{"observation", "table", "runs", "timing", "figures"}``."""
        seed = v.seed("seed", seed)
        o = self.observations(1, seed=seed)[0]
        return self._report(o, methods, seed, steps, progress, out, "demo")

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
        o = observation
        if not isinstance(o, Observation):
            o = self.load_observation(o)
        v.choice("method", method, self.all_methods())
        methods = ("prior", method) if method != "prior" else ("prior",)
        r = self._report(o, methods, seed, steps, progress, out, "infer")
        run = r["runs"][method]
        folder = Path(r["out"])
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
        folder = Path(out) if out is not None else Path(f"mace-{kind}") / self.name
        t0 = time.perf_counter()
        runs = self.run(o, methods, seed=seed, steps=steps, progress=progress)
        table = {self.label(m): self.run_metrics(r, o, seed) for m, r in runs.items()}
        sched = self.schedule_for(o).replace(steps=steps)
        report.print_table(table, self.describe(o, sched))
        timing: dict[str, float] = {}
        tuned = [r for r in runs.values() if r.result is not None]
        if tuned:
            timing = report.tuning_timing(tuned[0].result, time.perf_counter() - t0)
            print("\n" + report.format_timing(f"{self.label(tuned[0].method)} time", timing))
        files = self.figures(o, runs, folder)
        print("figures: " + ", ".join(files), flush=True)
        return {
            "observation": o,
            "table": table,
            "runs": runs,
            "timing": timing,
            "figures": files,
            "out": str(folder),
        }


def _mean_std(values: list[float]) -> tuple[float, float]:
    x = np.array([a for a in values if math.isfinite(a)])
    if x.size == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std())


def _numpy(x: Any) -> np.ndarray:
    pts = getattr(x, "points", x)
    if hasattr(pts, "detach"):
        pts = pts.detach().cpu().numpy()
    return np.asarray(pts)

"""The records of a domain's work: an :class:`Observation`, a method's :class:`Run` on
it, and the :class:`Evaluation` of methods over observations and seeds. Re-exported by
:mod:`mace.domains._base`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mace import report
from mace.domains._common import OBSERVATION_STREAM

__all__ = ["Evaluation", "Observation", "Run"]


@dataclass(frozen=True)
class Observation:
    """One observation of a domain (the domains subclass it with their own fields).

    Attributes:
        name: a short label (``"box 3 of seed 0"``).
        group: evaluations report one table per group (a finger layout, a scene).
        truth: what produced the observation, when known (a cloud, ...); None for a real one.
        seed: the ``seed`` of the :meth:`Domain.observations` call that made it (None for a
            loaded one).
        index: its position ``i`` in that call's observations, from whose seed sequence of
            (domain, seed, i) it was made (None for a loaded one, and for one that holds
            nothing random, like a reach scene).
    """

    name: str
    group: str
    truth: Any = field(default=None, repr=False)
    seed: int | None = None
    index: int | None = None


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

    Its :meth:`to_dict` also records ``"observation_stream"``: how the observations were
    derived (:data:`mace.domains._common.OBSERVATION_STREAM`; a document without it was
    computed on the stream before it).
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
            "observation_stream": OBSERVATION_STREAM,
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

"""The paper's three experiments, one shape each: ``mace.domains.get(name)``.

=============  ==============================================================================
name           what is inferred
=============  ==============================================================================
completion     a whole box from a partial cloud (:mod:`mace.domains.completion`)
grasp          an airplane's shape from five finger contacts (:mod:`mace.domains.grasp`)
reach          collision-free Panda configurations for a target (:mod:`mace.domains.reach`)
=============  ==============================================================================

Each is a :class:`Domain`: ``schedule`` (the seed's :class:`~mace.Schedule`), ``prior()``,
``observations(n, seed)``, ``task(observation)``, ``metrics(model_or_samples, observation)``,
its baselines, and the shared ``run``, ``evaluate``, ``demo`` and ``infer``::

    import mace
    d = mace.domains.get("completion")
    o = d.observations(1, seed=0)[0]
    result = mace.tune(d.prior(), d.task(o), schedule=d.schedule.replace(steps=200))
    d.metrics(result.model, o)          # {"mean score": ..., "CD to truth (mean)": ..., ...}
    mace.domains.evaluate("completion", n=5, seeds=(0, 1))

The domains sit on the library layer (``tune``, ``scoring``, ``models``, ``tasks``, ``data``,
``robots``); the library never imports a domain, and no domain imports another.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mace import _validate as v
from mace.domains._base import Domain, Evaluation, Observation, Reference, Run

__all__ = [
    "Domain",
    "Evaluation",
    "Observation",
    "Reference",
    "Run",
    "demo",
    "evaluate",
    "get",
    "infer",
    "names",
    "register",
]

_BUILTIN = ("completion", "grasp", "reach")
_REGISTERED: dict[str, Domain] = {}


def names() -> tuple[str, ...]:
    """The names :func:`get` knows: the three built-in domains, then registered ones."""
    return _BUILTIN + tuple(n for n in _REGISTERED if n not in _BUILTIN)


def register(domain: Domain) -> None:
    """Make ``get(domain.name)`` return ``domain`` (a user's own :class:`Domain`)."""
    if not isinstance(domain, Domain) or not domain.name:
        raise v.fail("domain", "a mace.domains.Domain with a name", domain)
    _REGISTERED[domain.name] = domain


def get(name: str | Domain, **settings: Any) -> Domain:
    """The domain ``name`` (settings, e.g. ``scenes=("box",)``, give a configured copy)."""
    if isinstance(name, Domain):
        d = name
    elif name in _REGISTERED:
        d = _REGISTERED[name]
    elif name in _BUILTIN:
        d = importlib.import_module(f"mace.domains.{name}").DOMAIN
    else:
        raise v.fail("domain", f"one of {', '.join(repr(n) for n in names())}", name)
    return d.configured(**settings) if settings else d


def evaluate(
    domain: str | Domain,
    n: int | None = None,
    seeds: Sequence[int] = (0,),
    methods: Sequence[str] | None = None,
    **kwargs: Any,
) -> Evaluation:
    """:meth:`Domain.evaluate` of ``get(domain)``."""
    return get(domain).evaluate(n, seeds, methods, **kwargs)


def demo(domain: str | Domain, seed: int = 0, out: str | Path | None = None, **kwargs: Any) -> dict:
    """:meth:`Domain.demo` of ``get(domain)``."""
    return get(domain).demo(seed, out, **kwargs)


def infer(domain: str | Domain, observation: Any, **kwargs: Any) -> dict:
    """:meth:`Domain.infer` of ``get(domain)`` on an observation or a file."""
    return get(domain).infer(observation, **kwargs)

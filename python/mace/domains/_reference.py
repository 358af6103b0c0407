"""Rejection-sampling references of the posterior "prior conditioned on S(x) ≥ level", and
the energy distance that measures samples against them: the work of
:meth:`~mace.domains.Domain.reference`, :meth:`~mace.domains.Domain.energy_distance` and
:meth:`~mace.domains.Domain.noise_floor`, which call these functions with the domain.
:class:`Reference` is re-exported by :mod:`mace.domains._base`.
"""

from __future__ import annotations

import contextlib
import inspect
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from mace import _validate as v
from mace import metrics
from mace._samples import join, length, take
from mace.errors import InputError

if TYPE_CHECKING:
    from mace.domains._base import Domain
    from mace.domains._records import Observation

__all__ = ["Reference", "draw_reference", "energy_distance", "noise_floor", "reference_samples"]


@dataclass(frozen=True)
class Reference:
    """Samples of the prior conditioned on ``score ≥ level``, by rejection
    (:meth:`Domain.reference`).

    Attributes:
        samples: the accepted samples in the domain's sample form (a
            :class:`~mace.models.LatentSamples` draw for completion and grasp, ``(k, dof)``
            configurations for reach).
        scores: ``(k,)`` their scores (float64).
        level: the event's threshold.
        draws: how many prior draws were made.
        accepted: k, how many were accepted.
        probability: ``accepted / draws``, the estimated prior probability of the event.
        seed: the seed of the draws.
    """

    samples: Any = field(repr=False)
    scores: torch.Tensor = field(repr=False)
    level: float
    draws: int
    accepted: int
    probability: float
    seed: int

    def __len__(self) -> int:
        return self.accepted


def draw_reference(
    domain: Domain,
    observation: Observation,
    level: float,
    draws: int = 200_000,
    *,
    batch: int = 4096,
    seed: int = 0,
    max_accepted: int | None = None,
    progress: bool = False,
    strict: bool = True,
) -> Reference:
    """Exact samples of the prior conditioned on the event ``score ≥ level``, by
    rejection: ``draws`` samples of ``self.prior(observation)`` in batches of ``batch``
    (from one ``torch.Generator`` seeded ``seed``), scored by
    ``self.task(observation).score``; only the accepted ones are kept (the draws are
    never held in memory together).

    Args:
        observation: the observation whose task scores the draws.
        level: the event's score threshold, in [0, 1].
        draws: prior draws in all.
        batch: draws per batch (a batch of 4096 clouds of 2048 points is 100 MB).
        seed: seed of the generator.
        max_accepted: stop once this many are accepted (then ``draws`` of the result
            counts the draws up to the last one kept).
        progress: show a progress bar.
        strict: refuse a rare event — fewer than ``1e-3·draws`` accepted, too few for
            a reference — with an :class:`~mace.InputError`; ``False`` returns anyway.

    Returns:
        A :class:`Reference`: the accepted samples in the domain's sample form (a
        :class:`~mace.models.LatentSamples` draw for the cloud domains, ``(k, dof)``
        configurations for reach), their scores, the acceptance counts and probability.
    """
    from tqdm.auto import tqdm

    level = v.real_in("level", level, 0.0, 1.0)
    draws = v.positive_int("draws", draws)
    batch = v.positive_int("batch", batch)
    seed = v.seed("seed", seed)
    if max_accepted is not None:
        max_accepted = v.positive_int("max_accepted", max_accepted)
    model = domain.prior(observation)
    task = domain.task(observation)
    gen = torch.Generator().manual_seed(seed)
    kept: list[Any] = []
    kept_scores: list[torch.Tensor] = []
    done = accepted = 0
    bar = tqdm(total=draws, desc=f"reference {domain.name}", disable=not progress)
    with contextlib.ExitStack() as stack:
        stack.enter_context(torch.no_grad())
        takes_generator = _takes_generator(model)
        if not takes_generator:  # a user's model: the global RNG, forked and seeded
            stack.enter_context(torch.random.fork_rng(devices=[]))
            torch.manual_seed(seed)
        while done < draws:
            size = min(batch, draws - done)
            x = model.sample(size, generator=gen) if takes_generator else model.sample(size)
            score = _score_vector(task.score(x), size)
            hit = torch.nonzero(score >= level).flatten()
            used = size
            if max_accepted is not None and accepted + len(hit) >= max_accepted:
                hit = hit[: max_accepted - accepted]
                used = int(hit[-1]) + 1
            kept.append(take(x, hit))
            kept_scores.append(score[hit])
            done += used
            accepted += len(hit)
            bar.update(used)
            bar.set_postfix(accepted=accepted)
            if max_accepted is not None and accepted >= max_accepted:
                break
    bar.close()
    if strict and accepted < 1e-3 * done:
        raise InputError(
            str(
                v.fail(
                    "level",
                    "a level whose prior event has probability ≥ 1e-3 (at least "
                    f"{math.ceil(1e-3 * done)} of {done} draws accepted; strict=False "
                    "returns a rarer reference anyway)",
                    level,
                )
            )
            + f" (accepted {accepted} of {done})"
        )
    return Reference(
        samples=join(kept),
        scores=torch.cat(kept_scores),
        level=level,
        draws=done,
        accepted=accepted,
        probability=accepted / done,
        seed=seed,
    )


def energy_distance(domain: Domain, a: Any, b: Any, n: int = 48, seed: int = 0) -> float:
    """Energy distance (:func:`mace.metrics.energy_distance`, in :attr:`Domain.sample_distance`)
    between up to ``n`` samples of ``a`` and of ``b`` — random subsets drawn with one
    generator seeded ``seed`` (first a's, then b's) where they hold more.

    ``a`` and ``b`` are samples in the domain's form (clouds, a
    :class:`~mace.models.LatentSamples` draw, configurations; a reach draw
    ``(batches, n, dof)`` counts as batches·n configurations) or a :class:`Reference` each.
    """
    n = v.int_at_least("n", n, 2)
    gen = torch.Generator().manual_seed(v.seed("seed", seed))
    x, y = domain._reference_samples(a, "a"), domain._reference_samples(b, "b")
    x = take(x, torch.randperm(length(x), generator=gen)[:n])
    y = take(y, torch.randperm(length(y), generator=gen)[:n])
    return metrics.energy_distance(x, y, domain.sample_distance)


def noise_floor(domain: Domain, reference: Any, n: int = 48, seed: int = 0) -> float:
    """The energy distance between two disjoint random subsets of ``n`` samples of
    ``reference`` (a :class:`Reference` or samples; needs ≥ 2·n of them): what
    :func:`energy_distance` at this ``n`` gives for samples of the very same
    distribution, so the floor below which a method cannot be told from the reference."""
    n = v.int_at_least("n", n, 2)
    gen = torch.Generator().manual_seed(v.seed("seed", seed))
    x = domain._reference_samples(reference, "reference")
    k = length(x)
    if k < 2 * n:
        raise v.fail(
            "reference", f"at least 2·n = {2 * n} samples (two disjoint subsets of {n})", k
        )
    perm = torch.randperm(k, generator=gen)
    return metrics.energy_distance(
        take(x, perm[:n]), take(x, perm[n : 2 * n]), domain.sample_distance
    )


def reference_samples(domain: Domain, x: Any, name: str) -> Any:
    """Samples of a :class:`Reference` or samples; vectors ``(..., D)`` become rows."""
    if isinstance(x, Reference):
        x = x.samples
    if callable(getattr(x, "sample", None)) and not hasattr(x, "points"):
        raise v.fail(name, "samples or a Reference (draw the model's samples first)", x)
    if domain.sample_distance == "euclidean" and not hasattr(x, "points"):
        if not isinstance(x, (np.ndarray, torch.Tensor)):
            x = np.asarray(x)
        if x.ndim > 2:
            x = x.reshape(-1, x.shape[-1])
    return x


def _takes_generator(model: Any) -> bool:
    try:
        params = inspect.signature(model.sample).parameters
    except (TypeError, ValueError):
        return False
    return "generator" in params or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()
    )


def _score_vector(score: Any, n: int) -> torch.Tensor:
    s = score.detach().cpu() if isinstance(score, torch.Tensor) else torch.as_tensor(score)
    s = s.to(torch.float64)
    if tuple(s.shape) != (n,):
        raise v.fail_shape("task.score", f"({n},) scores, one per sample", s.shape)
    return s

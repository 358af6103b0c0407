"""Helpers the domains share (not a domain: no domain-specific choices here)."""

from __future__ import annotations

import argparse
import contextlib
import math
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mace import _validate, data
from mace._samples import points_numpy, points_of
from mace.metrics import chamfer_to_truth, diversity

__all__ = [
    "MAX_OBSERVATION_SEED",
    "MAX_SEED",
    "OBSERVATION_STREAM",
    "CloudDomainMixin",
    "cloud_metrics",
    "count_arg",
    "real_arg",
    "seed_arg",
    "observation_rngs",
    "observation_seed",
    "observation_sequence",
    "save_clouds",
    "seeded_sample",
]


#: The largest seed the command line takes (``--seed``: an integer in [0, MAX_SEED]).
MAX_SEED = 2**32 - 1


def count_arg(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse ``type``: a decimal integer in ``[lo, hi]``, else the one-line usage error
    ``argument --flag: expected an integer in [lo, hi], got '...'`` (exit status 2), raised
    while the command line is parsed, before any work. Every count of the command line
    (``--steps``, ``--samples``, ``-n``, ``--seeds``, ``--batches``, ...) and its seeds
    (:func:`seed_arg`) are read with it, so each is refused the same way."""

    def parse(text: str) -> int:
        try:
            value = int(text.strip(), 10)
        except ValueError:  # not an integer (also '1e3', '0x10', 5000-digit strings)
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}")
        return value

    parse.__name__ = "int"
    return parse


#: The command line's seeds: an integer in [0, :data:`MAX_SEED`].
seed_arg = count_arg(0, MAX_SEED)


# ---------------------------------------------------------------------- held-out observations
#
# Observation i of ``domain.observations(n, seed)`` is made from its own numpy
# ``SeedSequence``, derived from (domain, seed, i) alone:
#
#     SeedSequence([seed mod 2**32, seed // 2**32, crc32(domain name), _TAG], spawn_key=(i,))
#
# and its k-th random part (the box, then its cut; the airplane's shape, then its surface
# sampling) from the child ``spawn_key=(i, k)``, i.e. ``.spawn(...)[k]`` of it. So the first k
# observations of ``observations(n, seed)`` are ``observations(k, seed)``, another seed gives
# other observations, and making observation i costs the same for every seed and i — nothing
# before it is generated.
#
# Disjoint from the training data: every training set of mace draws from
# ``SeedSequence(s)`` or ``SeedSequence(s, spawn_key=(j,))`` with an integer seed s (the
# shipped priors: s = 0 for the training clouds, 1_000_003 for the held-out reconstruction
# set; any s < 2**96). numpy mixes such an entropy as four words, zeros after the seed's
# (padded, or hashed as 0), so its fourth word is 0, while an observation's is _TAG ≠ 0. For
# the same spawn key numpy's entropy mixing is a bijection of the first four words (each step
# an xor, an odd multiplication, an xor-shift, or an update of one word by another), and so is
# the state it generates from the pool: the generators differ. Otherwise (another spawn key, or
# none) they differ as two different inputs of a 128-bit hash do. The domain's word keeps two
# domains' observations of one seed apart too.

#: How the held-out observations are derived (recorded in ``mace eval --json``'s document):
#: ``"seedsequence/1"`` is the derivation above. (Before it, an observation was index
#: ``seed + i`` of one fixed held-out stream, e.g. box ``mace.data.HELDOUT_SEED + seed + i``;
#: evaluation files without this key were computed on that stream.)
OBSERVATION_STREAM = "seedsequence/1"
#: The largest seed of ``observations(n, seed)`` (it fills two 32-bit entropy words).
MAX_OBSERVATION_SEED = 2**64 - 1
#: The fourth entropy word of every observation's seed sequence: "MACE" in ASCII (never 0,
#: unlike every training seed's fourth word).
_TAG = 0x4D414345


def observation_seed(seed: Any, name: str = "seed") -> int:
    """``seed`` checked as a seed of ``observations(n, seed)``: an integer in
    ``[0, MAX_OBSERVATION_SEED]`` (numpy integers too; bools, floats, strings, negative and
    larger ones are refused with an :class:`~mace.InputError` naming ``name``)."""
    return _validate.int_in(name, seed, 0, MAX_OBSERVATION_SEED)


def observation_sequence(domain: str, seed: int, i: int) -> np.random.SeedSequence:
    """The ``SeedSequence`` of observation ``i`` of ``domain``'s ``observations(n, seed)``
    (see the derivation above; ``seed`` as :func:`observation_seed` checks it)."""
    seed = observation_seed(seed)
    word = zlib.crc32(domain.encode("utf-8"))
    entropy = [seed & 0xFFFFFFFF, seed >> 32, word, _TAG]
    return np.random.SeedSequence(entropy, spawn_key=(int(i),))


def observation_rngs(domain: str, seed: int, i: int, parts: int) -> list[np.random.Generator]:
    """``parts`` independent generators of observation ``i`` of ``domain``'s
    ``observations(n, seed)``: the children ``spawn_key=(i, k)``, ``k < parts``, of
    :func:`observation_sequence` (the k-th for its k-th random part, so that a part added
    later does not change the earlier ones)."""
    return [np.random.default_rng(s) for s in observation_sequence(domain, seed, i).spawn(parts)]


def real_arg(lo: float = -math.inf, *, lo_open: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number ≥ ``lo`` (> ``lo`` with ``lo_open``), else the
    one-line usage error ``argument --flag: expected a finite number > 0, got 'nan'``."""
    if lo == -math.inf:
        what = "a finite number"
    else:
        what = f"a finite number {'>' if lo_open else '≥'} {lo:g}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(value) or value < lo or (lo_open and value == lo):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    parse.__name__ = "float"
    return parse


def __getattr__(name: str) -> Any:
    """``Trainer``, ``vae_summary`` and ``ik_summary``: moved to :mod:`mace.training`
    (its registry and trainers); read from there for old imports."""
    where = {"Trainer": "registry", "vae_summary": "vae", "ik_summary": "ik"}
    if name in where:
        import importlib

        return getattr(importlib.import_module(f"mace.training.{where[name]}"), name)
    raise AttributeError(f"module 'mace.domains._common' has no attribute {name!r}")


def seeded_sample(model: Any, n: int, seed: int | torch.Generator) -> Any:
    """``model.sample(n)`` from a generator seeded with ``seed`` (or the given generator),
    without touching torch's global RNG. Models whose ``sample`` takes no ``generator``
    are drawn inside a forked global RNG seeded the same way."""
    gen = seed if isinstance(seed, torch.Generator) else torch.Generator().manual_seed(seed)
    with torch.inference_mode():
        try:
            return model.sample(n, generator=gen)
        except TypeError:
            with contextlib.ExitStack() as stack:
                stack.enter_context(torch.random.fork_rng(devices=[]))
                torch.manual_seed(int(gen.initial_seed()))
                return model.sample(n)


def cloud_metrics(scores: Any, points: Any, truth: Any | None) -> dict[str, float]:
    """The point-cloud domains' metrics: mean score; Chamfer (k = 1) of the first 64 clouds
    to the truth, mean and best (when the truth is known); diversity of the first 16."""
    row = {"mean score": float(torch.as_tensor(scores).mean())}
    if truth is not None:
        to_gt = chamfer_to_truth(points[:64], truth)
        row["CD to truth (mean)"] = float(to_gt.mean())
        row["CD to truth (best)"] = float(to_gt.min())
    row["diversity"] = diversity(points[:16])
    return row


def save_clouds(samples: Any, out: Path, ply: int = 8) -> list[str]:
    """Posterior clouds into ``out``: all of them as ``samples.npy`` ``(n, N, 3)`` float32,
    the first ``ply`` as ``sample-000.ply`` … (any point-cloud viewer opens them)."""
    arr = points_numpy(samples, np.float32)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "samples.npy", arr)
    files = [str(out / "samples.npy")]
    for i in range(min(ply, len(arr))):
        files.append(str(data.write_cloud(out / f"sample-{i:03d}.ply", arr[i])))
    return files


#: The models ``method="subset"`` of the point-cloud domains can fit (``subset_fit``).
SUBSET_FITS = ("kernel", "mixture")


class CloudDomainMixin:
    """What the point-cloud domains (completion, grasp) share on top of :class:`Domain`:
    ``method="subset"`` fits a kernel density over its chains' states (``subset_fit="kernel"``,
    :class:`mace.models.LatentKernelVAE`) or a latent mixture of
    ``components`` Gaussians (``subset_fit="mixture"``), and a population's figures include
    its diversity. Mix in before ``Domain``; the domain dataclass declares the
    ``subset_fit: str`` and ``components: int`` fields."""

    subset_fit: str
    components: int

    def subset_model(self, prior: Any) -> Any:
        from mace.inference.arguments import DEFAULTS
        from mace.models import LatentKernelVAE, LatentMixtureVAE, LatentPriorVAE
        from mace.models.latent_kernel import CHAIN_MOVES

        if not isinstance(prior, LatentPriorVAE):
            return prior
        if self.subset_fit == "kernel":
            # a component for each state the chains keep: the second half of the final
            # level's 2 * moves moves, then the chain moves past the population
            k = (DEFAULTS["moves"] + CHAIN_MOVES) * self.schedule.samples  # type: ignore[attr-defined]
            return LatentKernelVAE.from_prior(prior, components=k)
        return LatentMixtureVAE.from_prior(prior, components=self.components)

    def view_samples(self, samples: Any, observation: Any, cap: bool = True) -> dict[str, Any]:
        from mace.view._data import MAX_VIEW_SAMPLES

        points = points_of(samples)
        if cap:
            points = points[:MAX_VIEW_SAMPLES]
        return {"samples": points, "scores": self.task(observation).score(points)}  # type: ignore[attr-defined]

    def population_metrics(self, population: Any, observation: Any) -> dict[str, float]:
        row = super().population_metrics(population, observation)  # type: ignore[misc]
        row["pop. diversity"] = diversity(points_of(population)[:16])
        return row

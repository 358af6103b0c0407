"""Helpers the domains share (not a domain: no domain-specific choices here)."""

from __future__ import annotations

import argparse
import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mace import data
from mace.metrics import chamfer_to_truth, diversity

__all__ = [
    "MAX_SEED",
    "CloudDomainMixin",
    "Trainer",
    "cloud_metrics",
    "count_arg",
    "real_arg",
    "seed_arg",
    "ik_summary",
    "save_clouds",
    "seeded_sample",
    "vae_summary",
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


@dataclass(frozen=True)
class Trainer:
    """A ``mace train <name>`` command: the shipped prior's settings and how to train it.

    Attributes:
        name: the prior's name (and of its weights file, ``<name>.pt``).
        help, description: the CLI's short and long help.
        config: the shipped settings (a dataclass instance; every int / float / str / bool
            field becomes a ``--field-name`` option).
        train: ``train(config, out_dir, resume=..., progress=...) -> result``.
        summary: one line about the result (iterations, time, final loss, held-out figure).
    """

    name: str
    help: str
    description: str
    config: Any
    train: Callable[..., Any]
    summary: Callable[[Any], str]
    #: Options where 0 on the command line means None (e.g. "all points").
    zero_is_none: tuple[str, ...] = ()


def vae_summary(result: Any) -> str:
    """The closing line of ``mace train`` for a point-cloud VAE (or the CVAE)."""
    n = max(len(result.history), 1)
    return (
        f"done: {len(result.history)} iterations, {result.train_time_s / 60:.1f} min, "
        f"{result.train_time_s / n:.3f} s/it, final loss {result.final_loss:.4f}, "
        f"held-out Chamfer {result.heldout_chamfer}"
    )


def ik_summary(result: Any) -> str:
    """The closing line of ``mace train panda-ik``."""
    n = max(len(result.history), 1)
    return (
        f"done: {len(result.history)} iterations, {result.train_time_s / 60:.1f} min, "
        f"{result.train_time_s / n:.3f} s/it, final nll {result.final_loss:.4f}, "
        f"held-out log-likelihood {result.heldout_log_likelihood}"
    )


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
    pts = getattr(samples, "points", samples)
    arr = torch.as_tensor(pts).detach().cpu().numpy().astype(np.float32)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "samples.npy", arr)
    files = [str(out / "samples.npy")]
    for i in range(min(ply, len(arr))):
        files.append(str(data.write_cloud(out / f"sample-{i:03d}.ply", arr[i])))
    return files


class CloudDomainMixin:
    """What the point-cloud domains (completion, grasp) share on top of :class:`Domain`:
    ``method="subset"`` fits an 8-component latent mixture (``components``), and a
    population's figures include its diversity. Mix in before ``Domain``; the domain
    dataclass declares the ``components: int`` field."""

    components: int

    def subset_model(self, prior: Any) -> Any:
        from mace.models import LatentMixtureVAE, LatentPriorVAE

        if isinstance(prior, LatentPriorVAE):
            return LatentMixtureVAE.from_prior(prior, components=self.components)
        return prior

    def population_metrics(self, population: Any, observation: Any) -> dict[str, float]:
        row = super().population_metrics(population, observation)  # type: ignore[misc]
        row["pop. diversity"] = diversity(getattr(population, "points", population)[:16])
        return row

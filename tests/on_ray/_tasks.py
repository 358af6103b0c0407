"""Tasks and helpers of the Ray tests, importable by Ray's workers (the fixture puts this
folder on their PYTHONPATH)."""

from __future__ import annotations

import hashlib
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

import mace
from mace.models import Gaussian

HERE = Path(__file__).resolve().parent
PYTHON = sys.executable
KW: dict[str, Any] = dict(steps=16, samples=64, resample_every=2, quantile=0.2, lr=0.05)


class Target:
    """Score exp(−|x − c|²): a posterior around ``c``; ``pause`` seconds per score call."""

    def __init__(self, c: tuple[float, ...], pause: float = 0.0) -> None:
        self.c = torch.tensor(c, dtype=torch.float32)
        self.pause = pause

    def score(self, x: torch.Tensor) -> torch.Tensor:
        if self.pause:
            time.sleep(self.pause)
        return torch.exp(-((x - self.c) ** 2).sum(1))


class KillFirstAttempt(Target):
    """Kills its own worker process on the first score call ever (a marker file records
    it): Ray must retry the task on another worker."""

    def __init__(self, c: tuple[float, ...], marker: str) -> None:
        super().__init__(c)
        self.marker = marker

    def score(self, x: torch.Tensor) -> torch.Tensor:
        if not os.path.exists(self.marker):
            Path(self.marker).write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        return super().score(x)


class NaNScores(Target):
    def score(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full((len(x),), float("nan"))


def prior() -> Gaussian:
    return Gaussian(2)


def targets(n: int, pause: float = 0.0) -> list[Target]:
    return [Target((0.5 * i - 1.0, 1.0 - 0.3 * i), pause) for i in range(n)]


def digest(result: Any) -> str:
    """What must be equal between two runs: tuned tensors, history (but wall times), best
    samples, restarts."""
    h = hashlib.sha256()
    for p in result.model.tunable_parameters():
        h.update(p.detach().numpy().tobytes())
    for name, col in sorted(result.history.to_dict().items()):
        if name == "elapsed":  # wall time
            continue
        h.update(name.encode() + np.ascontiguousarray(col).tobytes())
    samples, scores = result.best(8)
    h.update(np.asarray(samples).tobytes() + scores.numpy().tobytes())
    h.update(repr([(r["seed"], r["level"], r["kept"]) for r in result.restarts]).encode())
    return h.hexdigest()


def same_threads() -> None:
    """The thread counts of a Ray worker with one CPU, for serial runs to compare with."""
    torch.set_num_threads(1)
    mace.set_num_threads(1)


def thread_counts(shared: Any, item: Any) -> tuple[int, int]:
    """An executor unit that reports the torch and Rust-core threads it runs with."""
    return torch.get_num_threads(), mace.num_threads()

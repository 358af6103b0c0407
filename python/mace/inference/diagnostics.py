"""The per-draw diagnostics of :func:`mace.tune` (see :class:`mace.inference.history.History`).

One :class:`Diagnostics` per run measures, on every draw: the working level, the fraction of
the draw above the user's level, the ESS of the importance weights back to the prior, the
KL divergence to the prior and the task's diversity figure. Kept cheap: the log-likelihoods
behind the ESS and the Monte Carlo KL use at most :data:`ROWS` samples of the draw, the
diversity at most :data:`DIVERSITY_ROWS`.
"""

from __future__ import annotations

import math
import time
from typing import Any

import torch
from torch import Tensor

from mace.inference.runtime import torch_threads

__all__ = ["DIVERSITY_ROWS", "ROWS", "Diagnostics"]

#: Samples of a draw used for the ESS and the Monte Carlo KL.
ROWS = 128
#: Samples of a draw passed to ``task.diversity``.
DIVERSITY_ROWS = 4


class Diagnostics:
    """Diagnostics of one run.

    Args:
        model: the model being tuned (its current state is measured at each call).
        prior: a frozen copy of the model as given (None: the model is the prior).
        task: the task (its optional ``diversity(samples)`` gives the diversity column).
        level: the user's level (None: no "above" column).
    """

    def __init__(self, model: Any, prior: Any | None, task: Any, level: float | None) -> None:
        self.model = model
        self.prior = prior
        self.level = level
        div = getattr(task, "diversity", None)
        self.diversity_fn = div if callable(div) else None
        kl = getattr(model, "kl_to", None)
        self.kl_fn = kl if callable(kl) and prior is not None else None
        self.seconds = 0.0

    def above(self, scores: Tensor) -> float:
        if self.level is None:
            return math.nan
        return float((scores >= self.level).double().mean())

    def diversity(self, x: Any) -> float:
        if self.diversity_fn is None:
            return math.nan
        try:
            return float(self.diversity_fn(x[: min(DIVERSITY_ROWS, len(x))]))
        except Exception:  # noqa: BLE001 - a diagnostic never stops a run
            return math.nan

    @torch.no_grad()
    def weights(self, x: Any) -> tuple[float, float]:
        """``(ess fraction, KL(current ‖ prior))`` of the current model on its draw ``x``."""
        if self.prior is None:
            return 1.0, 0.0
        sub = x if len(x) <= ROWS else x[:ROWS]
        try:
            lp = torch.as_tensor(self.model.log_prob(sub)).detach().double().cpu()
            lp0 = torch.as_tensor(self.prior.log_prob(sub)).detach().double().cpu()
        except Exception:  # noqa: BLE001 - a diagnostic never stops a run
            return math.nan, math.nan
        log_w = lp0 - lp
        ok = torch.isfinite(log_w)
        if not bool(ok.any()):
            return math.nan, math.nan
        log_w = log_w[ok]
        ess = float(torch.exp(2 * torch.logsumexp(log_w, 0) - torch.logsumexp(2 * log_w, 0)))
        ess /= len(log_w)
        if self.kl_fn is not None:
            kl = float(self.kl_fn(self.prior))
        else:
            kl = float((-log_w).mean())
        return ess, kl

    def draw(
        self, x: Any, scores: Tensor, working_level: float, *, weights: bool = True
    ) -> dict[str, float]:
        """The diagnostics of one draw of the current model (``weights=False``: leave the
        ESS and KL to the caller, NaN here)."""
        t0 = time.perf_counter()
        with torch_threads(1):  # tiny tensors: threads only cost here
            ess, kl = self.weights(x) if weights else (math.nan, math.nan)
            div = self.diversity(x)
        out = {
            "level": float(working_level),
            "above": self.above(scores),
            "ess": ess,
            "kl": kl,
            "acceptance": math.nan,
            "beta": math.nan,
            "diversity": div,
        }
        self.seconds += time.perf_counter() - t0
        return out

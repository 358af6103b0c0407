"""Subset simulation: samples of the prior conditioned on an event S(x) ≥ γ.

``mace.tune(model, task, method="subset", level=γ)`` runs it (see :func:`mace.tune`). The
model must map standard-normal noise to samples — the optional noise protocol of
:class:`mace.Model`: ``noise_dim`` (d) and ``sample_from_noise(eps (n, d))``, whose
push-forward of N(0, I_d) is the model's distribution. Then, in the noise:

1. ε ~ N(0, I) for a population of N; score it.
2. Level γ_t = min(γ, the (1 − p0) quantile of the population's scores; above a plateau of
   tied scores when the plateau alone holds more than 2·p0 of it, e.g. the zeros of
   colliding arms). The survivors (S ≥ γ_t) are resampled, spread evenly, to N chain
   starts.
3. Each chain makes ``moves`` preconditioned Crank–Nicolson moves
   ε' = √(1 − β²)·ε + β·ξ, ξ ~ N(0, I), accepted iff S(ε') ≥ γ_t. The proposal is reversible
   with respect to N(0, I), so each move leaves N(0, I) restricted to {S ≥ γ_t} invariant:
   the chains stay samples of the prior conditioned on the level, wherever they started
   among its survivors. β is adapted after every move towards an acceptance rate of 0.3
   (``log β += (rate − 0.3)``, within [0.01, 1]).
4. Repeat from 2 until γ_t = γ (at that final level the chains make twice the moves, to
   decorrelate the copies that started from one survivor; the population then follows the
   prior conditioned on S ≥ γ), until the levels stall (the level rose by less than
   :data:`STALL_TOL` twice in a row: "level not reached: final level …"), or until the
   simulation budget runs out.

P(S ≥ γ_t) is estimated as the product of the fractions of each population above the next
level. The moves are budgeted in simulations: one move is one batch of N.

Then the tuned model is fitted to the final population by its own log-likelihood, with the
same Adam steps MACE makes on its elites: ``steps`` steps of −mean log p(x) on minibatches
of ⌊quantile · batch⌋ population members (at least 1), at the schedule's learning rate. A
model with an ``initialize_from_(samples)`` method is initialised from the population first
(the Gaussians: their maximum-likelihood moments; a latent mixture: k-means). A model whose
``fitted_by_initialization`` is True is fitted by that alone, with no Adam steps, and from
more than the population: from its samples of the states the chains passed through in the
second half of the final level's 2·``moves`` moves (``moves`` batches of N, the last of them
the population; each move leaves the conditional invariant, so every state is a sample of
it, correlated with its chain's others; the first half is left out, its chains still close
to the copies of the survivors they started from), and of the states of the model's
``chain_moves`` further moves of the chains past the population (while the budget lasts;
they are counted in ``simulations`` and the history). That is the kernel density
:class:`~mace.models.LatentKernelVAE`, one component on each state, which the point-cloud
domains fit by default. A kernel on the N final states alone is, at the small bandwidth that
keeps it in a thin event, close to resampling N points with replacement.

Last, the fit is checked against the task (:meth:`Subset.check`): a draw of
``check_samples`` from the fitted model (one fixed noise, so that every round sees the same
numbers) is scored, and the fraction at or above the final level is its *acceptance*. A
density fitted to a population that fills a thin event spills out of it (a latent mixture
fitted to a completion population put 26–59% of its samples at the level, the population
100%); so while the acceptance is below ``acceptance`` (default 0.95) and the model can
narrow itself (``scale_spread_(factor)``: every standard deviation about its means times
``factor``, :class:`~mace.models.LatentMixtureVAE` and :class:`~mace.models.LatentPriorVAE`
can), the spread is halved until the check passes (at most :data:`CHECK_HALVINGS` times),
then bisected twice (in log) between the last failing and the first passing spread. The
model keeps the widest spread that passed; ``result.model_check`` reports the fitted
model's acceptance, the final one, the spread and the simulations the check cost (counted
apart from ``simulations``, the climb's).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mace import _validate
from mace._samples import concat, index_device
from mace.inference.best import BestBuffer
from mace.inference.checks import (
    as_scores,
    check_draw,
    check_fused_loss,
    check_graph,
    check_length,
    check_log_prob,
    check_reached,
    divergence,
)
from mace.inference.diagnostics import Diagnostics
from mace.inference.history import History
from mace.inference.protocols import MAX_SAMPLES
from mace.inference.result import SubsetOutcome
from mace.inference.runtime import adam, derived_seed, index_stream, seeded, torch_threads

__all__ = [
    "CHECK_HALVINGS",
    "MAX_NOISE",
    "MAX_NOISE_DIM",
    "STALL_TOL",
    "TARGET_ACCEPTANCE",
    "Subset",
    "has_noise_map",
]

#: The most halvings of the fitted model's spread that the check tries.
CHECK_HALVINGS = 6
#: Bisections (in log) after the halvings, between the last failing and first passing spread.
CHECK_BISECTIONS = 2
#: pCN acceptance rate that β is adapted towards.
TARGET_ACCEPTANCE = 0.3
#: A level that rises by less than this, twice in a row, has stalled.
STALL_TOL = 1e-3
_BETA_RANGE = (0.01, 1.0)
#: The largest ``noise_dim`` a model may declare.
MAX_NOISE_DIM = 10**6
#: The most noise coordinates of one population, ``samples · noise_dim`` (like
#: :data:`mace.inference.protocols.MAX_SAMPLES`, a bound on what is allocated before
#: anything is checked).
MAX_NOISE = MAX_SAMPLES


def fitted_by_initialization(model: Any) -> bool:
    """Whether ``initialize_from_(population)`` is the model's whole fit (a kernel density,
    :class:`~mace.models.LatentKernelVAE`): then the fit makes no Adam steps."""
    return getattr(model, "fitted_by_initialization", False) is True and callable(
        getattr(model, "initialize_from_", None)
    )


def chain_moves(model: Any) -> int:
    """The moves past the population whose states a model fitted by its initialisation
    also wants (its ``chain_moves``, default 0)."""
    k = getattr(model, "chain_moves", 0)
    return k if isinstance(k, int) and not isinstance(k, bool) and k > 0 else 0


def has_noise_map(model: Any) -> bool:
    """Whether ``model`` follows the optional noise protocol."""
    return callable(getattr(model, "sample_from_noise", None)) and isinstance(
        getattr(model, "noise_dim", None), int
    )


def noise_dim(model: Any, samples: int) -> int:
    """``model.noise_dim``, checked: a positive int ≤ :data:`MAX_NOISE_DIM`, with
    ``samples · noise_dim`` ≤ :data:`MAX_NOISE` (the noise of a population is allocated at
    once)."""
    d = _validate.positive_int_at_most("model.noise_dim", model.noise_dim, MAX_NOISE_DIM)
    if samples * d > MAX_NOISE:
        raise _validate.fail(
            "model.noise_dim",
            f"samples · noise_dim ≤ {MAX_NOISE} (samples = {samples}): a smaller noise_dim or "
            "fewer samples",
            d,
        )
    return d


class Subset:
    """One subset-simulation run and the fit that follows it (see the module doc)."""

    def __init__(
        self,
        model: Any,
        task: Any,
        params: list[Tensor],
        device: torch.device,
        diagnostics: Diagnostics,
        *,
        samples: int,
        level: float,
        p0: float,
        moves: int,
        simulations: int,
        steps: int,
        fit_batch: int,
        lr: float,
        seed: int,
        progress: bool,
        callback: Any,
        nan_policy: str,
        update_threads: int | None,
        beta: float = 0.5,
        acceptance: float = 0.95,
        check_samples: int | None = None,
    ) -> None:
        if (
            not callable(getattr(model, "sample_from_noise", None))
            or getattr(model, "noise_dim", None) is None
        ):
            raise _validate.fail(
                "model",
                "a model that maps standard-normal noise to samples (noise_dim and "
                "sample_from_noise(eps)) for method='subset'",
                type(model).__name__,
            )
        self.noise_dim = noise_dim(model, samples)
        self.model, self.task, self.params, self.device = model, task, params, device
        self.diag = diagnostics
        self.n, self.level, self.p0, self.moves = samples, level, p0, moves
        self.budget, self.steps, self.lr = simulations, steps, lr
        self.fit_batch = fit_batch
        self.seed, self.progress, self.callback = seed, progress, callback
        self.nan_policy, self.update_threads = nan_policy, update_threads
        self.beta = beta
        self.acceptance = acceptance
        self.check_samples = samples if check_samples is None else check_samples
        #: the check of the fit (:meth:`check`), None until it ran
        self.model_check: dict[str, Any] | None = None
        self.best = BestBuffer(samples)
        self.rows: list[dict[str, float]] = []
        self.levels: list[float] = []
        self.sims = 0
        self.log_p = 0.0  # log of the estimated P(S >= current level)
        self.reached = False
        self.message = ""
        self.interrupted = self.stopped_early = False
        #: set by :func:`mace.tune`: ``guard["sigint"]`` is True once Ctrl-C was pressed
        self.guard = {"sigint": False}
        self.population: tuple[Any, Tensor] | None = None
        #: the noise of the chains after each move of the final level's second half, kept
        #: for a model fitted by its initialisation (a kernel density over all of them)
        self.states: list[Tensor] = []
        self.t = dict.fromkeys(("sample", "score", "log_prob", "optimizer"), 0.0)
        self.t_total = 0.0
        self._t0 = 0.0

    # ------------------------------------------------------------------ simulate

    def _simulate(self, eps: Tensor) -> tuple[Any, Tensor]:
        t0 = time.perf_counter()
        with torch.no_grad():
            x = self.model.sample_from_noise(eps)
        t1 = time.perf_counter()
        if self.sims == 0:  # the protocol, once: on the first real draw
            check_draw(x, len(eps), "model.sample_from_noise")
        check_length(x, len(eps), len(self.rows), "model.sample_from_noise")
        with torch.no_grad():
            raw = self.task.score(x)
        t2 = time.perf_counter()
        self.t["sample"] += t1 - t0
        self.t["score"] += t2 - t1
        scores, _ = as_scores(raw, len(eps), len(self.rows), self.nan_policy)
        self.sims += len(eps)
        self.best.update(x, scores, scores.device)
        return x, scores.cpu()

    def _record(self, x: Any, scores: Tensor, level: float, acc: float) -> bool:
        """One history row for a draw; False when the callback asks to stop."""
        # the draw follows the prior restricted to the level, not a tuned model: its weights
        # back to the prior are constant and its KL is −log P(level), set here
        d = self.diag.draw(x, scores, level, weights=False)
        d.update(
            level=level,
            ess=1.0,
            kl=-self.log_p,
            acceptance=acc,
            beta=self.beta if not math.isnan(acc) else math.nan,
        )
        row = {
            "mean": float(scores.mean()),
            "max": float(scores.max()),
            "threshold": level,
            "loss": math.nan,
            "elapsed": time.perf_counter() - self._t0,
            "n_bad": 0,
            "resampled": True,
            **d,
        }
        self.rows.append(row)
        if self.callback is not None:
            if self.callback(len(self.rows) - 1, {"step": len(self.rows) - 1, **row}) is False:
                self.stopped_early = True
                return False
        return True

    def _quantile_level(self, scores: Tensor) -> float:
        """γ_t = min(level, the (1 − p0) quantile). When a plateau of tied scores makes that
        quantile keep far more than p0 of the population (e.g. the score 0 of every colliding
        arm configuration), the level moves to the lowest score above the plateau."""
        k = max(1, math.floor(self.p0 * len(scores) + 1e-9))
        gamma = float(torch.topk(scores, k).values[-1])
        if float((scores >= gamma).double().mean()) > 2 * self.p0:
            higher = scores[scores > gamma]
            if len(higher):
                gamma = float(higher.min())
        return min(self.level, gamma)

    def climb(self, bar: Any) -> None:
        """Steps 1–4 of the module doc."""
        n, d = self.n, self.noise_dim
        gen = torch.Generator().manual_seed(derived_seed(self.seed, 7))
        eps = torch.randn(n, d, generator=gen)
        x, s = self._simulate(eps)
        prev = -math.inf
        stalls = 0
        gamma = self._quantile_level(s)
        if not self._record(x, s, gamma, math.nan):
            return
        bar.update(1)
        while True:
            if self.guard["sigint"]:  # a Ctrl-C that a library swallowed
                raise KeyboardInterrupt
            above = s >= gamma
            frac = float(above.double().mean())
            self.log_p += math.log(max(frac, 1.0 / n))
            self.levels.append(gamma)
            stalls = stalls + 1 if gamma - prev < STALL_TOL else 0
            if stalls >= 2 and gamma < self.level:
                self.message = (
                    f"level not reached: final level {gamma:.4g} < level {self.level:.4g} "
                    f"(the levels stalled; the best score seen is {float(s.max()):.4g})"
                )
                break
            prev = gamma
            # chain starts: the survivors, spread evenly over the N chains
            surv = torch.nonzero(above).squeeze(1)
            order = surv[torch.randperm(len(surv), generator=gen)]
            start = order[torch.arange(n) % len(order)]
            eps, s = eps[start], s[start]
            x = x[start.to(index_device(x))]
            final = gamma >= self.level
            keep_states = final and fitted_by_initialization(self.model)
            # the final population is the answer: twice the moves, to decorrelate the chains
            # that started from the same survivor
            for move in range(2 * self.moves if final else self.moves):
                if self.sims + n > self.budget:
                    self.message = (
                        f"level not reached: final level {gamma:.4g} < level "
                        f"{self.level:.4g} (the budget of {self.budget} simulations ran out)"
                        if gamma < self.level
                        else f"level {self.level:.4g} reached; the budget ran out during the "
                        "final moves"
                    )
                    self.reached = gamma >= self.level
                    self._finish(x, s, eps)
                    return
                x, eps, s, rate = self._move(gen, x, eps, s, gamma)
                if keep_states and move >= self.moves:  # the kernel's members
                    self.states.append(eps)
                if not self._record(x, s, gamma, rate):
                    self._finish(x, s, eps)
                    return
                bar.update(1)
                self._adapt(rate)
            if final:
                self.reached = True
                k = len(self.levels)
                self.message = f"level {self.level:.4g} reached after {k} level{'s' * (k != 1)}"
                self._finish(x, s, eps)
                if keep_states:
                    self._chain_on(gen, x, eps, s, gamma, bar)
                return
            gamma = self._quantile_level(s)
        self._finish(x, s, eps)

    def _move(
        self, gen: torch.Generator, x: Any, eps: Tensor, s: Tensor, gamma: float
    ) -> tuple[Any, Tensor, Tensor, float]:
        """One pCN move of every chain at the level ``gamma`` (step 3 of the module doc)."""
        n = self.n
        xi = torch.randn(n, self.noise_dim, generator=gen)
        prop = math.sqrt(1.0 - self.beta**2) * eps + self.beta * xi
        xp, sp = self._simulate(prop)
        acc = sp >= gamma
        rate = float(acc.double().mean())
        eps = torch.where(acc[:, None], prop, eps)
        s = torch.where(acc, sp, s)
        idx = torch.where(acc, torch.arange(n) + n, torch.arange(n))
        x = concat([x, xp])[idx.to(index_device(x))]
        return x, eps, s, rate

    def _adapt(self, rate: float) -> None:
        """β towards an acceptance of :data:`TARGET_ACCEPTANCE`, after the move's row."""
        lo, hi = _BETA_RANGE
        self.beta = float(np.clip(self.beta * math.exp(rate - TARGET_ACCEPTANCE), lo, hi))

    def _chain_on(
        self, gen: torch.Generator, x: Any, eps: Tensor, s: Tensor, gamma: float, bar: Any
    ) -> None:
        """The model's ``chain_moves`` more moves of the final chains, past the population,
        for more members of a kernel density (while the budget lasts)."""
        for _ in range(chain_moves(self.model)):
            if self.guard["sigint"]:
                raise KeyboardInterrupt
            if self.sims + self.n > self.budget:
                return
            x, eps, s, rate = self._move(gen, x, eps, s, gamma)
            self.states.append(eps)
            if not self._record(x, s, gamma, rate):
                return
            bar.update(1)
            self._adapt(rate)

    def _finish(self, x: Any, s: Tensor, eps: Tensor) -> None:
        final = self.levels[-1] if self.levels else -math.inf
        keep = torch.nonzero(s >= final).squeeze(1)
        self.population = (x[keep.to(index_device(x))], s[keep].double())
        self.eps = eps[keep]

    # ------------------------------------------------------------------ fit

    def fit(self, bar: Any) -> None:
        """``steps`` Adam steps of −mean log p on minibatches of the population."""
        assert self.population is not None
        pop, scores = self.population
        m = len(scores)
        if m == 0:
            return
        init = getattr(self.model, "initialize_from_", None)
        if fitted_by_initialization(self.model):  # a kernel density: its members are the fit
            if self.states:  # the model's samples of every state of the final chains
                with torch.no_grad():
                    pop = self.model.sample_from_noise(torch.cat(self.states))
            init(pop)
            return
        if callable(init):
            init(pop)
        opt = adam(self.params, self.lr)
        fused = getattr(self.model, "nll_backward_", None)
        fused = fused if callable(fused) else None
        batch = min(self.fit_batch, m)
        gen = torch.Generator().manual_seed(derived_seed(self.seed, 8))
        stream = index_stream(gen, m, batch, self.steps)
        mean, best = float(scores.mean()), float(scores.max())
        final = self.levels[-1] if self.levels else math.nan
        with torch_threads(self.update_threads):
            for t in range(self.steps):
                if self.guard["sigint"]:  # a Ctrl-C that a library swallowed
                    raise KeyboardInterrupt
                xb = pop[stream[t].to(index_device(pop))]
                ta = time.perf_counter()
                if fused is not None:
                    loss = fused(xb)
                    tb = tc = time.perf_counter()
                    if t == 0:  # the protocol, once: on the first call
                        check_fused_loss(loss)
                        check_reached(self.params, "model.nll_backward_")
                else:
                    lp = self.model.log_prob(xb)
                    tb = time.perf_counter()
                    if t == 0:  # the protocol, once: on the first call
                        check_graph(lp, batch)
                    check_log_prob(lp, batch)
                    loss = -lp.mean()
                    tc = time.perf_counter()
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    if t == 0:
                        check_reached(self.params)
                loss_f = float(loss.detach())
                if not math.isfinite(loss_f):  # before the step: log_prob or a past step?
                    raise divergence(len(self.rows), loss_f, self.params, self.lr)
                opt.step()
                self.t["log_prob"] += tb - ta
                self.t["optimizer"] += time.perf_counter() - tc
                row = {
                    "mean": mean,
                    "max": best,
                    "threshold": final,
                    "loss": loss_f,
                    "elapsed": time.perf_counter() - self._t0,
                    "n_bad": 0,
                    "resampled": False,
                    **dict.fromkeys(History.DIAGNOSTICS, math.nan),
                }
                self.rows.append(row)
                bar.update(1)
                if self.callback is not None:
                    k = len(self.rows) - 1
                    if self.callback(k, {"step": k, **row}) is False:
                        self.stopped_early = True
                        return

    def check(self, bar: Any) -> None:
        """Score a draw of the fitted model against the final level; narrow the model's
        spread until its acceptance reaches ``acceptance`` (see the module doc)."""
        if not self.levels or self.check_samples == 0:
            return
        level, m = self.levels[-1], self.check_samples
        gen = torch.Generator().manual_seed(derived_seed(self.seed, 9))
        eps = torch.randn(m, self.noise_dim, generator=gen)
        scale = getattr(self.model, "scale_spread_", None)
        rounds: list[list[float]] = []
        spread = 1.0

        def accepted(t: float) -> float:
            nonlocal spread
            if self.guard["sigint"]:
                raise KeyboardInterrupt
            if t != spread:
                scale(t / spread)
                spread = t
            t0 = time.perf_counter()
            with torch.no_grad():
                x = self.model.sample_from_noise(eps)
                t1 = time.perf_counter()
                raw = self.task.score(x)
            self.t["sample"] += t1 - t0
            self.t["score"] += time.perf_counter() - t1
            scores, _ = as_scores(raw, m, len(self.rows), self.nan_policy)
            rate = float((scores >= level).double().mean())
            rounds.append([t, rate])
            bar.update(1)
            return rate

        fitted = rate = accepted(1.0)
        keep = 1.0
        if rate < self.acceptance and callable(scale):
            fail, keep = 1.0, math.nan
            for _ in range(CHECK_HALVINGS):
                t = fail / 2
                if accepted(t) >= self.acceptance:
                    keep = t
                    break
                fail = t
            if math.isnan(keep):  # nothing passed: the narrowest tried
                keep = fail
            else:
                for _ in range(CHECK_BISECTIONS):
                    t = math.sqrt(keep * fail)
                    if accepted(t) >= self.acceptance:
                        keep = t
                    else:
                        fail = t
            rate = next(r for t, r in reversed(rounds) if t == keep)
            if spread != keep:
                scale(keep / spread)
                spread = keep
        self.model_check = {
            "level": level,
            "target": self.acceptance,
            "fitted_acceptance": fitted,
            "acceptance": rate,
            "spread": spread,
            "samples": m,
            "simulations": m * len(rounds),
            "rounds": rounds,
            "narrowed": callable(scale),
        }

    def run(self) -> None:
        from tqdm.auto import tqdm

        self._t0 = time.perf_counter()
        kernel = fitted_by_initialization(self.model)
        steps = chain_moves(self.model) if kernel else self.steps
        total = self.budget // self.n + steps + 1
        bar = tqdm(total=total, desc="mace[subset]", disable=not self.progress, dynamic_ncols=True)
        try:
            with seeded(self.seed, self.device):
                self.climb(bar)
                if not self.stopped_early:
                    self.fit(bar)
                if not self.stopped_early:
                    self.check(bar)
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            self.t_total = time.perf_counter() - self._t0
            bar.close()

    # ------------------------------------------------------------------ results

    def history(self) -> History:
        n = len(self.rows)
        cols: dict[str, Any] = {"step": np.arange(n, dtype=np.int64)}
        for name in History.COLUMNS[1:]:
            cols[name] = np.array([r.get(name, math.nan) for r in self.rows])
        cols["n_bad"] = cols["n_bad"].astype(np.int64) if n else np.zeros(0, np.int64)
        cols["resampled"] = cols["resampled"].astype(bool) if n else np.zeros(0, bool)
        return History(**cols)

    def timings(self) -> dict[str, float]:
        parts = dict(self.t, diagnostics=self.diag.seconds)
        overhead = max(0.0, self.t_total - sum(parts.values()))
        return {"total": self.t_total, **parts, "overhead": overhead}

    def outcome(self) -> SubsetOutcome:
        if not self.message and self.interrupted:
            self.message = "interrupted"
        return SubsetOutcome(
            population=self.population,
            levels=self.levels,
            reached=self.reached,
            message=self.message,
            simulations=self.sims,
            probability=math.exp(self.log_p),
            model_check=self.model_check,
        )

"""The cross-entropy loop of :func:`mace.tune` and its two baselines: ``method="mace"``
(SPEC §1: elites of each minibatch, one Adam step on their −mean log p), ``"is"``
(self-normalised importance weights back to the prior, no cut) and ``"best"`` (best-of-N:
draws only). See :func:`mace.tune` for the exact schedule.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch
from torch import Tensor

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
from mace.inference.protocols import Callback
from mace.inference.runtime import (
    BAR_INTERVAL,
    adam,
    derived_seed,
    index_stream,
    seeded,
    torch_threads,
)

__all__ = ["CemLoop"]


class CemLoop:
    """State of one MACE / IS / best-of-N run; :meth:`run` is the only loop over steps."""

    def __init__(
        self,
        model: Any,
        task: Any,
        reference: Any,
        params: list[Tensor],
        device: torch.device,
        *,
        steps: int,
        samples: int,
        period: int,
        batch: int,
        quantile: float,
        lr: float,
        method: str,
        seed: int,
        progress: bool,
        callback: Callback | None,
        nan_policy: str,
        update_threads: int | None,
        diagnostics: Diagnostics,
    ) -> None:
        self.model = model
        self.diag = diagnostics
        self.update_threads = update_threads
        self.task = task
        self.reference = reference
        self.params = params
        self.device = device
        self.steps = steps
        self.samples = samples
        self.period = 1 if method == "best" else period
        self.batch = samples if method == "best" else batch
        self.n_elite = max(1, math.floor(quantile * self.batch + 1e-9))
        self.lr = lr
        self.method = method
        self.seed = seed
        self.progress = progress
        self.callback = callback
        self.nan_policy = nan_policy
        self.best = BestBuffer(samples)
        self.interrupted = False
        self.stopped_early = False
        #: set by :func:`tune`: ``guard["sigint"]`` is True once Ctrl-C was pressed
        self.guard = {"sigint": False}
        self._checked = 0  # steps whose loss was checked to be finite
        self.done = 0
        self.rows: list[Tensor] = []
        self.elapsed = np.zeros(steps)
        self.n_bad = np.zeros(steps, dtype=np.int64)
        self.resampled = np.zeros(steps, dtype=bool)
        self.diag_table = np.full((steps, len(History.DIAGNOSTICS)), np.nan)
        self.n_level = max(1, math.floor(quantile * samples + 1e-9))
        self.t_sample = self.t_score = self.t_log_prob = self.t_optimizer = 0.0
        self.t_total = 0.0

    def run(self) -> None:
        from tqdm.auto import tqdm

        opt = adam(self.params, self.lr) if self.method != "best" else None
        perm_gen = torch.Generator().manual_seed(derived_seed(self.seed, 1))
        next_bar = 0.0  # perf_counter time of the next progress-bar refresh
        nan_loss = torch.tensor(float("nan"), dtype=torch.float64)
        x: Any = None
        scores = stream = lp_ref = torch.empty(0)
        index_device = self.device
        perf = time.perf_counter
        bar = tqdm(
            total=self.steps,
            desc=f"mace[{self.method}]",
            disable=not self.progress,
            dynamic_ncols=True,
        )
        # the model's optional fused gradient step (see the Model protocol)
        fused = getattr(self.model, "nll_backward_", None) if self.method == "mace" else None
        if not callable(fused):
            fused = None
        t0 = perf()
        draw_threads = torch.get_num_threads()
        on_cpu = self.device.type == "cpu"
        try:
            with seeded(self.seed, self.device), torch_threads(self.update_threads):
                for t in range(self.steps):
                    if self.guard["sigint"]:  # a Ctrl-C that a library swallowed
                        raise KeyboardInterrupt
                    j = t % self.period
                    # --- draw and score (every `period` steps) ---------------------------
                    if j == 0:
                        if not on_cpu:  # on the CPU every step's loss is checked already
                            self._check_finite(t)
                        ta = perf()
                        with torch.no_grad(), torch_threads(draw_threads):
                            x = self.model.sample(self.samples)
                        tb = perf()
                        if t == 0:  # the protocol, once: on the first real draw
                            check_draw(x, self.samples)
                        if isinstance(x, Tensor):
                            x = x.detach()
                            index_device = x.device
                        check_length(x, self.samples, t)
                        with torch.no_grad(), torch_threads(draw_threads):
                            raw = self.task.score(x)
                        tc = perf()
                        self.t_sample += tb - ta
                        self.t_score += tc - tb
                        scores, n_bad = as_scores(raw, self.samples, t, self.nan_policy)
                        scores = scores.to(index_device)
                        self.n_bad[t] = n_bad
                        self.resampled[t] = True
                        self.best.update(x, scores, index_device)
                        working = float(torch.topk(scores, self.n_level).values[-1])
                        d = self.diag.draw(x, scores, working)
                        self.diag_table[t] = [d[k] for k in History.DIAGNOSTICS]
                        if self.method != "best":
                            n_rows = min(self.period, self.steps - t)
                            stream = index_stream(perm_gen, self.samples, self.batch, n_rows)
                            stream = stream.to(index_device)
                        if self.reference is not None:
                            td = perf()
                            with torch.no_grad():
                                lp_ref = self.reference.log_prob(x)
                            check_log_prob(lp_ref, self.samples, "the frozen prior's")
                            # the θ-independent part of log w: log S + log p(x; θ0)
                            lp_ref = scores.log() + lp_ref.detach().to(index_device, torch.float64)
                            self.t_log_prob += perf() - td
                    # --- one step ----------------------------------------------------------
                    if self.method == "best":
                        sb = scores
                        top = torch.topk(sb, self.n_elite)
                        loss_t = nan_loss
                    else:
                        idx = stream[j]
                        sb = scores[idx]
                        top = torch.topk(sb, self.n_elite)
                        chosen = idx[top.indices] if self.method == "mace" else idx
                        xb = x[chosen]
                        assert opt is not None
                        ta = perf()
                        if fused is not None:  # the model's own −mean log p and gradient
                            loss = fused(xb)
                            tb = tc = perf()
                            if t == 0:  # the protocol, once: on the first call
                                check_fused_loss(loss)
                                check_reached(self.params, "model.nll_backward_")
                        else:
                            lp = self.model.log_prob(xb)
                            tb = perf()
                            if t == 0:  # the protocol, once: on the first call
                                check_graph(lp, len(chosen))
                            check_log_prob(lp, len(chosen))
                            if self.method == "mace":
                                loss = -lp.mean()
                            else:  # "is": self-normalised importance weights, in log space
                                log_w = lp_ref[idx] - lp.detach().to(torch.float64)
                                w = torch.softmax(log_w, dim=0).nan_to_num_(0.0) * self.batch
                                loss = -(w.to(lp.dtype) * lp).mean()
                            tc = perf()
                            opt.zero_grad(set_to_none=True)
                            loss.backward()
                            if t == 0:
                                check_reached(self.params)
                        # on the CPU, a non-finite loss stops the run before its step, so
                        # that the error can tell log_prob from a diverged Adam step
                        if on_cpu and not math.isfinite(loss_f := float(loss.detach())):
                            raise divergence(t, loss_f, self.params, self.lr)
                        opt.step()
                        self.t_log_prob += tb - ta
                        self.t_optimizer += perf() - tc
                        loss_t = loss.detach().to(torch.float64)
                    vals = top.values
                    row = torch.stack([sb.mean(), vals[0], vals[-1], loss_t.to(sb.device)])
                    # --- record ------------------------------------------------------------
                    self.rows.append(row)
                    self.elapsed[t] = perf() - t0
                    self.done = t + 1
                    # floats only when someone looks at them (a device sync on CUDA); the
                    # bar is refreshed at most every BAR_INTERVAL seconds and at the end
                    show = self.progress and (self.elapsed[t] >= next_bar or t + 1 == self.steps)
                    if show or self.callback is not None:
                        mean, best, thr, loss_f = row.tolist()
                        if show:
                            bar.set_postfix(mean=f"{mean:.3f}", elite=f"{thr:.3f}", refresh=False)
                            bar.update(t + 1 - bar.n)
                            next_bar = self.elapsed[t] + BAR_INTERVAL
                        if self.callback is not None:
                            record = {
                                "step": t,
                                "mean": mean,
                                "max": best,
                                "threshold": thr,
                                "loss": loss_f,
                                "elapsed": float(self.elapsed[t]),
                                "n_bad": int(self.n_bad[t]),
                                "resampled": bool(self.resampled[t]),
                                **dict(
                                    zip(
                                        History.DIAGNOSTICS,
                                        self.diag_table[t].tolist(),
                                        strict=True,
                                    )
                                ),
                            }
                            if self.callback(t, record) is False:
                                self.stopped_early = True
                                break
            self._check_finite(self.done)
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            self.t_total = perf() - t0
            if self.progress and self.done > bar.n:
                bar.update(self.done - bar.n)
            bar.close()

    def _check_finite(self, upto: int) -> None:
        """Raise :class:`TuningError` when a loss of the steps before ``upto`` (not yet
        checked) or a tunable parameter is not finite: one sync per draw."""
        if self.method == "best" or upto <= self._checked:
            return
        losses = torch.stack([r[3] for r in self.rows[self._checked : upto]])
        finite = torch.isfinite(losses)
        params_ok = torch.stack([torch.isfinite(p.detach()).all() for p in self.params]).all()
        if not bool(finite.all() & params_ok):
            bad = (~finite).nonzero()
            k = int(bad[0]) if len(bad) else upto - 1 - self._checked
            raise divergence(self._checked + k, float(losses[k]), self.params, self.lr)
        self._checked = upto

    def history(self) -> History:
        n = self.done
        if self.rows:
            table = torch.stack(self.rows[:n]).cpu().numpy()
        else:
            table = np.zeros((0, 4))
        return History(
            step=np.arange(n, dtype=np.int64),
            mean=table[:, 0],
            max=table[:, 1],
            threshold=table[:, 2],
            loss=table[:, 3],
            elapsed=self.elapsed[:n].copy(),
            n_bad=self.n_bad[:n].copy(),
            resampled=self.resampled[:n].copy(),
            **{k: self.diag_table[:n, i].copy() for i, k in enumerate(History.DIAGNOSTICS)},
        )

    def timings(self) -> dict[str, float]:
        parts = {
            "sample": self.t_sample,
            "score": self.t_score,
            "log_prob": self.t_log_prob,
            "optimizer": self.t_optimizer,
            "diagnostics": self.diag.seconds,
        }
        overhead = max(0.0, self.t_total - sum(parts.values()))
        return {"total": self.t_total, **parts, "overhead": overhead}

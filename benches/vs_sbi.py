"""Posterior inference at equal simulation budgets: mace against sbi's NPE.

A user who wants the posterior of a simulator would reach for sbi's neural posterior
estimation (NPE, ``sbi.inference.NPE``). This script puts mace's methods next to it on a
problem whose exact posterior is known, at the same number of simulator calls.

The problem (D = 2 and D = 16 by default):

* prior θ ~ N(0, I_D);
* simulator x = θ + u, u uniform in the ball of radius ε (a bounded measurement error);
* observation x_o = c·(1, …, 1).

Its exact posterior is the prior restricted to the ball ‖θ − x_o‖ ≤ ε, the event of the
score S(θ) = exp(−‖θ − x_o‖ / ε) ≥ e⁻¹ that ``mace.tune(method="subset", level=e⁻¹)``
targets. The constants are chosen so that the ball is a rare, off-centre event of the
prior — P(ball) ≈ 1.4e-2 in 2-D and ≈ 4e-3 in 16-D — and the posterior is neither the
prior nor a point:

* D = 2: ε = 0.5, c = 1.5 (‖x_o‖ ≈ 2.1: the ball lies in the prior's tail);
* D = 16: ε = 2.5, c = 0.5 (‖x_o‖ = 2, the case of ``tests/test_subset.py``).

The reference is rejection sampling: chunks of 10⁶ prior draws, keeping those in the
ball, until at least 5·10⁴ are kept (the acceptance is printed).

Contenders, each given ``budget`` simulations (4k, 16k, 64k):

* ``subset`` — ``mace.tune(Gaussian(D), S, method="subset", level=e⁻¹, samples=N,
  simulations=budget)`` with N = budget / 25 (room for three levels: 1 draw + 5 moves per
  intermediate level + 10 at the final one; it stops at the level, so it may spend less
  than the budget: the notes give what it spent). Two rows: its final *population* (samples of
  the prior conditioned on the ball; N of them at most), and 2000 samples of the *tuned
  model*, the diagonal Gaussian fitted to that population.
* ``mace`` — the paper's method (elite cross-entropy) on the same score, schedule
  N = budget / 25 samples per draw, a draw every 8 steps, 200 steps (25 draws = budget),
  quantile 0.1, lr 0.05. It maximises S, so it is expected to go to the score's mode x_o.
* ``is`` — the importance-sampling baseline with that schedule. Its fixed point is
  p(θ)·S(θ) (a *soft* version of the posterior), not the ball; the extra row
  ``is, S = 1[ball]`` gives it the indicator score, whose fixed point is the posterior's
  best diagonal-Gaussian fit (the ball posterior's mean and variances).
* ``sbi NPE`` — ``NPE(prior).append_simulations(θ, x).train()`` on ``budget`` pairs
  (θ from the prior, x from the simulator), then ``posterior.sample((2000,), x=x_o)``.
  The density estimator is sbi's default (a MAF, 5 transforms, 50 hidden units) and the
  training sbi's defaults (batch 200, lr 5e-4, 10 % validation, stop after 20 epochs
  without improvement), with at most ``--npe-max-epochs`` (default 300) epochs; NPE is
  amortised (it could be evaluated at any x_o), which is what its budget buys.

Two floor rows per D show what a perfect answer scores with the same number of samples:
an independent rejection sample of the exact posterior, and the best diagonal Gaussian
(the reference's mean and per-dimension variances) — the limit of every ``Gaussian`` row.

Metrics, against the reference: the error of the mean ‖m − m_ref‖ / (mean per-dimension sd
of the reference), the relative Frobenius error of the covariance, and the C2ST accuracy
(``sbi.utils.metrics.c2st``: a random forest's 5-fold accuracy at telling the samples from
2000 reference samples; 0.5 = indistinguishable, 1 = disjoint). A row with fewer than 2000
samples (a small population) is compared with as many reference samples, and its notes
give what an exact sample of that size scores. Wall time is the
method's whole run, simulations included.

All runs use ``--threads`` torch threads (default 1: on the shared 2-core machine this was
written on, 2 threads made NPE's small training steps more than 10x slower). One seed:
rerun with other ``--seed`` values before reading much into differences at the floor.

sbi is an optional dependency (``pip install -e .[bench]``); without it the mace rows
still run, the NPE rows read "not installed", and the C2ST falls back to the same test
written with scikit-learn (or "n/a" without scikit-learn).

Run: ``python benches/vs_sbi.py [--dims 2 16] [--budgets 4000 16000 64000] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import Tensor

import mace
from mace._machine import machine_line
from mace.models import Gaussian
from mace.tuning import warm_up

LEVEL = math.exp(-1.0)
#: D -> (ε, c): the ball radius and the observation x_o = c·(1, …, 1).
PROBLEMS = {2: (0.5, 1.5), 16: (2.5, 0.5)}
DRAWS_PER_LEVEL = 25  # subset: N = budget / 25; mace / is: 25 draws of budget / 25
MACE_EVERY, MACE_QUANTILE, MACE_LR = 8, 0.1, 0.05
SUBSET_STEPS, SUBSET_QUANTILE, SUBSET_LR = 50, 0.5, 1e-2


# --------------------------------------------------------------------------------------------
# The problem
# --------------------------------------------------------------------------------------------


class Problem:
    """Prior N(0, I), simulator x = θ + (uniform in the ε-ball), observation c·1."""

    def __init__(self, dim: int, eps: float, c: float) -> None:
        self.dim, self.eps, self.c = dim, eps, c
        self.x_o = torch.full((dim,), c)

    def simulate(self, theta: Tensor, gen: torch.Generator) -> Tensor:
        n, d = theta.shape
        v = torch.randn(n, d, generator=gen)
        v = v / v.norm(dim=1, keepdim=True)
        r = self.eps * torch.rand(n, 1, generator=gen) ** (1.0 / d)
        return theta + r * v

    def inside(self, theta: Tensor) -> Tensor:
        return (theta - self.x_o).norm(dim=1) <= self.eps

    def reference(self, seed: int, want: int, chunk: int = 1_000_000) -> tuple[Tensor, int]:
        """Rejection samples of the exact posterior; returns (samples, draws)."""
        gen = torch.Generator().manual_seed(seed)
        kept, draws = [], 0
        while sum(len(k) for k in kept) < want and draws < 50 * chunk:
            theta = torch.randn(chunk, self.dim, generator=gen)
            kept.append(theta[self.inside(theta)])
            draws += chunk
        return torch.cat(kept), draws


class Score:
    """S(θ) = exp(−‖θ − x_o‖ / ε): S ≥ e⁻¹ is the ball (the mace task)."""

    def __init__(self, problem: Problem) -> None:
        self.p = problem

    def score(self, theta: Tensor) -> Tensor:
        return torch.exp(-(theta - self.p.x_o).norm(dim=1) / self.p.eps)


class Indicator(Score):
    """S(θ) = 1[θ in the ball]: the hard version, for importance sampling."""

    def score(self, theta: Tensor) -> Tensor:
        return self.p.inside(theta).to(theta.dtype)


# --------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------


def _sklearn_c2st(x: Tensor, y: Tensor, seed: int) -> float:
    """sbi's c2st (random forest, 5-fold CV, z-scored by x's moments) written with sklearn."""
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.model_selection import KFold, cross_val_score

    mu, sd = x.mean(0), x.std(0).clamp_min(1e-14)
    data = torch.cat([(x - mu) / sd, (y - mu) / sd]).numpy()
    target = np.concatenate([np.zeros(len(x)), np.ones(len(y))])
    clf = RandomForestClassifier(random_state=seed)
    folds = KFold(n_splits=5, shuffle=True, random_state=seed)
    return float(np.mean(cross_val_score(clf, data, target, cv=folds, scoring="accuracy")))


def c2st_backend() -> tuple[str, Callable[[Tensor, Tensor, int], float] | None]:
    try:
        from sbi.utils.metrics import c2st
    except ImportError:
        try:
            import sklearn  # noqa: F401
        except ImportError:
            return "n/a (neither sbi nor scikit-learn installed)", None
        return "a scikit-learn copy of sbi's c2st (sbi not installed)", _sklearn_c2st
    return "sbi.utils.metrics.c2st", lambda x, y, seed: float(c2st(x, y, seed=seed))


class Metrics:
    def __init__(self, ref: Tensor, n_c2st: int, seed: int) -> None:
        self.ref = ref.double()
        self.mean, self.cov = self.ref.mean(0), self.ref.T.cov()
        self.sd = float(self.ref.std(0).mean())
        self.c2st_ref = self.ref[:n_c2st]  # the first n_c2st: the C2ST's reference side
        self.n_c2st, self.seed = n_c2st, seed
        self.c2st_name, self._c2st = c2st_backend()

    def __call__(self, x: Tensor) -> dict[str, float]:
        x = x.detach().double().cpu()
        out = {
            "n": len(x),
            "mean": float((x.mean(0) - self.mean).norm()) / self.sd,
            "cov": float(torch.linalg.matrix_norm(x.T.cov() - self.cov))
            / float(torch.linalg.matrix_norm(self.cov)),
            "c2st": math.nan,
        }
        if self._c2st is not None:
            n = min(len(x), self.n_c2st)
            g = torch.Generator().manual_seed(self.seed)
            y = x[torch.randperm(len(x), generator=g)[:n]]
            out["c2st"] = self._c2st(self.c2st_ref[:n].float(), y.float(), self.seed)
        return out


# --------------------------------------------------------------------------------------------
# Contenders
# --------------------------------------------------------------------------------------------


def _model_samples(model: Any, n: int, seed: int) -> Tensor:
    with torch.no_grad(), torch.random.fork_rng():
        torch.manual_seed(seed)
        return model.sample(n)


def run_subset(p: Problem, budget: int, n_out: int, seed: int) -> list[tuple[str, Tensor, str]]:
    n = max(10, budget // DRAWS_PER_LEVEL)
    res = mace.tune(
        Gaussian(p.dim), Score(p), method="subset", level=LEVEL, samples=n,
        simulations=budget, steps=SUBSET_STEPS, resample_every=1, quantile=SUBSET_QUANTILE,
        lr=SUBSET_LR, seed=seed, progress=False,
    )  # fmt: skip
    assert res.population is not None
    note = (
        f"N={n}, {len(res.levels)} levels, {'reached' if res.reached else 'NOT reached'}, "
        f"{res.simulations} sims, P̂={res.probability:.2g}"
    )
    return [
        ("mace subset: population", res.population[0], note),
        ("mace subset: tuned Gaussian", _model_samples(res.model, n_out, seed), note),
    ]


def run_tune(
    p: Problem, budget: int, n_out: int, seed: int, method: str, task: Any
) -> list[tuple[str, Tensor, str]]:
    n = max(10, budget // DRAWS_PER_LEVEL)
    res = mace.tune(
        Gaussian(p.dim), task, method=method, samples=n, steps=DRAWS_PER_LEVEL * MACE_EVERY,
        resample_every=MACE_EVERY, quantile=MACE_QUANTILE, lr=MACE_LR, seed=seed,
        progress=False,
    )  # fmt: skip
    sims = n * DRAWS_PER_LEVEL
    name = f"mace {method}" + (", S = 1[ball]" if isinstance(task, Indicator) else "")
    note = f"N={n}, 25 draws, {sims} sims"
    return [(name, _model_samples(res.model, n_out, seed), note)]


class _NoTracker:
    """sbi's tracker protocol, logging nothing (the default writes TensorBoard files to
    ./sbi-logs)."""

    log_dir = None

    def log_metric(self, name: str, value: float, step: int | None = None) -> None:
        pass

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        pass

    def log_params(self, params: dict[str, Any]) -> None:
        pass

    def add_figure(self, name: str, figure: Any, step: int | None = None) -> None:
        pass

    def flush(self) -> None:
        pass


def run_npe(
    p: Problem, budget: int, n_out: int, seed: int, max_epochs: int
) -> list[tuple[str, Tensor, str]]:
    from sbi.inference import NPE

    gen = torch.Generator().manual_seed(seed + 1)
    theta = torch.randn(budget, p.dim, generator=gen)
    x = p.simulate(theta, gen)
    prior = torch.distributions.MultivariateNormal(torch.zeros(p.dim), torch.eye(p.dim))
    torch.manual_seed(seed)
    inference = NPE(prior=prior, show_progress_bars=False, tracker=_NoTracker())
    with contextlib.redirect_stdout(io.StringIO()):  # its "converged after …" line
        inference.append_simulations(theta, x).train(max_num_epochs=max_epochs)
    posterior = inference.build_posterior()
    samples = posterior.sample((n_out,), x=p.x_o, show_progress_bars=False)
    epochs = inference._summary["epochs_trained"][-1]  # sbi keeps the count only there
    return [("sbi NPE (MAF)", samples, f"{epochs} epochs, {budget} sims")]


def sbi_version() -> str | None:
    try:
        import sbi
    except ImportError:
        return None
    return str(sbi.__version__)


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------


def fmt(v: float, digits: int = 3) -> str:
    return "n/a" if math.isnan(v) else f"{v:.{digits}f}"


def bench(dim: int, args: argparse.Namespace, npe: bool) -> list[str]:
    """All rows for one dimension."""
    eps, c = PROBLEMS.get(dim, (args.eps, args.centre))
    eps = args.eps if args.eps is not None else eps
    c = args.centre if args.centre is not None else c
    if eps is None or c is None:
        raise SystemExit(f"no default ε and c for D = {dim}: pass --eps and --centre")
    p = Problem(dim, eps, c)
    n, seed = args.samples, args.seed
    t0 = time.perf_counter()
    ref, draws = p.reference(seed + 1000, want=max(50_000, 4 * n))
    # the floor row's sample is held out of the reference the others are measured against
    floor = ref[n : 2 * n]
    metrics = Metrics(torch.cat([ref[:n], ref[2 * n :]]), n, seed)
    print(f"D = {dim}: ε = {eps}, x_o = {c}·1; reference: {len(ref)} of {draws} prior draws "
          f"in the ball (acceptance {len(ref) / draws:.3g}), {time.perf_counter() - t0:.1f} s; "
          f"C2ST: {metrics.c2st_name}", flush=True)  # fmt: skip
    rows: list[str] = []

    def add(budget: str, name: str, x: Tensor, secs: float | None, note: str) -> None:
        m = metrics(x)
        if m["n"] < n:  # a small population: what an exact sample of that size scores
            e = metrics(floor[: m["n"]])
            note += f"; exact at n={m['n']}: mean err {fmt(e['mean'])}, C2ST {fmt(e['c2st'])}"
        t = "—" if secs is None else f"{secs:.1f}"
        rows.append(
            f"| {dim} | {budget} | {name} | {m['n']} | {fmt(m['mean'])} | "
            f"{fmt(m['cov'])} | {fmt(m['c2st'])} | {t} | {note} |"
        )
        print("  " + rows[-1], flush=True)

    # floors: a perfect answer with as many samples
    add("—", "floor: exact (independent rejection sample)", floor, None, "")
    g = torch.Generator().manual_seed(seed + 2)
    diag = metrics.mean + metrics.cov.diagonal().sqrt() * torch.randn(n, dim, generator=g)
    add("—", "floor: best diagonal Gaussian", diag, None, "the reference's moments")

    runs: list[tuple[Callable[..., list[tuple[str, Tensor, str]]], tuple[Any, ...]]] = [
        (run_subset, ()),
        (run_tune, ("mace", Score(p))),
        (run_tune, ("is", Score(p))),
        (run_tune, ("is", Indicator(p))),
    ]
    if npe:
        runs.append((run_npe, (args.npe_max_epochs,)))
    for budget in args.budgets:
        for fn, extra in runs:
            t0 = time.perf_counter()
            out = fn(p, budget, n, seed, *extra)
            secs = time.perf_counter() - t0
            for name, x, note in out:
                add(str(budget), name, x, secs, note)
        if not npe:
            rows.append(f"| {dim} | {budget} | sbi NPE | not installed | | | | | |")
            print("  " + rows[-1], flush=True)
    return rows


def main() -> None:
    print(f"machine: {machine_line()}")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 16])
    ap.add_argument("--budgets", type=int, nargs="+", default=[4000, 16000, 64000])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=2000, help="samples per method and C2ST side")
    ap.add_argument("--npe-max-epochs", type=int, default=300)
    ap.add_argument(
        "--threads", type=int, default=1,
        help="torch threads (default 1: on a busy 2-core machine 2 threads made NPE's "
        "small training steps ~10x slower)",
    )  # fmt: skip
    ap.add_argument("--eps", type=float, help="ball radius ε, for a D not in the defaults")
    ap.add_argument("--centre", type=float, help="x_o = c·(1, …, 1), for a D not in the defaults")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    warm_up()  # torch's one-time optimiser import, out of the first timed run

    version = sbi_version()
    print(f"mace {mace.__version__}, torch {torch.__version__}, "
          f"sbi {version or 'not installed'}, {args.threads} torch thread(s)\n")  # fmt: skip
    t0 = time.perf_counter()
    rows = [row for dim in args.dims for row in bench(dim, args, version is not None)]
    print("\n| D | budget | method | samples | mean err | cov err | C2ST | time (s) | notes |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

"""method="subset": samples of the prior conditioned on S ≥ level, checked against analytic
and rejection-sampling references; MACE on the same cases collapses. Also the per-draw
diagnostics of every method, the noise protocol of the built-in models, and the errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats as st
import torch
from scipy.optimize import brentq
from torch import Tensor

import mace
from mace.models import Gaussian, GaussianMixture

LEVEL = math.exp(-1.0)  # the event of the peaked scores below: distance ≤ its radius


class Peak:
    """S(x) = exp(−‖x − centre‖ / radius): the event S ≥ e⁻¹ is the ball of that radius,
    and the score's mode (where MACE goes) is its centre."""

    def __init__(self, centre: Tensor, radius: float) -> None:
        self.centre, self.radius = centre, radius

    def score(self, x: Tensor) -> Tensor:
        return torch.exp(-(x - self.centre).norm(dim=1) / self.radius)


def subset(model, task, n=2000, sims=200_000, steps=50, **kw):
    return mace.tune(
        model, task, method="subset", level=LEVEL, samples=n, steps=steps, resample_every=1,
        quantile=0.5, lr=1e-2, simulations=sims, progress=False, **kw
    )  # fmt: skip


def mace_run(model, task):
    return mace.tune(model, task, steps=600, samples=256, resample_every=8, quantile=1 / 16,
                     lr=0.05, progress=False)  # fmt: skip


def test_1d_truncated_normal_at_probability_1e4():
    r = 0.25
    a = brentq(lambda a: st.norm.cdf(a + r) - st.norm.cdf(a - r) - 1e-4, 0.0, 10.0)
    task = Peak(torch.tensor([a]), r)
    res = subset(Gaussian(1), task)
    x, s = res.population
    assert res.reached and "reached" in res.message and bool((s >= LEVEL).all())
    ref = st.truncnorm(a - r, a + r)  # N(0, 1) restricted to [a − r, a + r]
    assert abs(float(x.mean()) - ref.mean()) <= 0.05 * ref.std()
    assert abs(float(x.std()) - ref.std()) <= 0.05 * ref.std()
    assert 0.5e-4 < res.probability < 2e-4  # P(event) = 1e-4
    assert res.simulations <= 200_000 and len(res.levels) >= 3
    # the tuned Gaussian is fitted to the population (its maximum-likelihood moments)
    with torch.no_grad():
        y = res.model.sample(20_000)
    assert abs(float(y.std()) - ref.std()) <= 0.05 * ref.std()
    # MACE goes to the mode and collapses
    m = mace_run(Gaussian(1), task)
    with torch.no_grad():
        ym = m.model.sample(20_000)
    assert float(ym.std()) <= 0.2 * ref.std()


def test_16d_ball_matches_a_monte_carlo_reference():
    d = 16
    centre = torch.full((d,), 0.5)
    task = Peak(centre, 2.5)
    g = torch.Generator().manual_seed(0)
    prior = torch.randn(2_000_000, d, generator=g)
    ref = prior[(prior - centre).norm(dim=1) <= 2.5]
    assert 1e-3 < len(ref) / len(prior) < 1e-1
    res = subset(Gaussian(d), task, n=4000)
    x, _ = res.population
    mean_err = float((x.mean(0) - ref.mean(0)).norm() / ref.mean(0).norm())
    cov_err = float(torch.linalg.matrix_norm(x.T.cov() - ref.T.cov()) /
                    torch.linalg.matrix_norm(ref.T.cov()))  # fmt: skip
    assert mean_err <= 0.1 and cov_err <= 0.1, (mean_err, cov_err)
    m = mace_run(Gaussian(d), task)
    with torch.no_grad():
        ym = m.model.sample(20_000)
    assert float(ym.std(0).mean()) <= 0.2 * float(ref.std(0).mean())


def test_a_mixture_prior_keeps_both_modes_with_their_masses():
    prior = GaussianMixture([[-3.0], [3.0]], std=1.0, weights=[0.3, 0.7])

    # an event around both modes: | |x| − 3 | ≤ 0.3
    class Ring:
        def score(self, x: Tensor) -> Tensor:
            return torch.exp(-((x[:, 0].abs() - 3.0).abs()) / 0.3)

    res = subset(prior, Ring(), n=3000)
    x, _ = res.population
    g = torch.Generator().manual_seed(1)
    draw = prior.sample_from_noise(torch.randn(1_000_000, 2, generator=g))
    ref = draw[((draw[:, 0].abs() - 3.0).abs() <= 0.3)]
    for side in (-1, 1):
        want = float((torch.sign(ref[:, 0]) == side).double().mean())
        got = float((torch.sign(x[:, 0]) == side).double().mean())
        assert abs(got - want) <= 0.1 * want, (side, got, want)
    m = mace_run(GaussianMixture([[-3.0], [3.0]], std=1.0, weights=[0.3, 0.7]), Ring())
    with torch.no_grad():
        ym = m.model.sample(20_000)
    side = float((ym[:, 0] > 0).double().mean())
    assert side < 0.1 or side > 0.9  # one mode


def test_an_unreachable_level_is_reported_not_silent():
    task = Peak(torch.tensor([0.0]), 0.1)

    class Low:
        def score(self, x: Tensor) -> Tensor:
            return 0.3 * task.score(x)  # never reaches e⁻¹ ≈ 0.37

    res = subset(Gaussian(1), Low(), n=500, sims=60_000)
    assert res.reached is False
    assert res.message.startswith("level not reached: final level")
    assert "NOT reached" in repr(res) and res.message in res.summary()
    assert max(res.levels) < LEVEL and len(res.population[1]) > 0


def test_budget_and_noise_protocol_errors():
    class NoNoise:
        def __init__(self) -> None:
            self.g = Gaussian(1)

        def sample(self, n: int) -> Tensor:
            return self.g.sample(n)

        def log_prob(self, x: Tensor) -> Tensor:
            return self.g.log_prob(x)

        def tunable_parameters(self):
            return self.g.tunable_parameters()

    task = Peak(torch.tensor([0.0]), 1.0)
    with pytest.raises(mace.InputError, match=r"^model: expected a model that maps"):
        subset(NoNoise(), task, n=10, sims=100)
    with pytest.raises(mace.InputError, match=r"^level: expected"):
        mace.tune(Gaussian(1), task, method="subset", steps=2, samples=4, resample_every=1,
                  quantile=0.5, lr=0.1, progress=False)  # fmt: skip
    with pytest.raises(mace.InputError, match=r"^simulations: expected at least samples"):
        subset(Gaussian(1), task, n=100, sims=50)
    with pytest.raises(mace.InputError, match=r"^p0: expected"):
        subset(Gaussian(1), task, n=10, sims=100, p0=1.0)
    res = subset(Gaussian(1), task, n=100, sims=300)  # a budget of 3 batches
    assert res.simulations <= 300


def test_noise_maps_of_the_built_in_models():
    g = Gaussian(3, mean=1.0, std=2.0)
    eps = torch.randn(5, 3)
    torch.testing.assert_close(g.sample_from_noise(eps), 1.0 + 2.0 * eps)
    mix = GaussianMixture([[-5.0, 0.0], [5.0, 0.0]], std=0.1, weights=[0.25, 0.75])
    x = mix.sample_from_noise(torch.randn(40_000, 3, generator=torch.Generator().manual_seed(0)))
    assert abs(float((x[:, 0] > 0).double().mean()) - 0.75) < 0.01
    vae = mace.priors.load("boxes")
    draw = vae.sample_from_noise(torch.zeros(2, vae.noise_dim))
    assert draw.points.shape == (2, 2048, 3) and torch.equal(draw.z, torch.zeros(2, 128))
    ik = mace.priors.load("panda-ik", target=[0.3, 0.1, 0.4])
    q = ik.sample_from_noise(torch.randn(8, ik.noise_dim))
    assert q.shape == (8, 7) and bool((q >= ik.lower).all() and (q <= ik.upper).all())
    # the map and sample() agree in distribution: the same mean joint angles
    a = ik.sample_from_noise(torch.randn(20_000, ik.noise_dim)).mean(0)
    b = ik.sample(20_000, generator=torch.Generator().manual_seed(0)).mean(0)
    assert float((a - b).abs().max()) < 0.05
    with pytest.raises(mace.InputError, match=r"^eps: expected"):
        g.sample_from_noise(torch.zeros(2, 4))


def test_every_method_records_the_diagnostics_on_every_draw():
    task = Peak(torch.tensor([2.0, 0.0]), 1.0)
    for method in ("mace", "is", "best"):
        r = mace.tune(Gaussian(2), task, method=method, steps=40, samples=64, resample_every=4,
                      quantile=0.25, lr=0.05, level=0.5, progress=False)  # fmt: skip
        h = r.history
        draws = h.resampled
        assert not np.isnan(h.level[draws]).any() and np.isnan(h.level[~draws]).all()
        assert ((h.above[draws] >= 0) & (h.above[draws] <= 1)).all()
        assert ((h.ess[draws] > 0) & (h.ess[draws] <= 1 + 1e-9)).all()
        assert h.kl[draws][0] == pytest.approx(0.0, abs=1e-9)  # the first draw is the prior's
        if method == "mace":
            assert h.kl[draws][-1] > 0.5 and h.ess[draws][-1] < 0.9  # it moved away
        assert "diagnostics (last draw)" in r.summary()
    sub = subset(Gaussian(2), task, n=200, sims=4000)
    h = sub.history
    d = h.resampled
    assert ((h.acceptance[d][1:] >= 0) & (h.acceptance[d][1:] <= 1)).all()
    assert ((h.beta[d][1:] > 0) & (h.beta[d][1:] <= 1)).all()
    assert h.kl[d][-1] == pytest.approx(-math.log(sub.probability))

"""The autoregressive IK prior: exact mixture log-likelihood, sampling, training, tuning."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import mace
from mace.models import AutoregressiveIK, ik_training_data
from mace.robots import Panda
from mace.tasks import ReachTask, scenes


def _small(dof: int = 3, **kw) -> AutoregressiveIK:
    torch.manual_seed(0)
    lo = -np.arange(1, dof + 1, dtype=float)
    return AutoregressiveIK(lo, -lo, hidden=16, layers=2, **kw)


def test_paper_architecture() -> None:
    m = AutoregressiveIK.for_robot(Panda(), reach=0.9)
    assert len(m.nets) == 7
    linears = [x for x in m.nets[3] if isinstance(x, torch.nn.Linear)]
    assert [lin.out_features for lin in linears] == [200] * 5 + [6]
    assert linears[0].in_features == 3 + 3
    assert sum(isinstance(x, torch.nn.LeakyReLU) for x in m.nets[0]) == 5
    assert len(m.tunable_parameters()) == len(list(m.parameters()))


def test_log_prob_is_the_mixture_density() -> None:
    m = _small(dof=2)
    x = torch.tensor([[0.3, -1.2], [-0.9, 0.5]])
    target = torch.tensor([0.1, 0.2, 0.3])
    got = m.log_prob(x, target)
    # by hand: normalise, evaluate each joint's mixture, add the Jacobian
    u = 2 * (x - m.lower) / (m.upper - m.lower) - 1
    inp = target.expand(2, 3)
    want = torch.zeros(2)
    for i in range(2):
        out = m.nets[i](inp)
        w = torch.softmax(out[:, :2], 1)
        mu, s = out[:, 2:4], out[:, 4:].clamp(-7, 2).exp()
        dens = (
            w * torch.exp(-0.5 * ((u[:, i : i + 1] - mu) / s) ** 2) / (s * math.sqrt(2 * math.pi))
        ).sum(1)
        want += dens.log()
        inp = torch.cat([inp, u[:, i : i + 1]], 1)
    want += torch.log(2 / (m.upper - m.lower)).sum()
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_density_integrates_to_one_in_1d() -> None:
    m = _small(dof=1)
    q = torch.linspace(-30, 30, 200001)[:, None]
    with torch.no_grad():
        p = m.log_prob(q, torch.zeros(3)).exp()
    assert float(torch.trapezoid(p, q[:, 0])) == pytest.approx(1.0, abs=1e-3)


def test_sampling_matches_log_prob() -> None:
    m = _small(dof=1)
    with torch.no_grad():
        s = m.sample(200_000, torch.zeros(3), generator=torch.Generator().manual_seed(1))
        hist, edges = np.histogram(s.numpy()[:, 0], bins=40, range=(-1.0, 1.0), density=False)
        mids = torch.tensor((edges[:-1] + edges[1:]) / 2, dtype=torch.float32)[:, None]
        p = m.log_prob(mids, torch.zeros(3)).exp().numpy() * (edges[1] - edges[0])
    np.testing.assert_allclose(hist / 200_000, p, atol=3e-3)


def test_fit_learns_a_conditional_and_tune_runs() -> None:
    robot = Panda(base_position=scenes.BASE_POSITION)
    q, ee = ik_training_data(robot, 1000, seed=0)
    assert q.shape == (1000, 7) and ee.shape == (1000, 3) and q.dtype == np.float32
    assert not ReachTask(ee[0], [], robot).check(q).collides.any()
    m = AutoregressiveIK.for_robot(robot, hidden=32, layers=2)
    losses = m.fit(q, ee, steps=40, batch_size=128, lr=3e-3)
    assert np.mean(losses[-10:]) < np.mean(losses[:10])
    scene = scenes.wall()
    m.set_target(scene.target)
    x = m.sample(16)
    assert x.shape == (16, 7)
    task = ReachTask.from_scene(scene)
    res = mace.tune(
        m, task, steps=4, samples=32, resample_every=2, quantile=1 / 8, lr=1e-4, progress=False
    )
    assert len(res.history) == 4
    # the prior is left untouched
    assert torch.equal(m.target, torch.tensor(scene.target, dtype=torch.float32))


def test_bad_arguments() -> None:
    m = _small()
    with pytest.raises(mace.InputError, match="x"):
        m.log_prob(torch.zeros(4, 2))
    with pytest.raises(mace.InputError, match="target"):
        m.set_target([0.0, math.nan, 0.0])
    with pytest.raises(mace.InputError, match="target"):
        m.sample(3, torch.zeros(2, 3))
    with pytest.raises(mace.InputError, match="n"):
        m.sample(-1)
    with pytest.raises(mace.InputError, match="upper"):
        AutoregressiveIK([0.0, 1.0], [1.0, 0.5])
    assert m.sample(0).shape == (0, 3)

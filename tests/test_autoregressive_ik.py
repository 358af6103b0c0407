"""The autoregressive IK prior: exact mixture log-likelihood, sampling, training, tuning."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import Tensor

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
    ws = list(m.mlp.weights)
    # 7 nets: 5 hidden layers of 200, then 3 outputs x 2 components; net i sees 3 + i inputs
    assert [tuple(w.shape) for w in ws] == [(7, 9, 200)] + [(7, 200, 200)] * 4 + [(7, 200, 6)]
    assert m.mlp.inputs == [3, 4, 5, 6, 7, 8, 9]
    assert bool((ws[0][3, 6:] == 0).all()) and bool((ws[0][3, :6] != 0).any())
    assert len(m.tunable_parameters()) == len(list(m.parameters())) == 12
    # the stacked evaluation equals the nets one by one
    x = torch.randn(5, 9)
    allout = m.mlp.forward_all(
        x[None].expand(7, 5, 9) * (torch.arange(9) < torch.arange(3, 10)[:, None])[:, None]
    )
    for i in range(7):
        torch.testing.assert_close(allout[i], m.net_output(i, x[:, : 3 + i]), rtol=1e-5, atol=1e-5)


def test_masked_first_layer_weights_get_no_gradient() -> None:
    m = _small(dof=3)
    loss = -m.log_prob(torch.rand(16, 3), torch.zeros(3)).mean()
    loss.backward()
    g = m.mlp.weights[0].grad
    assert bool((g[0, 3:] == 0).all()) and bool((g[1, 4:] == 0).all())
    assert bool((g[2] != 0).any())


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
        out = m.net_output(i, inp)
        w = torch.softmax(out[:, :2], 1)
        mu = 1.1 * torch.tanh(out[:, 2:4])
        min_std = 0.0025 * 2 / (m.upper[i] - m.lower[i])
        s = min_std + torch.nn.functional.softplus(out[:, 4:])
        dens = (
            w * torch.exp(-0.5 * ((u[:, i : i + 1] - mu) / s) ** 2) / (s * math.sqrt(2 * math.pi))
        ).sum(1)
        want += dens.log()
        inp = torch.cat([inp, u[:, i : i + 1]], 1)
    want += torch.log(2 / (m.upper - m.lower)).sum()
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def _push_last_layer(m: AutoregressiveIK, mean: float, std: float) -> None:
    """Make every joint's mixture output constant raw values (zero weights)."""
    with torch.no_grad():
        w, b = m.mlp.weights[-1], m.mlp.biases[-1]
        w.zero_()
        k = m.components
        b[..., :k] = 0.0
        b[..., k : 2 * k] = mean
        b[..., 2 * k :] = std


def test_means_are_bounded_and_std_has_a_floor() -> None:
    m = _small(dof=2)
    # raw mean +50 -> tanh saturates at 1.1 (normalised); raw std -50 -> softplus ~ 0
    _push_last_layer(m, 50.0, -50.0)
    with torch.no_grad():
        _, mu, std = m._mixture(0, torch.zeros(1, 3))
    torch.testing.assert_close(mu, torch.full_like(mu, 1.1))
    want = 0.0025 * 2 / float(m.upper[0] - m.lower[0])
    torch.testing.assert_close(std, torch.full_like(std, want))
    # in joint units: the smallest std is 0.0025 (rad)
    assert float(std[0, 0]) * float(m.upper[0] - m.lower[0]) / 2 == pytest.approx(0.0025)


def test_samples_respect_the_limits() -> None:
    m = _small(dof=3)
    _push_last_layer(m, 50.0, 0.0)  # means 5 % beyond the upper limits, wide components
    with torch.no_grad():
        x = m.sample(5000, torch.zeros(3), generator=torch.Generator().manual_seed(0))
    assert bool((x >= m.lower).all() and (x <= m.upper).all())
    assert bool((x == m.upper).any())  # the tail beyond the limit is clipped onto it
    assert torch.isfinite(m.log_prob(x, torch.zeros(3))).all()


#: Buffers that AutoregressiveIK.load recomputes from the config instead of reading.
_DERIVED = {"lower", "upper", "cond_center", "cond_scale", "min_std_u"}


def test_export_and_load_round_trip(tmp_path) -> None:
    m = _small(dof=3, cond_center=[0.1, 0.2, 0.3])
    path = m.export(tmp_path / "ik.pt", metadata={"note": "x"})
    # the one weights layout of mace._weights, float16 throughout (no int8)
    payload = torch.load(path, weights_only=True)
    assert payload["format"] == "mace-autoregressive-ik/2" and payload["config"] == m.config
    assert payload["packed"]["int8"] == {}
    assert all(v.dtype == torch.float16 for v in payload["packed"]["tensors"].values())
    back = AutoregressiveIK.load(path)
    assert back.metadata["note"] == "x" and back.metadata["format"] == "mace-autoregressive-ik/2"
    assert back.config == m.config
    for name, p in m.state_dict().items():  # the config's buffers are recomputed exactly
        want = p if name in _DERIVED else p.half().float()
        torch.testing.assert_close(back.state_dict()[name], want, rtol=0, atol=0)
    x = m.sample(64, torch.zeros(3), generator=torch.Generator().manual_seed(0))
    # float16 storage: close, not equal
    torch.testing.assert_close(
        back.log_prob(x, torch.zeros(3)), m.log_prob(x, torch.zeros(3)), rtol=1e-2, atol=5e-2
    )
    torch.save({"format": "something else"}, tmp_path / "bad.pt")
    with pytest.raises(mace.InputError, match="^path: .* is not a mace autoregressive-ik weights"):
        AutoregressiveIK.load(tmp_path / "bad.pt")


def test_version_1_weights_still_load(tmp_path) -> None:
    # the layout of earlier releases (and of the shipped panda-ik.pt): a float16 state_dict
    m = _small(dof=3, cond_center=[0.1, 0.2, 0.3])
    state = {k: v.half() for k, v in m.state_dict().items()}
    payload = {"format": "mace-autoregressive-ik/1", "config": m.config, "state_dict": state}
    torch.save(payload, tmp_path / "old.pt")
    back = AutoregressiveIK.load(tmp_path / "old.pt")
    assert back.metadata["format"] == "mace-autoregressive-ik/1"
    for name, p in m.state_dict().items():
        want = p if name in _DERIVED else p.half().float()
        torch.testing.assert_close(back.state_dict()[name], want, rtol=0, atol=0)
    from mace.priors import WEIGHTS_DIR

    assert torch.load(WEIGHTS_DIR / "panda-ik.pt", weights_only=True)["format"] == (
        "mace-autoregressive-ik/1"
    )
    shipped = AutoregressiveIK.load(WEIGHTS_DIR / "panda-ik.pt")
    assert shipped.dof == 7 and shipped.metadata["iterations_done"] == 2800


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
    # the edge bins also hold the tail mass clipped onto the limits
    np.testing.assert_allclose(hist[1:-1] / 200_000, p[1:-1], atol=3e-3)
    assert hist[0] / 200_000 >= p[0] - 3e-3 and hist[-1] / 200_000 >= p[-1] - 3e-3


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
    with pytest.raises(mace.InputError, match=r"^x: expected shape \(n, 3\), got shape \(4, 2\)"):
        m.log_prob(torch.zeros(4, 2))
    with pytest.raises(mace.InputError, match="^target: expected 3 finite numbers"):
        m.set_target([0.0, math.nan, 0.0])
    with pytest.raises(mace.InputError, match=r"^target: expected shape \(3,\) or \(3, 3\)"):
        m.sample(3, torch.zeros(2, 3))
    with pytest.raises(mace.InputError, match="^n: expected an integer ≥ 0, got -1"):
        m.sample(-1)
    with pytest.raises(mace.InputError, match="^upper: expected finite joint limits > lower"):
        AutoregressiveIK([0.0, 1.0], [1.0, 0.5])
    with pytest.raises(mace.InputError, match=r"^upper: expected shape \(2,\) like lower"):
        AutoregressiveIK([0.0, 1.0], [1.0])
    with pytest.raises(mace.InputError, match="^min_std: expected a finite number > 0, got 0.0"):
        AutoregressiveIK([0.0], [1.0], min_std=0.0)
    with pytest.raises(mace.InputError, match="^layers: expected an integer ≥ 0, got -1"):
        AutoregressiveIK([0.0], [1.0], layers=-1)
    assert m.sample(0).shape == (0, 3)


# ---------------------------------------------------------------- the Rust kernels vs torch


def _both(m: AutoregressiveIK, fn):
    """``fn(m)`` with the Rust kernels and with the torch reference implementation."""
    m.native = True
    a = fn(m)
    m.native = False
    try:
        return a, fn(m)
    finally:
        m.native = True


@pytest.mark.parametrize("n", [1, 2, 63, 700])
def test_rust_sampler_matches_torch(n: int) -> None:
    m = AutoregressiveIK.for_robot(Panda(), reach=0.9)  # the paper's size, random weights
    m.set_target([0.3, -0.2, 0.5])
    assert m._native_ok()
    targets = torch.rand(n, 3)
    for target in (None, targets):

        def draw(mm: AutoregressiveIK, target=target) -> Tensor:
            return mm.sample(n, target, generator=torch.Generator().manual_seed(5))

        a, b = _both(m, draw)
        assert a.dtype == b.dtype == torch.float32 and a.shape == b.shape == (n, 7)
        # the same random numbers give the same draws, up to float32 rounding (a component
        # choice could flip on a rounding tie; none does here)
        torch.testing.assert_close(a, b, rtol=0, atol=2e-4)
        assert bool(((a >= m.lower) & (a <= m.upper)).all())


def test_rust_sampler_is_reproducible_and_cpu_only() -> None:
    m = _small(dof=4)
    a = m.sample(1000, generator=torch.Generator().manual_seed(1))
    b = m.sample(1000, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    m64 = _small(dof=4).double()
    assert m64._native_ok() is False  # float64 weights: torch runs it
    assert m64.sample(5).shape == (5, 4)


@pytest.mark.parametrize("n", [2, 5, 300])
def test_rust_log_prob_and_gradient_match_torch(n: int, monkeypatch) -> None:
    from mace.models import autoregressive

    monkeypatch.setattr(autoregressive, "NATIVE_LOG_PROB_MIN_ROWS", 1)  # Rust at every size
    m = AutoregressiveIK.for_robot(Panda(), reach=0.9)
    x = m.sample(n, torch.rand(n, 3), generator=torch.Generator().manual_seed(2))
    targets = torch.rand(n, 3)
    weights = torch.linspace(-1.0, 2.0, n)

    def lp_and_grads(mm: AutoregressiveIK, target) -> tuple[Tensor, list[Tensor]]:
        mm.zero_grad(set_to_none=True)
        lp = mm.log_prob(x, target)
        (weights * lp).sum().backward()
        return lp.detach(), [p.grad.clone() for p in mm.mlp.parameters()]

    for target in (targets, None):
        (lp_a, g_a), (lp_b, g_b) = _both(m, lambda mm, t=target: lp_and_grads(mm, t))
        torch.testing.assert_close(lp_a, lp_b, rtol=1e-5, atol=1e-3)
        for ga, gb in zip(g_a, g_b, strict=True):
            assert float((ga - gb).norm() / gb.norm()) < 1e-4
    # the masked first-layer rows still get exactly zero gradient
    g0 = g_a[0]
    assert bool((g0[0, 3:] == 0).all()) and bool((g0[5, 8:] == 0).all())


def test_log_prob_gradient_with_respect_to_x_uses_torch() -> None:
    m = _small(dof=3)
    x = (torch.rand(100, 3) - 0.5).requires_grad_()
    m.log_prob(x).sum().backward()  # the Rust kernel has no gradient for x: torch's path
    assert x.grad is not None and bool(torch.isfinite(x.grad).all())


def test_rust_kernels_reject_bad_arrays() -> None:
    from mace import _core

    m = _small(dof=3)
    model = m._native_args()
    w, b, min_std, mean_range, k = model
    cond = np.zeros(3, dtype=np.float32)
    pick = np.full((4, 3), 0.5, dtype=np.float32)
    g = np.ones(4, np.float32)
    with pytest.raises(mace.InputError, match="eps"):
        _core.ar_mixture_sample(model, cond, pick, pick[:, :2].copy())
    with pytest.raises(mace.InputError, match="cond"):
        _core.ar_mixture_sample(model, np.zeros((2, 3), np.float32), pick, pick)
    with pytest.raises(mace.InputError, match="weights"):
        _core.ar_mixture_sample((w[:-1], b[:-1], min_std, mean_range, k), cond, pick, pick)
    with pytest.raises(mace.InputError, match="weights"):  # 6 outputs are not 3 components
        _core.ar_mixture_sample((w, b, min_std, mean_range, 3), cond, pick, pick)
    gw, gb = [np.empty_like(a) for a in w], [np.empty_like(a) for a in b]
    lp, tape = _core.ar_mixture_log_prob_tape(model, cond, pick)
    assert lp.shape == (4,)
    with pytest.raises(mace.InputError, match="grad_weights"):
        _core.ar_mixture_backward(model, tape, pick, g, gw[:1], gb)
    with pytest.raises(mace.InputError, match="tape"):  # the tape of other rows
        _core.ar_mixture_backward(model, tape, pick[:2].copy(), g[:2].copy(), gw, gb)
    with pytest.raises(TypeError, match="borrowed"):  # an output aliasing an input
        _core.ar_mixture_backward(model, tape, pick, g, w, gb)
    _core.ar_mixture_backward(model, tape, pick, g, gw, gb)
    assert all(np.isfinite(a).all() for a in gw + gb)
    with pytest.raises(TypeError):
        _core.ar_mixture_log_prob(model, cond, pick.astype(np.float64))


@pytest.mark.parametrize("n", [1, 2, 16])  # the wall's 2 elites, the box's 16
def test_fused_gradient_step_matches_autograd(n: int, monkeypatch) -> None:
    from mace.models import autoregressive

    monkeypatch.setattr(autoregressive, "NATIVE_FUSED_MIN_ROWS", 1)  # Rust at every size
    m = AutoregressiveIK.for_robot(Panda(), reach=0.9)
    m.set_target([0.3, -0.2, 0.5])
    x = m.sample(n, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():  # stale gradients must be overwritten, not accumulated
        for p in m.parameters():
            p.grad = torch.full_like(p, 7.0)
    loss = m.nll_backward_(x)
    fused = [p.grad.clone() for p in m.parameters()]
    m.zero_grad(set_to_none=True)
    want = -m.log_prob(x).mean()
    want.backward()
    torch.testing.assert_close(loss, want.detach(), rtol=1e-5, atol=1e-4)
    for a, p in zip(fused, m.parameters(), strict=True):
        assert float((a - p.grad).norm() / p.grad.norm()) < 1e-4
    # off the fast path (torch implementation) the same contract holds
    m.native = False
    torch.testing.assert_close(m.nll_backward_(x), want.detach(), rtol=1e-5, atol=1e-4)
    for a, p in zip(fused, m.parameters(), strict=True):
        assert float((a - p.grad).norm() / p.grad.norm()) < 1e-4
    with pytest.raises(mace.InputError, match=r"^x: expected shape \(n, 7\), got shape \(3, 2\)"):
        m.nll_backward_(torch.zeros(3, 2))


def test_tune_uses_the_fused_step_with_the_same_result() -> None:
    scene = scenes.box()
    task = ReachTask.from_scene(scene)
    prior = AutoregressiveIK.for_robot(scene.robot, hidden=32, layers=2)
    prior.set_target(scene.target)
    kw = dict(steps=6, samples=256, resample_every=3, quantile=1 / 16, lr=1e-3, progress=False)
    calls = []

    class Counting(AutoregressiveIK):
        def nll_backward_(self, x, target=None):  # type: ignore[override]
            calls.append(len(x))
            return super().nll_backward_(x, target)

    counted = Counting.for_robot(scene.robot, hidden=32, layers=2)
    counted.load_state_dict(prior.state_dict())
    a = mace.tune(counted, task, **kw, seed=3)
    assert calls == [8] * 6  # ⌊256/2 · 1/16⌋ elites per step
    plain = AutoregressiveIK.for_robot(scene.robot, hidden=32, layers=2)
    plain.load_state_dict(prior.state_dict())
    plain.nll_backward_ = None  # type: ignore[assignment,method-assign]  # the generic path
    b = mace.tune(plain, task, **kw, seed=3)
    np.testing.assert_allclose(a.history.loss, b.history.loss, rtol=1e-4, atol=1e-4)
    for pa, pb in zip(a.model.parameters(), b.model.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=1e-4, atol=1e-5)

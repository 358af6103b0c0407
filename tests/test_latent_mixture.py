"""LatentMixtureVAE: a mixture-of-Gaussians latent prior over a frozen point-cloud VAE."""

from __future__ import annotations

import copy
import math
from typing import Any

import pytest
import torch

import mace
from mace.models import (
    LatentFlowVAE,
    LatentKernelVAE,
    LatentMixtureVAE,
    LatentPriorVAE,
    LatentSamples,
    PointCloudVAE,
)

D = 8
SIGMA_Z = 0.2


def tiny_vae(seed: int = 0) -> PointCloudVAE:
    torch.manual_seed(seed)
    vae = PointCloudVAE(
        latent_dim=D, num_points=64, encoder_channels=(16, 32), encoder_hidden=32,
        decoder_channels=(32, 64), sigma_z=SIGMA_Z,
    )  # fmt: skip
    return vae.requires_grad_(False).eval()


@pytest.fixture()
def vae() -> PointCloudVAE:
    return tiny_vae()


def set_two_components(model: LatentMixtureVAE) -> None:
    """A 2-component mixture with distinct means, per-dimension σ and weights 0.3 / 0.7."""
    with torch.no_grad():
        model.means.copy_(torch.stack([torch.full((D,), 0.5), torch.linspace(-0.6, 0.2, D)]))
        model.log_sigmas.copy_(
            torch.stack([torch.linspace(0.05, 0.2, D), torch.full((D,), 0.1)]).log()
        )
        model.logits.copy_(torch.tensor([0.3, 0.7]).log())


def two_mode_population(n: int, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """n latents: 30% around +0.6 (σ 0.05), 70% around −0.4 (σ 0.1); and the mode labels."""
    g = torch.Generator().manual_seed(seed)
    first = torch.rand(n, generator=g) < 0.3
    eps = torch.randn(n, D, generator=g)
    z = torch.where(first[:, None], 0.6 + 0.05 * eps, -0.4 + 0.1 * eps)
    return z, first


def test_starts_as_the_prior(vae: PointCloudVAE) -> None:
    prior = LatentPriorVAE(vae)
    model = LatentMixtureVAE(vae, components=5)
    assert model.components == 5 and model.latent_dim == D and model.noise_dim == D + 1
    assert model.tunable_parameters() == [model.means, model.log_sigmas, model.logits]
    assert all(not p.requires_grad for p in model.vae.parameters())
    torch.testing.assert_close(model.weights.detach(), torch.full((5,), 0.2))
    torch.testing.assert_close(model.sigmas.detach(), torch.full((5, D), SIGMA_Z))
    model.train()
    assert model.training and not model.vae.training

    z = 0.5 * torch.randn(64, D)
    torch.testing.assert_close(
        model.latent_log_prob(z), prior.latent_log_prob(z), atol=1e-5, rtol=0
    )
    draw = prior.sample(16)
    torch.testing.assert_close(model.log_prob(draw), prior.log_prob(draw), atol=1e-5, rtol=0)

    eps = torch.randn(32, D + 1)
    mixed = model.sample_from_noise(eps)
    assert isinstance(mixed, LatentSamples) and len(mixed) == 32
    torch.testing.assert_close(mixed.z, prior.mu + prior.sigma * eps[:, :D])
    torch.testing.assert_close(mixed.points, vae.decode(mixed.z))
    # the same generator gives the same draw as the diagonal prior
    ours = model.sample(12, generator=torch.Generator().manual_seed(3))
    theirs = prior.sample(12, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(ours.z, theirs.z)
    assert not ours.points.requires_grad and not ours.z.requires_grad


def test_component_choice_follows_the_normal_cdf(vae: PointCloudVAE) -> None:
    model = LatentMixtureVAE(vae, components=3)
    with torch.no_grad():
        model.logits.copy_(torch.tensor([0.2, 0.5, 0.3]).log())
    # u = Φ(e): the first c with u < cumsum(w)[c] = (0.2, 0.7, 1.0)
    u = torch.tensor([0.0001, 0.19, 0.21, 0.69, 0.71, 0.9999])
    eps = torch.zeros(len(u), D + 1)
    eps[:, D] = math.sqrt(2.0) * torch.erfinv(2.0 * u - 1.0)
    assert model.component_of_noise(eps).tolist() == [0, 0, 1, 1, 2, 2]
    eps[:, D] = 40.0  # Φ = 1 exactly: still the last component
    assert model.component_of_noise(eps).tolist() == [2] * len(u)


def test_push_forward_of_the_noise_is_the_mixture(vae: PointCloudVAE) -> None:
    model = LatentMixtureVAE(vae, components=2)
    set_two_components(model)
    n = 200_000
    eps = torch.randn(n, D + 1, generator=torch.Generator().manual_seed(0))
    c = model.component_of_noise(eps)
    z = model.latent_from_noise(eps).detach()
    w, mu, sd = model.weights.detach(), model.means.detach(), model.sigmas.detach()
    frac = torch.bincount(c, minlength=2).double() / n
    assert torch.allclose(frac, w.double(), atol=0.005)
    for k in range(2):
        torch.testing.assert_close(z[c == k].mean(0), mu[k], atol=0.003, rtol=0)
        torch.testing.assert_close(z[c == k].std(0), sd[k], atol=0.0, rtol=0.02)
    mean = (w[:, None] * mu).sum(0)
    var = (w[:, None] * (sd.square() + mu.square())).sum(0) - mean.square()
    torch.testing.assert_close(z.mean(0), mean, atol=0.003, rtol=0)
    torch.testing.assert_close(z.var(0), var, atol=0.0, rtol=0.02)
    # log_prob is the density of that mixture
    x = z[:500]
    torch.testing.assert_close(
        model.log_prob(LatentSamples(vae.decode(x), x)), model.distribution().log_prob(x)
    )
    torch.testing.assert_close(model.sample_from_noise(eps[:7]).z, z[:7])


def test_initialize_and_adam_recover_two_modes(vae: PointCloudVAE) -> None:
    z, first = two_mode_population(4000)
    model = LatentMixtureVAE(vae, components=2)
    model.initialize_from_(z)
    again = LatentMixtureVAE(vae, components=2).initialize_from_(z)  # deterministic
    for a, b in zip(model.tunable_parameters(), again.tunable_parameters(), strict=True):
        assert torch.equal(a, b)
    opt = torch.optim.Adam(model.tunable_parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(300):
        rows = torch.randint(len(z), (128,), generator=g)
        loss = -model.latent_log_prob(z[rows]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    order = model.means.detach()[:, 0].argsort(descending=True)  # the +0.6 mode first
    w = model.weights.detach()[order]
    true_w = torch.tensor([first.float().mean(), 1 - first.float().mean()])
    assert torch.allclose(w, true_w, rtol=0.1, atol=0)
    torch.testing.assert_close(
        model.means.detach()[order], torch.tensor([[0.6], [-0.4]]).expand(2, D), atol=0.02, rtol=0
    )
    torch.testing.assert_close(
        model.sigmas.detach()[order], torch.tensor([[0.05], [0.1]]).expand(2, D), atol=0, rtol=0.15
    )
    # the samples of the fitted model fall in the two modes, in the right proportions
    s = model.sample(4000, generator=torch.Generator().manual_seed(5)).z
    near_first = (s - 0.6).norm(dim=1) < 0.05 * 5
    near_second = (s + 0.4).norm(dim=1) < 0.1 * 5
    assert float((near_first | near_second).float().mean()) > 0.98
    assert abs(float(near_first.float().mean()) - 0.3) < 0.03


def test_without_initialization_the_components_never_separate(vae: PointCloudVAE) -> None:
    z, _ = two_mode_population(1000)
    model = LatentMixtureVAE(vae, components=3)
    opt = torch.optim.Adam(model.tunable_parameters(), lr=1e-2)
    for _ in range(50):
        loss = -model.latent_log_prob(z[:256]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    means = model.means.detach()
    assert torch.allclose(means, means[:1].expand_as(means))
    assert torch.allclose(model.weights.detach(), torch.full((3,), 1 / 3))


def test_initialization_with_repeated_and_few_points(vae: PointCloudVAE) -> None:
    distinct = torch.randn(3, D) * 0.3
    z = distinct[torch.tensor([0, 1, 2, 0, 0, 1, 2, 2, 2, 0])]  # an MCMC population repeats
    model = LatentMixtureVAE(vae, components=5).initialize_from_(LatentSamples(vae.decode(z), z))
    w = model.weights.detach()
    assert torch.isfinite(model.means).all() and torch.isfinite(model.logits).all()
    assert math.isclose(float(w.sum()), 1.0, rel_tol=1e-6)
    assert sorted(w.tolist(), reverse=True)[:3] == pytest.approx([0.4, 0.4, 0.2], abs=1e-4)
    assert float(model.sigmas.detach().min()) >= 0.05 * SIGMA_Z - 1e-7
    assert torch.isfinite(model.latent_log_prob(z)).all()
    one = LatentMixtureVAE(vae, components=4).initialize_from_(z[:1])
    assert torch.isfinite(one.latent_log_prob(z)).all()


def test_gradients_reach_all_three_parameters(vae: PointCloudVAE) -> None:
    model = LatentMixtureVAE(vae, components=3)
    with torch.no_grad():
        model.means.normal_(0, 0.3)
        model.log_sigmas.uniform_(-2.5, -1.0)
        model.logits.normal_()
    draw = model.sample(64)
    loss = -model.log_prob(draw).mean()
    loss.backward()
    for p in model.tunable_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0
    assert all(p.grad is None for p in model.vae.parameters())
    # σ is floored at min_sigma: no gradient pushes a component below it
    with torch.no_grad():
        model.log_sigmas.fill_(-30.0)
    assert float(model.sigmas.detach().min()) == pytest.approx(model.min_sigma)
    assert torch.isfinite(model.log_prob(draw)).all()


def test_raw_clouds_are_encoded_once(vae: PointCloudVAE) -> None:
    model = LatentMixtureVAE(vae, components=2)
    set_two_components(model)
    draw = model.sample(5)
    lp = model.log_prob(draw.points)
    mu_q = vae.encode(draw.points)[0]
    assert lp.shape == (5,) and lp.requires_grad and model.encoded_clouds == 5
    torch.testing.assert_close(lp, model.latent_log_prob(mu_q))
    model.encode(draw)
    model.encode(draw[torch.tensor([1, 2])])
    assert model.encoded_clouds == 10  # a draw's cache encodes each cloud once


def test_from_prior_shares_the_vae_and_reset(vae: PointCloudVAE) -> None:
    prior = LatentPriorVAE(vae)
    with torch.no_grad():
        prior.mu.fill_(0.1)
        prior.log_sigma.fill_(math.log(0.15))
    model = LatentMixtureVAE.from_prior(prior, components=4)
    assert model.vae is prior.vae and model.components == 4 and model.initial_sigma == SIGMA_Z
    z = torch.randn(20, D) * 0.3
    torch.testing.assert_close(
        model.latent_log_prob(z), prior.latent_log_prob(z), atol=1e-5, rtol=0
    )
    model.initialize_from_(z)
    model.reset()
    torch.testing.assert_close(
        model.latent_log_prob(z), LatentPriorVAE(vae).latent_log_prob(z), atol=1e-5, rtol=0
    )


def test_bad_arguments_name_the_argument(vae: PointCloudVAE) -> None:
    err = mace.InputError
    with pytest.raises(err, match="^vae: expected a PointCloudVAE"):
        LatentMixtureVAE("boxes")  # type: ignore[arg-type]
    for bad in (0, 2.5, True):
        with pytest.raises(err, match="^components: expected an integer ≥ 1"):
            LatentMixtureVAE(vae, components=bad)  # type: ignore[arg-type]
    with pytest.raises(err, match="^sigma: expected a finite number > 0"):
        LatentMixtureVAE(vae, sigma=-1.0)
    with pytest.raises(err, match="^min_sigma: expected a number < sigma"):
        LatentMixtureVAE(vae, min_sigma=1.0)
    with pytest.raises(err, match="^proxy: expected 'latent' .*no closed form.*got 'encoder'"):
        LatentMixtureVAE(vae, proxy="encoder")
    model = LatentMixtureVAE(vae, components=2)
    with pytest.raises(err, match="^proxy: expected one of 'latent', got 'other'"):
        model.proxy = "other"
    with pytest.raises(err, match="^prior: expected a LatentPriorVAE"):
        LatentMixtureVAE.from_prior(model)  # type: ignore[arg-type]
    with pytest.raises(err, match="^n: expected an integer ≥ 0"):
        model.sample(-1)
    with pytest.raises(err, match=rf"^eps: expected shape \(n, {D + 1}\).*got shape \(4, {D}\)"):
        model.sample_from_noise(torch.randn(4, D))
    with pytest.raises(err, match="^eps: expected a floating-point tensor"):
        model.sample_from_noise(torch.zeros(4, D + 1, dtype=torch.long))
    with pytest.raises(err, match="^eps: expected a tensor"):
        model.sample_from_noise([[0.0] * (D + 1)])  # type: ignore[arg-type]
    with pytest.raises(err, match=rf"^samples: expected LatentSamples or shape \(n, {D}\)"):
        model.initialize_from_(torch.randn(10, D + 2))
    with pytest.raises(err, match="^samples: expected at least one latent"):
        model.initialize_from_(torch.randn(0, D))
    with pytest.raises(err, match="^samples: expected finite latents"):
        model.initialize_from_(torch.full((4, D), math.nan))
    with pytest.raises(err, match="^iterations: expected an integer ≥ 0"):
        model.initialize_from_(torch.randn(10, D), iterations=-1)
    with pytest.raises(err, match="^sigma_floor: expected a finite number > 0"):
        model.initialize_from_(torch.randn(10, D), sigma_floor=0.0)
    with pytest.raises(err, match=rf"^z: expected a tensor of shape \(n, {D}\)"):
        model.latent_log_prob(torch.randn(3, D + 1))


def test_state_dict_round_trip_and_copy(vae: PointCloudVAE, tmp_path) -> None:
    model = LatentMixtureVAE(vae, components=3).initialize_from_(two_mode_population(300)[0])
    torch.save(model.state_dict(), tmp_path / "m.pt")
    fresh = LatentMixtureVAE(tiny_vae(seed=0), components=3)
    fresh.load_state_dict(torch.load(tmp_path / "m.pt", weights_only=True))
    eps = torch.randn(9, D + 1)
    torch.testing.assert_close(
        fresh.sample_from_noise(eps).points, model.sample_from_noise(eps).points
    )
    z = torch.randn(9, D) * 0.3
    torch.testing.assert_close(fresh.latent_log_prob(z), model.latent_log_prob(z))
    with pytest.raises(RuntimeError, match="size mismatch"):
        LatentMixtureVAE(tiny_vae(), components=4).load_state_dict(model.state_dict())
    twin = copy.deepcopy(model)
    with torch.no_grad():
        twin.means.add_(1.0)
    assert not torch.equal(twin.means, model.means)


class _MeanHeight:
    """Scores a cloud by the sigmoid of its mean height (a smooth task for a short tune)."""

    def score(self, x: LatentSamples) -> torch.Tensor:
        return torch.sigmoid(4.0 * x.points[..., 2].mean(dim=1))


def test_tune_and_tune_result_round_trip(vae: PointCloudVAE, tmp_path) -> None:
    model = LatentMixtureVAE(vae, components=2)
    result = mace.tune(
        model, _MeanHeight(), steps=6, samples=32, resample_every=2, batch=16, quantile=0.25,
        lr=1e-2, seed=0, progress=False,
    )  # fmt: skip
    tuned = result.model
    assert isinstance(tuned, LatentMixtureVAE) and not torch.equal(tuned.means, model.means)
    assert torch.equal(model.means, torch.zeros_like(model.means))  # the input is not modified
    result.save(tmp_path / "run")
    loaded = mace.TuneResult.load(tmp_path / "run", LatentMixtureVAE(tiny_vae(), components=2))
    for a, b in zip(loaded.model.tunable_parameters(), tuned.tunable_parameters(), strict=True):
        torch.testing.assert_close(a, b)


def test_subset_simulation_initializes_and_fits_the_mixture(vae: PointCloudVAE) -> None:
    task = _MeanHeight()
    model = LatentMixtureVAE(vae, components=4)
    with torch.no_grad():
        start = task.score(model.sample(2000, generator=torch.Generator().manual_seed(0)))
    level = float(start.quantile(0.98))
    result = mace.tune(
        model, task, method="subset", level=level, steps=100, samples=300, batch=64,
        resample_every=10, quantile=0.1, lr=1e-2, seed=0, progress=False,
    )  # fmt: skip
    tuned = result.model
    assert result.reached
    assert not torch.allclose(tuned.means[0], tuned.means[1])  # initialize_from_ ran
    with torch.no_grad():
        after = task.score(tuned.sample(2000, generator=torch.Generator().manual_seed(1)))
    # measured: 0.02 of the prior's samples above the level, 0.65 of the fitted mixture's
    # (0.56 of a LatentPriorVAE fitted the same way)
    assert float((after >= level).float().mean()) > 0.2


def test_the_subset_model_keeps_to_its_event(vae: PointCloudVAE, tmp_path) -> None:
    """The check after the fit: the fitted mixture spills out of the event; narrowed, ≥ 95%
    of a check draw and ≥ 90% of a fresh one score at or above the level."""
    task = _MeanHeight()
    model = LatentMixtureVAE(vae, components=4)
    with torch.no_grad():
        start = task.score(model.sample(2000, generator=torch.Generator().manual_seed(0)))
    level = float(start.quantile(0.98))
    kw = dict(level=level, steps=100, samples=300, batch=64, resample_every=10, quantile=0.1,
              lr=1e-2, seed=0, progress=False)  # fmt: skip
    result = mace.tune(model, task, method="subset", **kw)
    check = result.model_check
    assert check is not None and check["narrowed"] and check["level"] == result.levels[-1]
    assert check["fitted_acceptance"] < 0.95 <= check["acceptance"], check
    assert 0 < check["spread"] < 1 and check["simulations"] == 300 * len(check["rounds"])
    assert check["rounds"][0] == [1.0, check["fitted_acceptance"]]
    assert "samples at the level" in result.summary()
    with torch.no_grad():
        after = task.score(result.model.sample(2000, generator=torch.Generator().manual_seed(1)))
    assert float((after >= level).float().mean()) >= 0.9
    # acceptance=0: the check reports and narrows nothing, the model is the plain fit
    plain = mace.tune(model, task, method="subset", acceptance=0.0, **kw)
    assert plain.model_check["spread"] == 1.0 and len(plain.model_check["rounds"]) == 1
    wide = result.model.log_sigmas - math.log(check["spread"])
    torch.testing.assert_close(plain.model.log_sigmas, wide)
    assert mace.tune(model, task, method="subset", check_samples=0, **kw).model_check is None
    result.save(tmp_path / "run")
    loaded = mace.TuneResult.load(tmp_path / "run", LatentMixtureVAE(tiny_vae(), components=4))
    assert loaded.model_check == check
    torch.testing.assert_close(loaded.model.log_sigmas, result.model.log_sigmas)


@pytest.mark.parametrize(
    ("name", "value"), [("acceptance", 1.5), ("acceptance", float("nan")), ("check_samples", -1)]
)
def test_subset_check_arguments_are_checked(vae: PointCloudVAE, name: str, value: Any) -> None:
    with pytest.raises(mace.InputError, match=name):
        mace.tune(LatentMixtureVAE(vae, components=2), _MeanHeight(), method="subset",
                  level=0.5, progress=False, **{name: value})  # fmt: skip


def test_scale_spread_narrows_about_the_means(vae: PointCloudVAE) -> None:
    mix = LatentMixtureVAE(vae, components=2)
    before = mix.sigmas.clone()
    assert mix.scale_spread_(0.5) is mix
    torch.testing.assert_close(mix.sigmas, before * 0.5)
    prior = LatentPriorVAE(vae)
    prior.scale_spread_(0.25)
    torch.testing.assert_close(prior.sigma, torch.full((D,), 0.25 * prior.initial_sigma))
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(mace.InputError, match="factor"):
            mix.scale_spread_(bad)


# ------------------------------------------------------------------------------ the kernel


def test_kernel_puts_a_component_on_each_member(vae: PointCloudVAE) -> None:
    z, _ = two_mode_population(40)
    model = LatentKernelVAE(vae, components=40)
    assert model.initialize_from_(z) is model
    torch.testing.assert_close(model.means, z)
    torch.testing.assert_close(model.weights, torch.full((40,), 1 / 40))
    scott = 40 ** (-1 / (D + 4))
    torch.testing.assert_close(model.sigmas[0], scott * z.double().std(0, unbiased=False).float())
    assert torch.equal(model.sigmas[0], model.sigmas[-1])  # one bandwidth
    model.initialize_from_(z, bandwidth=0.1)
    torch.testing.assert_close(model.sigmas[3], 0.1 * z.double().std(0, unbiased=False).float())
    # a density: at a member it is the mean of the kernels there
    lp = model.latent_log_prob(z[:1])
    want = torch.distributions.Normal(model.means, model.sigmas).log_prob(z[:1]).sum(1)
    torch.testing.assert_close(lp, torch.logsumexp(want, 0, keepdim=True) - math.log(40))
    # more members than components: an evenly spaced K of them; fewer: the rest weigh ~0
    few = LatentKernelVAE(vae, components=8).initialize_from_(z)
    torch.testing.assert_close(few.means[0], z[0])
    torch.testing.assert_close(few.means[-1], z[-1])
    many = LatentKernelVAE(vae, components=64).initialize_from_(z)
    assert float(many.weights[40:].detach().sum()) < 1e-6 and torch.equal(many.means[:40], z)
    with pytest.raises(mace.InputError, match="bandwidth"):
        model.initialize_from_(z, bandwidth=0.0)
    with pytest.raises(mace.InputError, match="chain_moves"):
        LatentKernelVAE(vae, components=8, chain_moves=-1)
    assert LatentKernelVAE(vae, components=8, chain_moves=0).chain_moves == 0
    with pytest.raises(mace.InputError, match="samples"):
        model.initialize_from_(z[:0])


def test_kernel_starts_as_the_prior(vae: PointCloudVAE) -> None:
    prior = LatentPriorVAE(vae)
    model = LatentKernelVAE.from_prior(prior, components=16)
    assert isinstance(model, LatentKernelVAE) and model.components == 16
    a = prior.sample(50, generator=torch.Generator().manual_seed(3))
    b = model.sample(50, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(a.z, b.z)


def test_subset_fits_the_kernel_without_adam_steps(vae: PointCloudVAE, tmp_path) -> None:
    """Subset simulation's fit of a kernel density is its initialisation (no Adam steps) on
    every state of the final chains; the check narrows the bandwidth until ≥ 95% of a check
    draw is at the level, and the fresh draw of the saved model keeps to the event too."""
    task = _MeanHeight()
    kw = dict(steps=100, samples=300, batch=64, resample_every=10, quantile=0.1, lr=1e-2,
              seed=0, progress=False)  # fmt: skip
    # 300 chains x (the last 5 of the final level's moves + 8 moves past the population)
    model = LatentKernelVAE(vae, components=3900)
    with torch.no_grad():
        start = task.score(model.sample(2000, generator=torch.Generator().manual_seed(0)))
    level = float(start.quantile(0.98))
    kw.update(level=level, simulations=12_000)  # room for the final 10 moves and 8 more
    result = mace.tune(model, task, method="subset", **kw)
    mixture = mace.tune(LatentMixtureVAE(vae, components=4), task, method="subset", **kw)
    assert result.reached
    climb = len(mixture.history) - 100  # the mixture's history has its 100 Adam steps too
    assert len(result.history) == climb + 8  # the kernel's: the 8 moves past the population
    torch.testing.assert_close(result.population[1], mixture.population[1])  # one climb
    check = result.model_check
    assert check["narrowed"] and check["acceptance"] >= 0.95, check
    pop_z = result.population[0].z
    # a kernel on each state of the last 5 of the final level's 10 moves (the fifth: the
    # population) and of the 8 moves past it
    assert "reached after" in result.message, result.message
    assert result.simulations == mixture.simulations + 8 * 300
    m = int((result.model.weights.detach() > 1e-5).sum())
    assert m == 3900, m
    torch.testing.assert_close(result.model.means[1200:1500], pop_z)
    distinct = len(torch.unique(result.model.means[:m].detach(), dim=0))
    assert distinct > len(torch.unique(pop_z, dim=0)), distinct  # more members than the last
    with torch.no_grad():
        after = task.score(result.model.sample(2000, generator=torch.Generator().manual_seed(1)))
    assert float((after >= level).float().mean()) >= 0.9
    result.save(tmp_path / "run")
    loaded = mace.TuneResult.load(tmp_path / "run", LatentKernelVAE(tiny_vae(), components=3900))
    assert loaded.model_check == check
    torch.testing.assert_close(loaded.model.means, result.model.means)
    torch.testing.assert_close(loaded.model.log_sigmas, result.model.log_sigmas)


@pytest.mark.parametrize("name", ["completion", "grasp"])
def test_the_cloud_domains_fit_a_kernel_by_default(name: str) -> None:
    d = mace.domains.get(name)
    prior = LatentPriorVAE(tiny_vae())
    model = d.subset_model(prior)
    assert type(model) is LatentKernelVAE and model.components == 13 * d.schedule.samples
    assert model.chain_moves == 8
    assert model.vae is prior.vae
    mixture = d.configured(subset_fit="mixture", components=3).subset_model(prior)
    assert type(mixture) is LatentMixtureVAE and mixture.components == 3
    with pytest.raises(mace.InputError, match="subset_fit"):
        d.configured(subset_fit="kde")


# ------------------------------------------------------------------------------ the flow


def test_flow_without_zuko_says_how_to_install(vae: PointCloudVAE, monkeypatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "zuko", None)
    with pytest.raises(ImportError, match=r"zuko: pip install 'mace\[flow\]'"):
        LatentFlowVAE(vae)


def test_flow_starts_as_the_prior(vae: PointCloudVAE) -> None:
    pytest.importorskip("zuko")
    prior = LatentPriorVAE(vae)
    model = LatentFlowVAE(vae, transforms=2, hidden=(32, 32))
    assert model.noise_dim == D and model.latent_dim == D
    assert all(not p.requires_grad for p in model.vae.parameters())
    assert model.tunable_parameters() and all(p.requires_grad for p in model.tunable_parameters())
    model.train()
    assert not model.vae.training
    z = 0.5 * torch.randn(64, D)
    lp, ref = model.latent_log_prob(z), prior.latent_log_prob(z)
    torch.testing.assert_close(lp, ref, atol=1e-4, rtol=0)
    eps = torch.randn(16, D)
    torch.testing.assert_close(model.sample_from_noise(eps).z, SIGMA_Z * eps, atol=1e-6, rtol=0)
    ours = model.sample(12, generator=torch.Generator().manual_seed(3))
    theirs = prior.sample(12, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(ours.z, theirs.z, atol=1e-6, rtol=0)
    # the same seed builds the same flow; the caller's RNG is left alone
    state = torch.random.get_rng_state()
    twin = LatentFlowVAE(vae, transforms=2, hidden=(32, 32))
    assert torch.equal(torch.random.get_rng_state(), state)
    for a, b in zip(model.tunable_parameters(), twin.tunable_parameters(), strict=True):
        assert torch.equal(a, b)


def test_flow_fits_two_modes_with_an_exact_density(vae: PointCloudVAE) -> None:
    pytest.importorskip("zuko")
    z, first = two_mode_population(3000)
    model = LatentFlowVAE(vae, transforms=3, hidden=(32, 32))
    opt = torch.optim.Adam(model.tunable_parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(0)
    start = float(model.latent_log_prob(z[:1000]).detach().mean())
    for _ in range(150):
        rows = torch.randint(len(z), (128,), generator=g)
        loss = -model.latent_log_prob(z[rows]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    for p in model.tunable_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()
    diag = LatentPriorVAE(vae)
    with torch.no_grad():
        diag.mu.copy_(z.mean(0))
        diag.log_sigma.copy_(z.std(0).log())  # the best diagonal Gaussian
    fitted = float(model.latent_log_prob(z[:1000]).detach().mean())
    # measured: 7.95 nats (the true density: 8.1; the best diagonal Gaussian: -5.3)
    assert fitted > float(diag.latent_log_prob(z[:1000]).detach().mean()) + 10.0 and fitted > start
    s = model.sample(2000, generator=torch.Generator().manual_seed(1)).z
    near = ((s - 0.6).norm(dim=1) < 0.25) | ((s + 0.4).norm(dim=1) < 0.5)
    assert float(near.float().mean()) > 0.8
    # the density is the change of variables of the noise map
    eps = torch.randn(3, D, generator=torch.Generator().manual_seed(2))
    for e in eps:
        jac = torch.autograd.functional.jacobian(lambda v: model.latent_from_noise(v[None])[0], e)
        expect = torch.distributions.Normal(0.0, 1.0).log_prob(e).sum() - torch.logdet(jac).item()
        got = model.latent_log_prob(model.latent_from_noise(e[None]))
        torch.testing.assert_close(got.detach(), expect[None].detach(), atol=2e-3, rtol=0)
    model.reset()
    torch.testing.assert_close(model.sample_from_noise(eps).z, SIGMA_Z * eps, atol=1e-6, rtol=0)


def test_flow_from_prior_state_dict_and_bad_arguments(vae: PointCloudVAE, tmp_path) -> None:
    pytest.importorskip("zuko")
    prior = LatentPriorVAE(vae)
    with torch.no_grad():
        prior.mu.fill_(0.1)
        prior.log_sigma.fill_(math.log(0.15))
    model = LatentFlowVAE.from_prior(prior, transforms=2, hidden=(16,))
    assert model.vae is prior.vae
    z = torch.randn(20, D) * 0.3
    torch.testing.assert_close(
        model.latent_log_prob(z), prior.latent_log_prob(z), atol=1e-4, rtol=0
    )
    with torch.no_grad():
        for p in model.tunable_parameters():
            p.add_(0.05 * torch.randn_like(p))
    torch.save(model.state_dict(), tmp_path / "f.pt")
    fresh = LatentFlowVAE(tiny_vae(), transforms=2, hidden=(16,), seed=7)
    fresh.load_state_dict(torch.load(tmp_path / "f.pt", weights_only=True))
    torch.testing.assert_close(fresh.latent_log_prob(z), model.latent_log_prob(z))
    eps = torch.randn(5, D)
    torch.testing.assert_close(fresh.sample_from_noise(eps).z, model.sample_from_noise(eps).z)
    twin = copy.deepcopy(model)
    twin.reset()
    torch.testing.assert_close(twin.latent_log_prob(z), prior.latent_log_prob(z), atol=1e-4, rtol=0)
    assert not torch.allclose(model.latent_log_prob(z), twin.latent_log_prob(z))
    err = mace.InputError
    with pytest.raises(err, match="^transforms: expected an integer ≥ 1"):
        LatentFlowVAE(vae, transforms=0)
    with pytest.raises(err, match="^bins: expected an integer ≥ 2"):
        LatentFlowVAE(vae, bins=1)
    with pytest.raises(err, match="^passes: expected an integer ≥ 2"):
        LatentFlowVAE(vae, passes=1)
    with pytest.raises(err, match="^hidden: expected a non-empty sequence"):
        LatentFlowVAE(vae, hidden=())
    with pytest.raises(err, match="^proxy: expected 'latent'"):
        LatentFlowVAE(vae, proxy="encoder")
    with pytest.raises(err, match=rf"^eps: expected shape \(n, {D}\)"):
        model.sample_from_noise(torch.randn(2, D + 1))
    with pytest.raises(err, match="^prior: expected a LatentPriorVAE"):
        LatentFlowVAE.from_prior(model)  # type: ignore[arg-type]


def test_flow_tunes_and_saves(vae: PointCloudVAE, tmp_path) -> None:
    pytest.importorskip("zuko")
    model = LatentFlowVAE(vae, transforms=2, hidden=(16,))
    result = mace.tune(
        model, _MeanHeight(), steps=4, samples=32, resample_every=2, batch=16, quantile=0.25,
        lr=1e-2, seed=0, progress=False,
    )  # fmt: skip
    result.save(tmp_path / "run")
    loaded = mace.TuneResult.load(tmp_path / "run", LatentFlowVAE(tiny_vae(), 2, hidden=(16,)))
    for a, b in zip(
        loaded.model.tunable_parameters(), result.model.tunable_parameters(), strict=True
    ):
        torch.testing.assert_close(a, b)

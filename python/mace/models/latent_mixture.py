"""Richer tunable latent priors for the point-cloud VAE: a mixture of Gaussians, a flow.

:class:`LatentMixtureVAE` is :class:`~mace.models.LatentPriorVAE` with its one diagonal
Gaussian N(μ, diag σ²) replaced by a mixture of K of them,

    p(z) = Σ_k w_k N(z; μ_k, diag σ_k²),   w = softmax(logits),

so that a population concentrated on several separated regions of the latent space (or on a
curved one) can be fitted by its own log-likelihood. :class:`LatentFlowVAE` (needs the
optional ``zuko`` package: ``pip install 'mace[flow]'``) is the flow alternative: a few
neural-spline coupling layers over z that start as the identity.

Both keep what :class:`~mace.models.LatentPriorVAE` has: the frozen VAE, the samples
(:class:`~mace.models.LatentSamples`), the ``"latent"`` log-likelihood proxy (log p(z) at the
z of the draw; the ``"encoder"`` proxy is not available), and the :class:`mace.Model`
protocol. Both also follow the optional *noise* protocol: ``noise_dim`` and
``sample_from_noise(eps)``, a deterministic map whose push-forward of N(0, I) is the model's
distribution — for the mixture ``noise_dim`` = D + 1 (the first D coordinates are the
Gaussian noise of the component, the last one picks the component through the standard
normal CDF), for the flow ``noise_dim`` = D.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from mace import _validate
from mace.models.vae import (
    LatentPriorVAE,
    LatentSamples,
    PointCloudVAE,
    PosteriorCache,
)

_LOG_2PI = math.log(2.0 * math.pi)

__all__ = ["LatentFlowVAE", "LatentMixtureVAE"]


def _latents_of(name: str, samples: Any, dim: int) -> Tensor:
    """``samples`` (a :class:`LatentSamples` or a tensor of latents) as a (n, dim) tensor."""
    z = samples.z if isinstance(samples, LatentSamples) else samples
    if not isinstance(z, Tensor):
        raise _validate.fail(name, f"LatentSamples or a tensor of shape (n, {dim})", type(z))
    if z.ndim != 2 or z.shape[1] != dim:
        raise _validate.fail_shape(name, f"LatentSamples or shape (n, {dim})", z.shape)
    if z.shape[0] > 0 and not bool(torch.isfinite(z).all()):
        raise _validate.fail(name, "finite latents", "non-finite values")
    return z


def _sq_distances(z: Tensor, centers: Tensor) -> Tensor:
    """Squared Euclidean distances (n, K) (float64 expansion, clamped at 0)."""
    d = z.square().sum(1, keepdim=True) - 2.0 * z @ centers.T + centers.square().sum(1)
    return d.clamp_min_(0.0)


class _FrozenVAEPrior(nn.Module):
    """What the latent-prior models share: the frozen VAE, the ``"latent"`` proxy, decoding
    and encoding, and ``sample`` = ``sample_from_noise`` of fresh noise. Subclasses define
    ``noise_dim``, ``sample_noise``, ``latent_from_noise`` and ``latent_log_prob``."""

    def __init__(self, vae: PointCloudVAE, proxy: str, sigma: float | None) -> None:
        super().__init__()
        if not isinstance(vae, PointCloudVAE):
            raise _validate.fail("vae", "a PointCloudVAE", type(vae))
        self.initial_sigma = _validate.positive_real(
            "sigma", vae.sigma_z if sigma is None else sigma
        )
        self.vae = vae
        self.vae.requires_grad_(False)
        self.vae.eval()
        self.proxy = proxy
        #: clouds pushed through the encoder by :meth:`log_prob` (diagnostics)
        self.encoded_clouds = 0

    def _like(self) -> dict[str, Any]:
        p = next(self.vae.parameters())
        return {"device": p.device, "dtype": p.dtype}

    @property
    def proxy(self) -> str:
        return self._proxy

    @proxy.setter
    def proxy(self, value: str) -> None:
        if value == "encoder":
            raise _validate.fail(
                "proxy",
                f"'latent' (the 'encoder' proxy, -KL(q(z|x) || prior), has no closed form for "
                f"a {type(self).__name__} prior: use LatentPriorVAE for it)",
                value,
            )
        self._proxy = _validate.choice("proxy", value, ("latent",))

    @property
    def latent_dim(self) -> int:
        """D, the VAE's latent dimension."""
        return self.vae.latent_dim

    @property
    def noise_dim(self) -> int:
        raise NotImplementedError

    def train(self, mode: bool = True) -> _FrozenVAEPrior:
        """Switch mode; the frozen VAE always stays in eval mode."""
        super().train(mode)
        self.vae.eval()
        return self

    def _check_noise(self, eps: Any) -> Tensor:
        d = self.noise_dim
        if not isinstance(eps, Tensor):
            raise _validate.fail("eps", f"a tensor of shape (n, {d})", type(eps))
        if eps.ndim != 2 or eps.shape[1] != d:
            raise _validate.fail_shape("eps", f"shape (n, {d}) (noise_dim = {d})", eps.shape)
        if not eps.is_floating_point():
            raise _validate.fail_dtype("eps", "a floating-point tensor", eps.dtype)
        return eps.to(**self._like())

    def sample_noise(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """n standard-normal noise rows (n, noise_dim), as :meth:`sample` draws them."""
        n = _validate.nonneg_int("n", n)
        return torch.randn(n, self.noise_dim, generator=generator, **self._like())

    def latent_from_noise(self, eps: Tensor) -> Tensor:
        raise NotImplementedError

    def latent_log_prob(self, z: Tensor) -> Tensor:
        raise NotImplementedError

    @torch.no_grad()
    def sample_from_noise(self, eps: Tensor) -> LatentSamples:
        """The draw that standard-normal noise ``eps`` (n, noise_dim) maps to: z =
        :meth:`latent_from_noise`, x = decoder(z). Deterministic; its push-forward of
        N(0, I) is the model's distribution (no gradient)."""
        z = self.latent_from_noise(eps)
        points = self.decode(z)
        return LatentSamples(points, z, PosteriorCache(points, self.latent_dim))

    @torch.no_grad()
    def sample_latent(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """n latents of the model, (n, D)."""
        return self.latent_from_noise(self.sample_noise(n, generator))

    @torch.no_grad()
    def sample(self, n: int, generator: torch.Generator | None = None) -> LatentSamples:
        """Draw n clouds: ``sample_from_noise(sample_noise(n, generator))``."""
        return self.sample_from_noise(self.sample_noise(n, generator))

    # the frozen VAE's decoding and (cached) encoding, exactly as LatentPriorVAE does them
    decode = LatentPriorVAE.decode
    encode = LatentPriorVAE._posterior

    def log_prob(self, x: Tensor | LatentSamples) -> Tensor:
        """log p(z) of each sample's latent, (n,), differentiable in the tunable parameters.

        A :class:`LatentSamples` draw uses its ``z``; a raw tensor of clouds (B, N, 3) is
        encoded once and its posterior mean stands in for z (as in :class:`LatentPriorVAE`).
        """
        z = x.z if isinstance(x, LatentSamples) else self.encode(x)[0]
        return self.latent_log_prob(z)

    def _check_z(self, z: Any) -> Tensor:
        if not isinstance(z, Tensor) or z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise _validate.fail(
                "z", f"a tensor of shape (n, {self.latent_dim})", getattr(z, "shape", type(z))
            )
        return z


class LatentMixtureVAE(_FrozenVAEPrior):
    """A frozen :class:`PointCloudVAE` with a tunable latent prior that is a mixture of K
    diagonal Gaussians.

    Tunable parameters (:meth:`tunable_parameters`): ``means`` (K, D), ``log_sigmas`` (K, D)
    and ``logits`` (K,) (mixture weights w = softmax(logits)). They start as exactly the
    VAE's prior N(0, σ_z² I): every component at mean 0 with σ = σ_z and equal logits — the
    same distribution :class:`LatentPriorVAE` starts from (with the same generator,
    :meth:`sample` even draws the same latents). Identical components get identical
    gradients, so gradient steps alone never separate them: call :meth:`initialize_from_`
    with a population first (the fit step of subset simulation does when the model has it).

    The encoder and decoder are frozen (``requires_grad=False``) and kept in eval mode, as
    in :class:`LatentPriorVAE`.

    Log-likelihood proxy: ``"latent"`` only — log p(x) ≈ log p(z) (the mixture density, a
    logsumexp over the components) at the z that produced the sample. A raw tensor of clouds
    (no z) is encoded once and its posterior mean stands in for z. The ``"encoder"`` proxy of
    :class:`LatentPriorVAE` (−KL(q(z|x) ‖ prior)) has no closed form for a mixture and is
    not provided.

    Noise protocol: ``noise_dim`` = D + 1; ``sample_from_noise(eps)`` takes the component c =
    the first with Φ(eps[:, D]) < cumsum(weights)[c] (Φ = ``torch.special.ndtr``) and z =
    means[c] + σ[c] · eps[:, :D].

    Effective standard deviations are floored at ``min_sigma`` (σ = max(exp(log_sigmas),
    min_sigma), also in sampling): a component sitting on repeated points (an MCMC
    population holds many) would otherwise shrink to σ → 0 and an infinite likelihood.

    Args:
        vae: the trained VAE (frozen in place).
        components: K, the number of mixture components (≥ 1; K = 1 is
            :class:`LatentPriorVAE`'s family).
        proxy: ``"latent"`` (the only one).
        sigma: initial σ of every component (default ``vae.sigma_z``).
        min_sigma: floor of the standard deviations (default 0.01 · the initial σ).
    """

    def __init__(
        self,
        vae: PointCloudVAE,
        components: int = 8,
        proxy: str = "latent",
        sigma: float | None = None,
        *,
        min_sigma: float | None = None,
    ) -> None:
        super().__init__(vae, proxy, sigma)
        k = _validate.positive_int("components", components)
        sigma0 = self.initial_sigma
        floor = _validate.positive_real(
            "min_sigma", 0.01 * sigma0 if min_sigma is None else min_sigma
        )
        if floor >= sigma0:
            raise _validate.fail("min_sigma", f"a number < sigma ({sigma0:g})", min_sigma)
        self.min_sigma = floor
        like, dim = self._like(), vae.latent_dim
        self.means = nn.Parameter(torch.zeros(k, dim, **like))
        self.log_sigmas = nn.Parameter(torch.full((k, dim), math.log(sigma0), **like))
        self.logits = nn.Parameter(torch.zeros(k, **like))

    @classmethod
    def from_prior(cls, prior: LatentPriorVAE, components: int = 8) -> LatentMixtureVAE:
        """A mixture over the same frozen VAE as ``prior`` (the module is shared, not copied).

        Every component starts at the prior's current (μ, σ) — for a fresh prior that is
        N(0, σ_z² I) — and :meth:`reset` returns to N(0, σ0²) with the prior's initial σ0.
        """
        if not isinstance(prior, LatentPriorVAE):
            raise _validate.fail("prior", "a LatentPriorVAE", type(prior))
        model = cls(prior.vae, components, sigma=prior.initial_sigma)
        with torch.no_grad():
            model.means.copy_(prior.mu.detach().expand_as(model.means))
            model.log_sigmas.copy_(prior.log_sigma.detach().expand_as(model.log_sigmas))
        return model

    # -- parameters -----------------------------------------------------------------------
    @property
    def components(self) -> int:
        """K, the number of mixture components."""
        return int(self.logits.shape[0])

    @property
    def noise_dim(self) -> int:
        """D + 1: D Gaussian coordinates plus one that picks the component."""
        return self.latent_dim + 1

    @property
    def weights(self) -> Tensor:
        """Mixture weights softmax(logits), (K,)."""
        return torch.softmax(self.logits, dim=0)

    def _log_sigmas(self) -> Tensor:
        return self.log_sigmas.clamp_min(math.log(self.min_sigma))

    @property
    def sigmas(self) -> Tensor:
        """Effective standard deviations max(exp(log_sigmas), min_sigma), (K, D)."""
        return self._log_sigmas().exp()

    def tunable_parameters(self) -> list[nn.Parameter]:
        """[means, log_sigmas, logits]."""
        return [self.means, self.log_sigmas, self.logits]

    def distribution(self) -> torch.distributions.Distribution:
        """The current latent prior as a torch distribution (event shape (D,))."""
        return torch.distributions.MixtureSameFamily(
            torch.distributions.Categorical(logits=self.logits),
            torch.distributions.Independent(torch.distributions.Normal(self.means, self.sigmas), 1),
        )

    def extra_repr(self) -> str:
        return f"components={self.components}, latent_dim={self.latent_dim}"

    # -- the noise map --------------------------------------------------------------------
    def sample_noise(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """n standard-normal noise rows (n, D + 1) as :meth:`sample` draws them: the D
        Gaussian coordinates first (the same numbers as :class:`LatentPriorVAE` draws from the
        same generator), then the component coordinate."""
        n = _validate.nonneg_int("n", n)
        like = self._like()
        eps = torch.randn(n, self.latent_dim, generator=generator, **like)
        pick = torch.randn(n, 1, generator=generator, **like)
        return torch.cat([eps, pick], dim=1)

    def component_of_noise(self, eps: Tensor) -> Tensor:
        """The component each noise row picks, (n,) long: the first c with
        Φ(eps[:, D]) < cumsum(weights)[c] (Φ the standard normal CDF)."""
        eps = self._check_noise(eps)
        with torch.no_grad():
            u = torch.special.ndtr(eps[:, -1]).contiguous()
            cdf = torch.cumsum(self.weights.detach(), dim=0)
            c = torch.searchsorted(cdf, u, right=True)
        return c.clamp_max_(self.components - 1)

    def latent_from_noise(self, eps: Tensor) -> Tensor:
        """The noise map z = μ_c + σ_c · eps[:, :D], c = :meth:`component_of_noise`, (n, D).

        Differentiable in ``means`` and ``log_sigmas`` (not in the discrete choice)."""
        eps = self._check_noise(eps)
        c = self.component_of_noise(eps)
        return self.means[c] + self.sigmas[c] * eps[:, :-1]

    # -- log-likelihood -------------------------------------------------------------------
    def component_log_probs(self, z: Tensor) -> Tensor:
        """log w_k + log N(z; μ_k, diag σ_k²) for every component, (n, K)."""
        z = self._check_z(z)
        log_s = self._log_sigmas()
        r = (z.unsqueeze(1) - self.means) * torch.exp(-log_s)  # (n, K, D)
        log_n = (-0.5 * r.square() - log_s - 0.5 * _LOG_2PI).sum(dim=-1)
        return torch.log_softmax(self.logits, dim=0) + log_n

    def latent_log_prob(self, z: Tensor) -> Tensor:
        """log Σ_k w_k N(z; μ_k, diag σ_k²), (n,)."""
        return torch.logsumexp(self.component_log_probs(z), dim=1)

    # -- initialisation -------------------------------------------------------------------
    @torch.no_grad()
    def initialize_from_(
        self,
        samples: LatentSamples | Tensor,
        *,
        iterations: int = 20,
        seed: int = 0,
        sigma_floor: float | None = None,
    ) -> LatentMixtureVAE:
        """Set the components from a population by k-means on its latents (in place).

        k-means++ seeding (the first center uniformly, each next one with probability ∝ the
        squared distance to the nearest chosen one) followed by at most ``iterations`` Lloyd
        iterations (stopping early when no assignment changes), on the CPU in float64 with a
        generator seeded by ``seed``: the same population and seed always give the same
        components. Then, per component, the mean and per-dimension standard deviation of its
        members (σ floored at ``sigma_floor``) and a logit log(count / n).

        A component left without members (fewer distinct latents than components) takes the
        population's mean and standard deviation and a weight of 1e-6 / K.

        Needed because the start (K identical components) is a symmetric point that gradient
        steps on the log-likelihood can never leave: identical components get identical
        gradients. The fit step of subset simulation calls it before its Adam steps.

        Args:
            samples: a :class:`LatentSamples` draw (its ``z`` is used) or latents (n, D),
                n ≥ 1.
            iterations: maximum number of Lloyd iterations (≥ 0).
            seed: seed of the k-means++ draws.
            sigma_floor: smallest σ given to a component (default 0.05 · the initial σ,
                never below ``min_sigma``).

        Returns:
            self.
        """
        z = _latents_of("samples", samples, self.latent_dim)
        iterations = _validate.nonneg_int("iterations", iterations)
        seed = _validate.seed("seed", seed)
        floor = _validate.positive_real(
            "sigma_floor", 0.05 * self.initial_sigma if sigma_floor is None else sigma_floor
        )
        floor = max(floor, self.min_sigma)
        n, k = z.shape[0], self.components
        if n == 0:
            raise _validate.fail("samples", "at least one latent", "0 rows")
        x = z.detach().to("cpu", torch.float64)
        gen = torch.Generator().manual_seed(seed)

        # k-means++ seeding
        centers = torch.empty(k, x.shape[1], dtype=torch.float64)
        centers[0] = x[int(torch.randint(n, (1,), generator=gen))]
        nearest = _sq_distances(x, centers[:1]).squeeze(1)
        for j in range(1, k):
            total = float(nearest.sum())
            if total > 0.0:
                pick = int(torch.multinomial(nearest / total, 1, generator=gen))
            else:  # every point already is a center
                pick = int(torch.randint(n, (1,), generator=gen))
            centers[j] = x[pick]
            nearest = torch.minimum(nearest, _sq_distances(x, centers[j : j + 1]).squeeze(1))

        # Lloyd iterations
        assign = _sq_distances(x, centers).argmin(dim=1)
        for _ in range(iterations):
            counts = torch.bincount(assign, minlength=k)
            sums = torch.zeros_like(centers).index_add_(0, assign, x)
            filled = counts > 0
            centers[filled] = sums[filled] / counts[filled].unsqueeze(1).to(x.dtype)
            new = _sq_distances(x, centers).argmin(dim=1)
            if torch.equal(new, assign):
                break
            assign = new

        # the components from their members
        counts = torch.bincount(assign, minlength=k).to(x.dtype)
        filled = counts > 0
        c = counts.clamp_min(1.0).unsqueeze(1)
        means = torch.zeros_like(centers).index_add_(0, assign, x) / c
        var = torch.zeros_like(centers).index_add_(0, assign, (x - means[assign]).square()) / c
        means[~filled] = x.mean(0)
        var[~filled] = x.var(0, unbiased=False)
        sigmas = var.sqrt().clamp_min(floor)
        weights = torch.where(filled, counts / n, torch.full_like(counts, 1e-6 / k))
        self.means.copy_(means)
        self.log_sigmas.copy_(sigmas.log())
        self.logits.copy_(weights.log() - weights.log().mean())
        return self

    @torch.no_grad()
    def scale_spread_(self, factor: float) -> LatentMixtureVAE:
        """Every component's standard deviations times ``factor`` > 0, in place (the means
        and weights kept; σ stays floored at ``min_sigma``). Subset simulation narrows its
        fit with it until enough of its samples keep to the event (:mod:`mace.inference.subset`).

        Returns:
            self.
        """
        factor = _validate.positive_real("factor", factor)
        self.log_sigmas.add_(math.log(factor))
        return self

    @torch.no_grad()
    def reset(self) -> None:
        """Back to the untuned prior: every component at mean 0, σ = the initial σ (σ_z by
        default), equal logits."""
        self.means.zero_()
        self.log_sigmas.fill_(math.log(self.initial_sigma))
        self.logits.zero_()


def _import_zuko() -> Any:
    try:
        import zuko
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "LatentFlowVAE needs the optional package zuko: pip install 'mace[flow]' "
            "(or pip install zuko)"
        ) from e
    return zuko


class LatentFlowVAE(_FrozenVAEPrior):
    """A frozen :class:`PointCloudVAE` with a tunable latent prior that is a normalizing flow
    (needs the optional package ``zuko``: ``pip install 'mace[flow]'``).

    z = loc + scale ⊙ f(ε), ε ~ N(0, I_D), with f a zuko neural spline flow
    (:class:`zuko.flows.NSF`): ``transforms`` monotonic rational-quadratic spline layers on
    [-5, 5] (identity outside), each a coupling (``passes=2``: half of the coordinates,
    chosen by a permutation seeded with ``seed``, conditions the other half) so that both the
    density and the sampling take 2 network passes per layer. ``loc`` and ``scale`` are
    fixed buffers: the starting Gaussian (0 and σ_z, or a :class:`LatentPriorVAE`'s current
    μ, σ with :meth:`from_prior`). The last layer of every hyper-network starts at zero, so
    f starts as exactly the identity: the model starts as N(loc, diag scale²) — for the
    default, the VAE's prior N(0, σ_z² I), as :class:`LatentPriorVAE` (with the same
    generator, :meth:`sample` draws the same latents).

    The log-density is exact: log p(z) = log N(f⁻¹(y); 0, I) + log |det ∂f⁻¹/∂y| −
    Σ log scale, y = (z − loc) / scale. Noise protocol: ``noise_dim`` = D and
    ``sample_from_noise(eps)`` decodes z = loc + scale ⊙ f(eps).

    Tunable parameters: all the flow's parameters (:meth:`tunable_parameters`). Proxy:
    ``"latent"`` only, as for :class:`LatentMixtureVAE`.

    Caution: fitted for 2000 Adam steps to a *fixed* population of 5000 latents in D = 128
    (two separated modes and a banana), it overfits — train log-likelihood above the true
    density's, held-out far below that of the start — where :class:`LatentMixtureVAE` does
    not. Prefer the mixture for fitting a subset-simulation population; the flow suits
    fresh draws (the MACE loop) or small D.

    Args:
        vae: the trained VAE (frozen in place).
        transforms: number of spline coupling layers.
        hidden: hidden widths of each layer's hyper-network.
        bins: spline bins per coordinate.
        passes: passes of each autoregressive layer (2: coupling; D: fully autoregressive,
            then sampling takes D sequential passes per layer).
        proxy: ``"latent"`` (the only one).
        sigma: the starting σ (``scale``), default ``vae.sigma_z``.
        seed: seeds the coordinate permutations and the hyper-networks' initial weights
            (the caller's global RNG is left as it was).
    """

    def __init__(
        self,
        vae: PointCloudVAE,
        transforms: int = 3,
        hidden: Sequence[int] = (128, 128),
        bins: int = 8,
        passes: int = 2,
        proxy: str = "latent",
        sigma: float | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(vae, proxy, sigma)
        zuko = _import_zuko()
        transforms = _validate.positive_int("transforms", transforms)
        bins = _validate.int_at_least("bins", bins, 2)
        passes = _validate.int_at_least("passes", passes, 2)
        seed = _validate.seed("seed", seed)
        if isinstance(hidden, (str, bytes)) or not isinstance(hidden, Sequence) or not hidden:
            raise _validate.fail("hidden", "a non-empty sequence of integers ≥ 1", hidden)
        widths = tuple(_validate.positive_int("hidden", h) for h in hidden)
        dim = vae.latent_dim
        if dim < 2:
            raise _validate.fail("vae", "a latent dimension ≥ 2 for a flow", dim)
        like = self._like()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.flow = zuko.flows.NSF(
                features=dim,
                transforms=transforms,
                bins=bins,
                passes=min(passes, dim),
                randperm=True,
                hidden_features=widths,
            )
        for layer in self.flow.transform.transforms:
            last = [m for m in layer.modules() if isinstance(m, nn.Linear)][-1]
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
        self.flow.to(**like)
        self.register_buffer("loc", torch.zeros(dim, **like))
        self.register_buffer("scale", torch.full((dim,), self.initial_sigma, **like))
        self.config = {
            "transforms": transforms,
            "hidden": list(widths),
            "bins": bins,
            "passes": passes,
            "seed": seed,
        }
        #: the flow's starting state (without the frozen VAE), for :meth:`reset`
        self._initial_state = {
            k: v.detach().clone() for k, v in self.state_dict().items() if not k.startswith("vae.")
        }

    @classmethod
    def from_prior(cls, prior: LatentPriorVAE, **kwargs: Any) -> LatentFlowVAE:
        """A flow over the same frozen VAE as ``prior`` (shared, not copied), starting as the
        prior's current N(μ, diag σ²): ``loc`` = μ, ``scale`` = σ (keyword arguments go to
        the constructor). :meth:`reset` returns to that start."""
        if not isinstance(prior, LatentPriorVAE):
            raise _validate.fail("prior", "a LatentPriorVAE", type(prior))
        model = cls(prior.vae, sigma=prior.initial_sigma, **kwargs)
        with torch.no_grad():
            model.loc.copy_(prior.mu.detach())
            model.scale.copy_(prior.sigma.detach())
        model._initial_state["loc"] = model.loc.detach().clone()
        model._initial_state["scale"] = model.scale.detach().clone()
        return model

    @property
    def noise_dim(self) -> int:
        """D: the flow maps D standard-normal coordinates to z."""
        return self.latent_dim

    def tunable_parameters(self) -> list[nn.Parameter]:
        """Every parameter of the flow."""
        return list(self.flow.parameters())

    def extra_repr(self) -> str:
        c = self.config
        return (
            f"latent_dim={self.latent_dim}, transforms={c['transforms']}, "
            f"hidden={tuple(c['hidden'])}, bins={c['bins']}, passes={c['passes']}"
        )

    def latent_from_noise(self, eps: Tensor) -> Tensor:
        """z = loc + scale ⊙ f(eps), (n, D) (differentiable in the flow's parameters)."""
        eps = self._check_noise(eps)
        return self.loc + self.scale * self.flow().transform.inv(eps)

    def latent_log_prob(self, z: Tensor) -> Tensor:
        """The exact log-density of the latents z (n, D), (n,)."""
        z = self._check_z(z)
        y = (z - self.loc) / self.scale
        return self.flow().log_prob(y) - self.scale.log().sum()

    @torch.no_grad()
    def reset(self) -> None:
        """Back to the start (f = the identity, the initial weights)."""
        self.load_state_dict(self._initial_state, strict=False)

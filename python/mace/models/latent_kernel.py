"""A kernel density over a population's latents as a tunable latent prior:
:class:`LatentKernelVAE`, the model subset simulation fits for the point-cloud domains
(:mod:`mace.inference.subset`)."""

from __future__ import annotations

import torch
from torch import Tensor

from mace import _validate
from mace.models.latent_mixture import LatentMixtureVAE, _latents_of
from mace.models.vae import LatentPriorVAE, LatentSamples, PointCloudVAE

__all__ = ["CHAIN_MOVES", "LatentKernelVAE"]

#: The default moves of subset simulation's final chains past the population
#: (:attr:`LatentKernelVAE.chain_moves`).
CHAIN_MOVES = 8


class LatentKernelVAE(LatentMixtureVAE):
    """A :class:`LatentMixtureVAE` that is a kernel density estimate over a population's
    latents: one component per member, all with one bandwidth. Subset simulation gives it
    the states its chains passed through in the second half of the final level, not only
    the last ones (:mod:`mace.inference.subset`).

    p(z) = (1/n) Σ_i N(z; z_i, diag (h · s)²), where z_1..z_n are the population's latents,
    s their per-dimension standard deviation and h the bandwidth factor (default Scott's
    rule, n^(-1/(D+4))). It is what subset simulation fits when its population fills a thin
    or curved event that a few Gaussians spill out of: every component sits on a member,
    which is inside the event, so narrowing the bandwidth (:meth:`scale_spread_`, which
    subset simulation's check does until enough of a fresh draw keeps to the event) moves the
    model towards the population itself rather than towards a few component means, which
    need not be in the event at all.

    :meth:`initialize_from_` *is* the fit: a kernel density has no likelihood to climb (its
    own members' likelihood grows without bound as h → 0), so subset simulation makes no
    Adam steps for it (:attr:`fitted_by_initialization`). Before it, the model is exactly
    the prior, as :class:`LatentMixtureVAE` is (``from_prior``). A population larger than
    ``components`` keeps an evenly spaced ``components`` of its members; a smaller one leaves
    the rest of the components at the population's mean and spread with a weight of
    1e-6 / K.

    Args:
        vae: the trained VAE (frozen in place).
        components: K, the most members the estimate holds (the states of the subset
            simulation that fits it: (moves + chain_moves)·samples; the domains use 13 ×
            their schedule's ``samples``).
        proxy, sigma, min_sigma: as :class:`LatentMixtureVAE`.
        chain_moves: the moves subset simulation's final chains make past the population
            to give the estimate more distinct members (a pCN chain stays put on about 70%
            of its moves, so the states of the final level alone repeat many members; a
            kernel density on them has an energy distance to the conditional like the
            population resampled with replacement). Each costs ``samples`` simulations.
    """

    #: Subset simulation skips its Adam steps for this model: initialising it is its fit.
    fitted_by_initialization = True
    chain_moves: int

    def __init__(
        self,
        vae: PointCloudVAE,
        components: int = 256,
        proxy: str = "latent",
        sigma: float | None = None,
        *,
        min_sigma: float | None = None,
        chain_moves: int = CHAIN_MOVES,
    ) -> None:
        super().__init__(vae, components, proxy, sigma, min_sigma=min_sigma)
        #: the moves subset simulation's final chains make past the population for more
        #: members (each one batch of ``samples`` simulations)
        self.chain_moves = _validate.nonneg_int("chain_moves", chain_moves)

    @classmethod
    def from_prior(
        cls, prior: LatentPriorVAE, components: int = 256, chain_moves: int = CHAIN_MOVES
    ) -> LatentKernelVAE:
        """A kernel density over the same frozen VAE as ``prior``, starting as the prior
        (see :meth:`LatentMixtureVAE.from_prior`)."""
        model = super().from_prior(prior, components)
        assert isinstance(model, LatentKernelVAE)  # cls(...) in the parent's from_prior
        model.chain_moves = _validate.nonneg_int("chain_moves", chain_moves)
        return model

    @torch.no_grad()
    def initialize_from_(
        self,
        samples: LatentSamples | Tensor,
        *,
        bandwidth: float | None = None,
        sigma_floor: float | None = None,
        iterations: int = 0,
        seed: int = 0,
    ) -> LatentKernelVAE:
        """Put one component on each member of a population (in place).

        Args:
            samples: a :class:`LatentSamples` draw (its ``z`` is used) or latents (n, D),
                n ≥ 1.
            bandwidth: h, the kernel's standard deviation as a fraction of the population's
                per-dimension standard deviation (default Scott's rule n^(-1/(D+4))).
            sigma_floor: smallest kernel σ (default 0.05 · the initial σ, never below
                ``min_sigma``), for dimensions along which the population does not vary.
            iterations, seed: the mixture's k-means settings, unused here (a kernel density
                has no clustering to run); accepted so that either model takes the same
                call.

        Returns:
            self.
        """
        z = _latents_of("samples", samples, self.latent_dim)
        floor = _validate.positive_real(
            "sigma_floor", 0.05 * self.initial_sigma if sigma_floor is None else sigma_floor
        )
        floor = max(floor, self.min_sigma)
        n, k, dim = z.shape[0], self.components, self.latent_dim
        if n == 0:
            raise _validate.fail("samples", "at least one latent", "0 rows")
        x = z.detach().to("cpu", torch.float64)
        h = (
            n ** (-1.0 / (dim + 4))
            if bandwidth is None
            else _validate.positive_real("bandwidth", bandwidth)
        )
        spread = x.std(0, unbiased=False) if n > 1 else torch.zeros(dim, dtype=x.dtype)
        if n > k:  # an evenly spaced k of the members
            x = x[torch.linspace(0, n - 1, k, dtype=torch.float64).round().long()]
        m = x.shape[0]
        sig = (h * spread).clamp_min(floor)
        means = x.mean(0, keepdim=True).expand(k, dim).clone()
        means[:m] = x
        sigmas = spread.clamp_min(floor).unsqueeze(0).expand(k, dim).clone()
        sigmas[:m] = sig
        weights = torch.full((k,), 1e-6 / k, dtype=x.dtype)
        weights[:m] = 1.0 / m
        self.means.copy_(means)
        self.log_sigmas.copy_(sigmas.log())
        self.logits.copy_(weights.log() - weights.log().mean())
        return self

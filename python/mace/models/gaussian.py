"""A diagonal Gaussian: the simplest model :func:`mace.tune` can fine-tune.

It is the reference model of the tests and the tutorial: its log-likelihood is exact, so
the importance-sampling baseline (``method="is"``) recovers a Gaussian posterior exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from mace import _validate

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _as_vector(name: str, value: float | Sequence[float] | Tensor, dim: int) -> Tensor:
    """``value`` (a number, a sequence or a tensor) as a float tensor of shape ``(dim,)``."""
    try:
        t = torch.as_tensor(value, dtype=torch.get_default_dtype()).detach().clone()
    except (TypeError, ValueError, RuntimeError) as e:
        raise _validate.fail(name, f"a number or {dim} numbers", value) from e
    if t.dim() == 0:
        t = t.expand(dim).clone()
    if t.shape != (dim,):
        raise _validate.fail_shape(name, f"a number or shape ({dim},)", t.shape)
    if not bool(torch.isfinite(t).all()):
        raise _validate.fail(name, "finite numbers", value)
    return t


class Gaussian(nn.Module):
    """Diagonal Gaussian N(mean, diag(std²)) with a learnable mean and log-standard-deviation.

    Args:
        dim: dimension of a sample (``sample(n)`` returns an ``(n, dim)`` tensor).
        mean: initial mean, a number (broadcast) or ``dim`` numbers.
        std: initial standard deviation, a positive number or ``dim`` positive numbers.

    The tunable parameters are ``mean`` and ``log_std`` (the log parametrisation keeps the
    standard deviation positive under any gradient step). The module moves with ``.to()``
    like any ``nn.Module``; samples are drawn on the parameters' device with torch's global
    generator, so :func:`mace.tune`'s ``seed`` controls them.
    """

    dim: int
    mean: nn.Parameter
    log_std: nn.Parameter

    def __init__(
        self,
        dim: int,
        mean: float | Sequence[float] | Tensor = 0.0,
        std: float | Sequence[float] | Tensor = 1.0,
    ) -> None:
        super().__init__()
        self.dim = _validate.positive_int("dim", dim)
        mean_t = _as_vector("mean", mean, self.dim)
        std_t = _as_vector("std", std, self.dim)
        if not bool((std_t > 0).all()):
            raise _validate.fail("std", "numbers > 0", std)
        self.mean = nn.Parameter(mean_t)
        self.log_std = nn.Parameter(std_t.log())

    @property
    def std(self) -> Tensor:
        """The standard deviations, ``exp(log_std)``, shape ``(dim,)``."""
        return self.log_std.exp()

    def sample(self, n: int) -> Tensor:
        """``n`` samples, shape ``(n, dim)`` (reparametrised: differentiable outside no_grad)."""
        n = _validate.nonneg_int("n", n)
        eps = torch.randn(n, self.dim, device=self.mean.device, dtype=self.mean.dtype)
        return self.mean + self.std * eps

    def log_prob(self, x: Tensor) -> Tensor:
        """Exact log-density of ``x`` of shape ``(..., dim)``; returns shape ``(...)``."""
        if not isinstance(x, Tensor):
            raise _validate.fail("x", f"a tensor of shape (..., {self.dim})", type(x))
        if x.dim() < 1 or x.shape[-1] != self.dim:
            raise _validate.fail_shape("x", f"shape (..., {self.dim})", x.shape)
        z = (x - self.mean) / self.std
        return (-0.5 * z.square() - self.log_std - _HALF_LOG_2PI).sum(dim=-1)

    def forward(self, x: Tensor) -> Tensor:
        """Same as :meth:`log_prob`."""
        return self.log_prob(x)

    def tunable_parameters(self) -> list[nn.Parameter]:
        """``[mean, log_std]``: everything :func:`mace.tune` updates."""
        return [self.mean, self.log_std]

    @property
    def noise_dim(self) -> int:
        """Standard-normal coordinates per sample (the optional noise protocol): ``dim``."""
        return self.dim

    def sample_from_noise(self, eps: Tensor) -> Tensor:
        """``mean + std · eps`` for standard-normal noise ``eps`` ``(n, dim)``."""
        eps = _check_noise(eps, self.dim)
        with torch.no_grad():
            return self.mean + self.std * eps.to(self.mean.device, self.mean.dtype)

    @torch.no_grad()
    def initialize_from_(self, samples: Tensor) -> Gaussian:
        """Set the mean and standard deviation to those of ``samples`` ``(n, dim)`` — the
        maximum-likelihood fit — before ``method="subset"``'s Adam steps (optional protocol
        method). Standard deviations are floored at 1e-6 of the current ones."""
        x = torch.as_tensor(samples).detach().to(self.mean.device, self.mean.dtype)
        if x.ndim != 2 or x.shape[1] != self.dim or len(x) == 0:
            raise _validate.fail_shape("samples", f"shape (n ≥ 1, {self.dim})", x.shape)
        std = x.std(dim=0, unbiased=False) if len(x) > 1 else self.std
        self.mean.copy_(x.mean(dim=0))
        self.log_std.copy_(torch.maximum(std, 1e-6 * self.std).log())
        return self

    def kl_to(self, other: Gaussian) -> float:
        """KL(self ‖ other), analytic (both diagonal Gaussians)."""
        var, var_o = self.std.square(), other.std.square()
        kl = other.log_std - self.log_std + (var + (self.mean - other.mean).square()) / (2 * var_o)
        return float((kl - 0.5).sum())

    def extra_repr(self) -> str:
        return f"dim={self.dim}"


def _check_noise(eps: Tensor, dim: int) -> Tensor:
    if not isinstance(eps, Tensor) or eps.ndim != 2 or eps.shape[1] != dim:
        raise _validate.fail_shape(
            "eps", f"a tensor of shape (n, {dim})", getattr(eps, "shape", ())
        )
    return eps


class GaussianMixture(nn.Module):
    """A mixture of K diagonal Gaussians over ``dim`` dimensions; means, log-stds and the
    mixture logits are tunable.

    Args:
        means: ``(K, dim)`` initial component means.
        std: initial standard deviation(s): a number, ``(dim,)`` or ``(K, dim)``.
        weights: initial mixture weights ``(K,)`` (positive; normalised), default equal.

    It follows the noise protocol with ``noise_dim = dim + 1``: the last coordinate picks the
    component through Φ (the standard normal CDF), the others are the offset within it.
    """

    def __init__(
        self,
        means: Sequence[Sequence[float]] | Tensor,
        std: float | Sequence[float] | Tensor = 1.0,
        weights: Sequence[float] | Tensor | None = None,
    ) -> None:
        super().__init__()
        m = torch.as_tensor(means, dtype=torch.get_default_dtype()).detach().clone()
        if m.ndim != 2 or m.shape[0] < 1 or m.shape[1] < 1 or not bool(torch.isfinite(m).all()):
            raise _validate.fail_shape("means", "finite numbers of shape (K, dim)", m.shape)
        k, dim = m.shape
        sd = torch.as_tensor(std, dtype=m.dtype).detach().clone()
        try:
            sd = torch.broadcast_to(sd, (k, dim)).clone()
        except RuntimeError:
            raise _validate.fail_shape(
                "std", f"a number, ({dim},) or ({k}, {dim})", sd.shape
            ) from None
        if not bool((sd > 0).all()) or not bool(torch.isfinite(sd).all()):
            raise _validate.fail("std", "finite numbers > 0", std)
        w = (
            torch.full((k,), 1.0 / k)
            if weights is None
            else torch.as_tensor(weights, dtype=m.dtype)
        )
        if w.shape != (k,) or not bool((w > 0).all()) or not bool(torch.isfinite(w).all()):
            raise _validate.fail("weights", f"{k} finite numbers > 0", weights)
        self.dim = dim
        self.means = nn.Parameter(m)
        self.log_stds = nn.Parameter(sd.log())
        self.logits = nn.Parameter((w / w.sum()).log())

    @property
    def components(self) -> int:
        return int(self.means.shape[0])

    @property
    def weights(self) -> Tensor:
        """The normalised mixture weights ``(K,)``."""
        return self.logits.softmax(0)

    def sample(self, n: int) -> Tensor:
        """``n`` samples ``(n, dim)`` (torch's global generator)."""
        n = _validate.nonneg_int("n", n)
        eps = torch.randn(n, self.dim + 1, device=self.means.device, dtype=self.means.dtype)
        return self.sample_from_noise(eps)

    @property
    def noise_dim(self) -> int:
        """``dim + 1``: the offset within the component, then the component's coordinate."""
        return self.dim + 1

    def sample_from_noise(self, eps: Tensor) -> Tensor:
        """Component c = the first with ``cumsum(weights)[c] > Φ(eps[:, dim])``; the sample
        ``means[c] + stds[c] · eps[:, :dim]``."""
        eps = _check_noise(eps, self.dim + 1)
        with torch.no_grad():
            e = eps.to(self.means.device, self.means.dtype)
            u = torch.special.ndtr(e[:, self.dim])
            cdf = torch.cumsum(self.weights, 0)[:-1]
            c = (u[:, None] > cdf[None, :]).sum(dim=1)
            return self.means[c] + self.log_stds[c].exp() * e[:, : self.dim]

    def log_prob(self, x: Tensor) -> Tensor:
        """Exact log-density of ``x`` ``(n, dim)`` → ``(n,)``."""
        if not isinstance(x, Tensor) or x.ndim != 2 or x.shape[1] != self.dim:
            raise _validate.fail_shape(
                "x", f"a tensor of shape (n, {self.dim})", getattr(x, "shape", ())
            )
        z = (x[:, None, :] - self.means) / self.log_stds.exp()
        per = (-0.5 * z.square() - self.log_stds - _HALF_LOG_2PI).sum(-1)
        return torch.logsumexp(per + self.logits.log_softmax(0), dim=1)

    def tunable_parameters(self) -> list[nn.Parameter]:
        """``[means, log_stds, logits]``."""
        return [self.means, self.log_stds, self.logits]

    def extra_repr(self) -> str:
        return f"components={self.components}, dim={self.dim}"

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

    def extra_repr(self) -> str:
        return f"dim={self.dim}"

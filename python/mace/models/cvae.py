"""The CVAE baseline of the grasping domain (seed appendix A, "CVAE Baseline").

"An architecture similar to the VAE prior model described above, with an additional encoder
to encode the condition contact points to a 128 dimensional latent μ_prior, σ_prior. In
addition to its usage in the KL divergence loss, the prior mean μ_prior is injected into the
decoder in various layers." Trained like the VAE but with β_KL = 1 and Adam 2e-4.

:class:`ContactCVAE`:

- recognition network q(z | x): the point-cloud VAE's PointNet encoder
  (:class:`mace.models.vae.PointNetEncoder`);
- condition encoder c → (μ_prior, log σ²_prior): an MLP over the flattened per-finger
  condition ``(x, y, z, hit)`` of each finger's contact (a miss is ``(0, 0, 0, 0)``), see
  :func:`contact_condition`;
- decoder: the VAE's MLP (128 → 64 → 128 → 512 → 1024 → N·3) with μ_prior concatenated to
  the input of every layer;
- loss: β_rec · Chamfer(recon, x) + β_KL · KL(q(z|x) ‖ N(μ_prior, σ²_prior)).

The condition layout is fixed at construction (``fingers``); a layout the model was not
trained on — e.g. the "ood" finger onto the tail — is out of distribution for it, which is
the point of the paper's OOD experiment.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mace import _validate
from mace._weights import build_model, read_weights, save_weights
from mace.models.vae import PointNetEncoder, chamfer_distance

__all__ = ["ContactCVAE", "CVAELoss", "contact_condition"]

#: Kind tag of exported weight files (format ``mace-contact-cvae/<version>``).
WEIGHTS_KIND = "contact-cvae"


def contact_condition(points: Any, hit: Any) -> Tensor:
    """The CVAE condition of contacts: ``(B, F, 3)`` points and ``(B, F)`` hits → ``(B, 4F)``.

    Per finger ``(x, y, z, 1)`` for a contact and ``(0, 0, 0, 0)`` for a miss (the NaN
    coordinates of a miss never reach the network). ``(F, 3)`` / ``(F,)`` give ``(1, 4F)``.
    """
    p = torch.as_tensor(points, dtype=torch.float32)
    h = torch.as_tensor(hit, dtype=torch.bool, device=p.device)
    if p.ndim not in (2, 3) or p.shape[-1] != 3:
        raise _validate.fail_shape("points", "shape (B, F, 3) or (F, 3)", p.shape)
    if p.ndim == 2:
        p, h = p[None], h[None]
    if h.shape != p.shape[:2]:
        raise _validate.fail_shape("hit", f"shape {tuple(p.shape[:2])} like points", h.shape)
    p = torch.where(h[..., None], p, torch.zeros((), dtype=p.dtype, device=p.device))
    return torch.cat([p, h[..., None].to(p.dtype)], dim=-1).flatten(1)


@dataclass
class CVAELoss:
    """The terms of :meth:`ContactCVAE.loss` (batch means; ``loss`` is differentiable)."""

    loss: Tensor
    rec: Tensor
    kl: Tensor


class _InjectedDecoder(nn.Module):
    """MLP z → (B, N, 3) with the condition vector concatenated to every layer's input."""

    def __init__(self, latent_dim: int, channels: Sequence[int], num_points: int) -> None:
        super().__init__()
        dims = [latent_dim, *channels, num_points * 3]
        self.layers = nn.ModuleList(
            nn.Linear(i + latent_dim, o) for i, o in zip(dims[:-1], dims[1:], strict=True)
        )
        self.num_points = num_points

    def forward(self, z: Tensor, inject: Tensor) -> Tensor:
        h = z
        for layer in self.layers[:-1]:
            h = F.relu(layer(torch.cat([h, inject], dim=-1)))
        out = self.layers[-1](torch.cat([h, inject], dim=-1))
        return out.view(z.shape[0], self.num_points, 3)


class ContactCVAE(nn.Module):
    """Conditional point-cloud VAE on finger contacts (the paper's CVAE baseline).

    Args:
        fingers: number of fingers F of the condition (the task's layout: 5).
        latent_dim: size of z and of μ_prior (seed: 128).
        num_points: points per decoded cloud (seed: 2048).
        encoder_channels, encoder_hidden: the PointNet recognition network.
        decoder_channels: hidden widths of the decoder MLP.
        condition_hidden: widths of the condition encoder's hidden layers.
    """

    def __init__(
        self,
        fingers: int = 5,
        latent_dim: int = 128,
        num_points: int = 2048,
        encoder_channels: Sequence[int] = (64, 128, 256, 256, 512),
        encoder_hidden: int = 256,
        decoder_channels: Sequence[int] = (64, 128, 512, 1024),
        condition_hidden: Sequence[int] = (256, 256),
    ) -> None:
        super().__init__()
        for name, value in (
            ("fingers", fingers),
            ("latent_dim", latent_dim),
            ("num_points", num_points),
        ):
            if value < 1:
                raise _validate.fail(name, "an integer ≥ 1", value)
        self.fingers = int(fingers)
        self.latent_dim = int(latent_dim)
        self.num_points = int(num_points)
        self.encoder = PointNetEncoder(latent_dim, tuple(encoder_channels), encoder_hidden)
        dims = [4 * self.fingers, *condition_hidden]
        self.condition_layers = nn.ModuleList(
            nn.Linear(i, o) for i, o in zip(dims[:-1], dims[1:], strict=True)
        )
        self.prior_mu = nn.Linear(dims[-1], latent_dim)
        self.prior_logvar = nn.Linear(dims[-1], latent_dim)
        self.decoder = _InjectedDecoder(latent_dim, tuple(decoder_channels), num_points)
        self._config = {
            "fingers": self.fingers,
            "latent_dim": self.latent_dim,
            "num_points": self.num_points,
            "encoder_channels": [int(c) for c in encoder_channels],
            "encoder_hidden": int(encoder_hidden),
            "decoder_channels": [int(c) for c in decoder_channels],
            "condition_hidden": [int(c) for c in condition_hidden],
        }
        #: free-form information about how the weights were made (set by :meth:`load`)
        self.metadata: dict[str, Any] = {}

    @property
    def config(self) -> dict[str, Any]:
        """The constructor arguments, as a JSON-able dict."""
        return dict(self._config)

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> ContactCVAE:
        """Build a model from :attr:`config`."""
        return cls(**config)

    def export(
        self, path: str | Path, *, int8: bool = True, metadata: dict[str, Any] | None = None
    ) -> Path:
        """Write compact weights plus the config (format ``mace-contact-cvae/2``; float16
        with the large matrices as int8 + per-row scales, see :mod:`mace._weights`)."""
        return save_weights(path, WEIGHTS_KIND, self.config, self.state_dict(), metadata, int8=int8)

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> ContactCVAE:
        """Load a file written by :meth:`export` (float32, eval mode, ``metadata`` set)."""
        config, state, metadata = read_weights(path, WEIGHTS_KIND, map_location)
        model = build_model(cls, config, state, path)
        model.metadata = metadata
        return model.eval()

    def _check_condition(self, c: Tensor) -> Tensor:
        if c.ndim != 2 or c.shape[1] != 4 * self.fingers:
            what = f"a condition of shape (B, {4 * self.fingers}) (see contact_condition)"
            raise _validate.fail_shape("c", what, c.shape)
        return c

    def prior(self, c: Tensor) -> tuple[Tensor, Tensor]:
        """Conditional prior p(z | c): c (B, 4F) → (μ_prior, log σ²_prior), each (B, D)."""
        h = self._check_condition(c)
        for layer in self.condition_layers:
            h = F.relu(layer(h))
        return self.prior_mu(h), self.prior_logvar(h)

    def encode(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Recognition q(z | x): x (B, N, 3) → (μ, log σ²)."""
        if x.ndim != 3 or x.shape[-1] != 3 or x.shape[1] == 0:
            raise _validate.fail_shape("x", "shape (B, N>0, 3)", x.shape)
        return self.encoder(x)

    def decode(self, z: Tensor, prior_mu: Tensor) -> Tensor:
        """z (B, D) with μ_prior (B, D) injected → clouds (B, num_points, 3)."""
        return self.decoder(z, prior_mu)

    @staticmethod
    def kl(mu: Tensor, logvar: Tensor, prior_mu: Tensor, prior_logvar: Tensor) -> Tensor:
        """KL(N(μ, σ²) ‖ N(μ_p, σ_p²)) per row, (B,)."""
        return 0.5 * (
            prior_logvar
            - logvar
            + (logvar.exp() + (mu - prior_mu).square()) / prior_logvar.exp()
            - 1.0
        ).sum(dim=-1)

    def loss(
        self,
        x: Tensor,
        c: Tensor,
        target: Tensor | None = None,
        *,
        beta_rec: float = 50.0,
        beta_kl: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> CVAELoss:
        """β_rec · Chamfer(recon, target) + β_KL · KL(q(z|x) ‖ p(z|c)), batch means.

        Args:
            x: (B, N, 3) clouds for the recognition network (may be a subset of points).
            c: (B, 4F) conditions of the same clouds (:func:`contact_condition`).
            target: (B, M, 3) clouds to reconstruct; default ``x``.
            beta_rec, beta_kl: loss weights (seed: 50 and 1).
        """
        target = x if target is None else target
        if c.shape[0] != x.shape[0]:
            raise _validate.fail("c", f"{x.shape[0]} rows like x", c.shape[0])
        mu, logvar = self.encode(x)
        pmu, plogvar = self.prior(c)
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        z = mu + torch.exp(0.5 * logvar) * eps
        recon = self.decode(z, pmu)
        rec = chamfer_distance(recon, target).mean()
        kl = self.kl(mu, logvar, pmu, plogvar).mean()
        return CVAELoss(beta_rec * rec + beta_kl * kl, rec, kl)

    @torch.no_grad()
    def sample(self, c: Tensor, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``n`` clouds from p(x | c) for one condition ``c`` ((4F,) or (1, 4F)): (n, N, 3)."""
        c = c.reshape(1, -1) if c.ndim == 1 else c
        if c.shape[0] != 1:
            width = 4 * self.fingers
            raise _validate.fail_shape("c", f"one condition, ({width},) or (1, {width})", c.shape)
        n = _validate.nonneg_int("n", n)
        pmu, plogvar = self.prior(c)
        eps = torch.randn(
            (n, self.latent_dim), generator=generator, device=pmu.device, dtype=pmu.dtype
        )
        z = pmu + torch.exp(0.5 * plogvar) * eps
        return self.decode(z, pmu.expand(n, -1))

    def num_parameters(self) -> int:
        """Number of trainable parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)

    def extra_repr(self) -> str:
        return f"fingers={self.fingers}, latent_dim={self.latent_dim}, points={self.num_points}"

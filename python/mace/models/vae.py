"""The point-cloud VAE prior and its MACE-VAE wrapper.

:class:`PointCloudVAE` follows the seed's architecture (Soft-IntroVAE's point-cloud model): a
PointNet-style encoder — shared per-point layers 3→64→128→256→256→512, max-pool over the
points, a 512→256 fully connected layer, heads for μ and log σ² of a 128-d latent — and an MLP
decoder 128→64→128→512→1024→2048·3. The per-point layers are :class:`torch.nn.Linear` applied
to channels-last ``(B, N, C)`` input (a 1×1 convolution, faster on CPU than ``Conv1d``).

:class:`LatentPriorVAE` is the tunable model of MACE-VAE: the VAE frozen, with a tunable latent
prior N(μ, diag σ²) and two log-likelihood proxies (``"latent"`` and ``"encoder"``).
:class:`LatentSamples` is what it samples: the clouds together with the z that produced them
and a per-draw cache of the encoder posteriors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from mace import _validate
from mace._weights import build_model, read_weights, save_weights
from mace.scoring import knn

Proxy = Literal["latent", "encoder"]
_LOG_2PI = math.log(2.0 * math.pi)
#: Kind tag of exported weight files (format ``mace-pointcloud-vae/<version>``).
WEIGHTS_KIND = "pointcloud-vae"


def chamfer_distance(a: Tensor, b: Tensor) -> Tensor:
    """Batched symmetric Chamfer distance with squared distances summed over the points.

    ``CD(a_i, b_i) = Σ_{p∈a_i} min_{q∈b_i} ‖p−q‖² + Σ_{q∈b_i} min_{p∈a_i} ‖q−p‖²`` — the seed's
    CD (= CD_k with k = 1), one pair per batch row. The nearest neighbours are found by the
    Rust :func:`mace.scoring.knn` (no gradient); the squared distances to them are computed in
    torch, so the result is differentiable in both ``a`` and ``b``.

    Args:
        a: (B, N, 3) float tensor.
        b: (B, M, 3) float tensor on the same device.

    Returns:
        (B,) tensor.
    """
    if a.ndim != 3 or a.shape[-1] != 3:
        raise _validate.fail_shape("a", "shape (B, N, 3)", a.shape)
    if b.ndim != 3 or b.shape[-1] != 3:
        raise _validate.fail_shape("b", "shape (B, M, 3)", b.shape)
    if a.shape[0] != b.shape[0]:
        raise _validate.fail("b", f"{a.shape[0]} clouds, as many as a", b.shape[0])
    with torch.no_grad():
        a_c = a.detach().to("cpu", torch.float32).contiguous()
        b_c = b.detach().to("cpu", torch.float32).contiguous()
        idx_ab = knn(a_c, b_c, 1).to(a.device)  # (B, N, 1): nearest point of b for each of a
        idx_ba = knn(b_c, a_c, 1).to(a.device)  # (B, M, 1)
    nn_b = torch.gather(b, 1, idx_ab.expand(-1, -1, 3))
    nn_a = torch.gather(a, 1, idx_ba.expand(-1, -1, 3))
    return (a - nn_b).square().sum(dim=(1, 2)) + (b - nn_a).square().sum(dim=(1, 2))


def _check_clouds(x: Any, name: str = "x") -> Tensor:
    if not isinstance(x, Tensor):
        raise _validate.fail(name, "a torch tensor of shape (B, N, 3)", type(x))
    if x.ndim != 3 or x.shape[-1] != 3 or x.shape[1] == 0:
        raise _validate.fail_shape(name, "shape (B, N>0, 3)", x.shape)
    return x


class PointNetEncoder(nn.Module):
    """PointNet encoder: shared per-point Linear(+BatchNorm)+ReLU layers, max-pool, FC,
    μ / log σ² heads. ``norm="batch"`` puts a BatchNorm over all points of the batch after
    each per-point layer, as the original PointNet does."""

    def __init__(
        self,
        latent_dim: int = 128,
        channels: Sequence[int] = (64, 128, 256, 256, 512),
        hidden: int = 256,
        norm: str = "none",
    ) -> None:
        super().__init__()
        _validate.choice("norm", norm, ("none", "batch"))
        dims = [3, *channels]
        self.point_layers = nn.ModuleList(
            nn.Linear(i, o) for i, o in zip(dims[:-1], dims[1:], strict=True)
        )
        self.norms = nn.ModuleList(nn.BatchNorm1d(c) for c in channels) if norm == "batch" else None
        self.fc = nn.Linear(dims[-1], hidden)
        self.mu = nn.Linear(hidden, latent_dim)
        self.logvar = nn.Linear(hidden, latent_dim)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """x (B, N, 3) → (μ, log σ²), each (B, latent_dim)."""
        h = x
        for i, layer in enumerate(self.point_layers):
            h = layer(h)
            if self.norms is not None:
                b, n, c = h.shape
                h = self.norms[i](h.reshape(b * n, c)).reshape(b, n, c)
            h = F.relu(h)
        h = h.amax(dim=1)
        h = F.relu(self.fc(h))
        return self.mu(h), self.logvar(h)


class MLPDecoder(nn.Module):
    """MLP decoder z (B, D) → (B, num_points, 3), ReLU between layers, linear output."""

    def __init__(
        self,
        latent_dim: int = 128,
        channels: Sequence[int] = (64, 128, 512, 1024),
        num_points: int = 2048,
    ) -> None:
        super().__init__()
        dims = [latent_dim, *channels, num_points * 3]
        self.layers = nn.ModuleList(
            nn.Linear(i, o) for i, o in zip(dims[:-1], dims[1:], strict=True)
        )
        self.num_points = num_points

    def forward(self, z: Tensor) -> Tensor:
        h = z
        for layer in self.layers[:-1]:
            h = F.relu(layer(h))
        return self.layers[-1](h).view(z.shape[0], self.num_points, 3)


@dataclass
class VAELoss:
    """The terms of :meth:`PointCloudVAE.loss` (batch means; ``loss`` is differentiable)."""

    loss: Tensor
    rec: Tensor
    kl: Tensor


class PointCloudVAE(nn.Module):
    """Point-cloud VAE (seed architecture) with prior N(0, σ_z² I) on the latent.

    Args:
        latent_dim: size of z (seed: 128).
        num_points: points per decoded cloud (seed: 2048).
        encoder_channels: widths of the shared per-point layers after the 3-d input.
        encoder_hidden: width of the FC layer after the max-pool.
        decoder_channels: hidden widths of the decoder MLP.
        sigma_z: standard deviation of the latent prior (completion domain: 1.0).
        encoder_norm: ``"batch"``: BatchNorm after each per-point encoder layer (the
            grasping prior needs it: without, the encoder's features die on airplanes and
            the model collapses to the mean shape; see ``scripts/airplanes_training.md``).
    """

    def __init__(
        self,
        latent_dim: int = 128,
        num_points: int = 2048,
        encoder_channels: Sequence[int] = (64, 128, 256, 256, 512),
        encoder_hidden: int = 256,
        decoder_channels: Sequence[int] = (64, 128, 512, 1024),
        sigma_z: float = 1.0,
        encoder_norm: str = "none",
    ) -> None:
        super().__init__()
        for name, value in (("latent_dim", latent_dim), ("num_points", num_points)):
            if value < 1:
                raise _validate.fail(name, "an integer ≥ 1", value)
        sigma_z = _validate.positive_real("sigma_z", sigma_z)
        self.latent_dim = int(latent_dim)
        self.num_points = int(num_points)
        self.encoder_channels = tuple(int(c) for c in encoder_channels)
        self.encoder_hidden = int(encoder_hidden)
        self.decoder_channels = tuple(int(c) for c in decoder_channels)
        self.sigma_z = float(sigma_z)
        self.encoder_norm = str(encoder_norm)
        self.encoder = PointNetEncoder(
            latent_dim, self.encoder_channels, encoder_hidden, norm=self.encoder_norm
        )
        self.decoder = MLPDecoder(latent_dim, self.decoder_channels, num_points)
        #: free-form information about how the weights were made (set by :meth:`load`)
        self.metadata: dict[str, Any] = {}

    # -- configuration --------------------------------------------------------------------
    @property
    def config(self) -> dict[str, Any]:
        """The constructor arguments, as a JSON-able dict."""
        return {
            "latent_dim": self.latent_dim,
            "num_points": self.num_points,
            "encoder_channels": list(self.encoder_channels),
            "encoder_hidden": self.encoder_hidden,
            "decoder_channels": list(self.decoder_channels),
            "sigma_z": self.sigma_z,
            "encoder_norm": self.encoder_norm,
        }

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> PointCloudVAE:
        """Build a model from :attr:`config`."""
        return cls(**config)

    # -- the model ------------------------------------------------------------------------
    def encode(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior q(z|x): x (B, N, 3), any N ≥ 1 → (μ, log σ²), each (B, latent_dim)."""
        mu, logvar = self.encoder(_check_clouds(x))
        if self.sigma_z != 1.0:
            # The encoder works in units of the prior: an untrained one starts at about
            # N(0, σ_z²) instead of N(0, 1). With σ_z = 0.2 the unit start costs ≈ 10 nats
            # of KL per dimension and the airplanes VAE collapsed onto its prior.
            mu = mu * self.sigma_z
            logvar = logvar + 2.0 * math.log(self.sigma_z)
        return mu, logvar

    def decode(self, z: Tensor) -> Tensor:
        """z (B, latent_dim) → clouds (B, num_points, 3)."""
        if z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise _validate.fail_shape("z", f"shape (B, {self.latent_dim})", z.shape)
        return self.decoder(z)

    @staticmethod
    def reparameterize(
        mu: Tensor, logvar: Tensor, generator: torch.Generator | None = None, noise: float = 1.0
    ) -> Tensor:
        """z = μ + noise·σ·ε, ε ~ N(0, I) (``noise`` < 1 only in a training warm-up)."""
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        return mu + (noise * torch.exp(0.5 * logvar)) * eps

    def kl_divergence(self, mu: Tensor, logvar: Tensor) -> Tensor:
        """KL(N(μ, diag exp(logvar)) ‖ N(0, σ_z² I)) per row, (B,)."""
        var_ratio = torch.exp(logvar) / self.sigma_z**2
        return 0.5 * (var_ratio + mu.square() / self.sigma_z**2 - 1.0 - torch.log(var_ratio)).sum(
            dim=-1
        )

    def forward(
        self, x: Tensor, generator: torch.Generator | None = None, noise: float = 1.0
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Encode, sample z (noise scaled by ``noise``), decode: → (recon, μ, log σ², z)."""
        mu, logvar = self.encode(x)
        z = self.reparameterize(mu, logvar, generator, noise)
        return self.decode(z), mu, logvar, z

    def loss(
        self,
        x: Tensor,
        target: Tensor | None = None,
        *,
        beta_rec: float = 1.0,
        beta_kl: float = 0.1,
        generator: torch.Generator | None = None,
        noise: float = 1.0,
    ) -> VAELoss:
        """β_rec · Chamfer(recon, target) + β_KL · KL(q(z|x) ‖ N(0, σ_z²)), batch means.

        Args:
            x: (B, N, 3) encoder input (may be a random subset of each cloud's points).
            target: (B, M, 3) clouds to reconstruct; default ``x``.
            beta_rec, beta_kl: loss weights (completion domain: 1 and 0.1).
            generator: RNG of the reparameterisation noise.
            noise: scale of that noise (1: the VAE; < 1 during a deterministic warm-up).
        """
        target = x if target is None else _check_clouds(target, "target")
        recon, mu, logvar, _ = self(x, generator, noise)
        rec = chamfer_distance(recon, target).mean()
        kl = self.kl_divergence(mu, logvar).mean()
        return VAELoss(loss=beta_rec * rec + beta_kl * kl, rec=rec, kl=kl)

    @torch.no_grad()
    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """n clouds decoded from z ~ N(0, σ_z² I), (n, num_points, 3)."""
        p = next(self.parameters())
        z = self.sigma_z * torch.randn(
            n, self.latent_dim, generator=generator, device=p.device, dtype=p.dtype
        )
        return self.decode(z)

    @torch.no_grad()
    def reconstruct(self, x: Tensor, chunk: int = 256) -> Tensor:
        """Decode the posterior means: x (B, N, 3) → (B, num_points, 3), no gradient."""
        _check_clouds(x)
        parts = [self.decode(self.encode(x[i : i + chunk])[0]) for i in range(0, len(x), chunk)]
        if not parts:
            p = next(self.parameters())
            return torch.empty(0, self.num_points, 3, device=p.device, dtype=p.dtype)
        return torch.cat(parts)

    # -- weights --------------------------------------------------------------------------
    def export(
        self,
        path: str | Path,
        *,
        int8: bool = True,
        metadata: dict[str, Any] | None = None,
    ) -> Path:
        """Write compact weights plus the config (format ``mace-pointcloud-vae/2``).

        Float16, with the large decoder matrices as int8 + per-row scales unless ``int8`` is
        False (see :mod:`mace._weights`; 7.6 MB for the seed architecture instead of 14.7 MB
        in float16). :meth:`load` reads it back with ``torch.load(weights_only=True)``.
        """
        return save_weights(path, WEIGHTS_KIND, self.config, self.state_dict(), metadata, int8=int8)

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> PointCloudVAE:
        """Load a file written by :meth:`export` (weights become float32, model in eval mode).

        The export's ``metadata`` is available afterwards as ``model.metadata``.
        """
        config, state, metadata = read_weights(path, WEIGHTS_KIND, map_location)
        model = build_model(cls, config, state, path)
        model.metadata = metadata
        return model.eval()


# --------------------------------------------------------------------------------------------
# MACE-VAE
# --------------------------------------------------------------------------------------------


class PosteriorCache:
    """Encoder posteriors q(z|x) of the clouds of one draw, filled lazily, once per cloud.

    Shared by a :class:`LatentSamples` draw and every subset indexed from it, so encoding the
    elites of one minibatch also serves later minibatches of the same draw.
    """

    def __init__(self, points: Tensor, latent_dim: int) -> None:
        n = points.shape[0]
        self.points = points
        self.mu = torch.zeros(n, latent_dim, device=points.device, dtype=points.dtype)
        self.logvar = torch.zeros_like(self.mu)
        self.valid = torch.zeros(n, dtype=torch.bool, device=points.device)
        #: number of clouds encoded so far (each at most once)
        self.encoded = 0

    def fill(self, rows: Tensor, vae: PointCloudVAE, chunk: int = 64) -> None:
        """Encode the not yet cached clouds among ``rows`` (no gradient)."""
        need = torch.unique(rows[~self.valid[rows]])
        if need.numel() == 0:
            return
        with torch.no_grad():
            for start in range(0, need.numel(), chunk):
                part = need[start : start + chunk]
                mu, logvar = vae.encode(self.points[part])
                self.mu[part] = mu.to(self.mu.dtype)
                self.logvar[part] = logvar.to(self.logvar.dtype)
        self.valid[need] = True
        self.encoded += int(need.numel())


@dataclass
class LatentSamples:
    """A draw from a :class:`LatentPriorVAE`: clouds plus the latents that produced them.

    Index it with an int, slice, bool mask or LongTensor to get a sub-draw (sharing the
    posterior cache); ``len()`` is the number of clouds. Tasks read :attr:`points`.

    Attributes:
        points: (n, N, 3) decoded clouds.
        z: (n, D) the latents they were decoded from.
        cache: encoder posteriors of the whole draw (filled lazily), or None.
        rows: (n,) rows of ``cache`` that these samples occupy (None: 0..n-1).
    """

    points: Tensor
    z: Tensor
    cache: PosteriorCache | None = field(default=None, repr=False)
    rows: Tensor | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.points.shape[0] != self.z.shape[0]:
            raise _validate.fail(
                "z", f"{self.points.shape[0]} latents, one per cloud of points", self.z.shape[0]
            )

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> Any:
        """The (n, N, 3) points as a numpy array, so ``np.asarray(draw)`` works (plots)."""
        points = self.points.detach()
        if copy is False and points.device.type != "cpu":
            raise ValueError("LatentSamples on a GPU cannot become a numpy array without a copy")
        array = points.cpu().numpy()
        if dtype is not None and array.dtype != dtype:
            if copy is False:
                raise ValueError(f"cannot convert {array.dtype} to {dtype} without a copy")
            return array.astype(dtype)
        return array.copy() if copy else array

    def _rows(self) -> Tensor:
        if self.rows is not None:
            return self.rows
        return torch.arange(len(self), device=self.points.device)

    def __getitem__(self, index: Any) -> LatentSamples:
        if isinstance(index, Tensor) and index.device != self.points.device:
            index = index.to(self.points.device)
        local = torch.arange(len(self), device=self.points.device)[index]
        if local.ndim == 0:
            local = local.reshape(1)
        return LatentSamples(self.points[local], self.z[local], self.cache, self._rows()[local])

    @property
    def posterior(self) -> tuple[Tensor, Tensor] | None:
        """Cached (μ, log σ²) of q(z|x) for these samples, or None while not all are cached."""
        if self.cache is None:
            return None
        rows = self._rows()
        if not bool(self.cache.valid[rows].all()):
            return None
        return self.cache.mu[rows], self.cache.logvar[rows]

    @classmethod
    def cat(cls, items: Sequence[LatentSamples]) -> LatentSamples:
        """Concatenate draws; the posterior cache is kept only when all share it."""
        if not items:
            raise _validate.fail("items", "at least one LatentSamples", items)
        points = torch.cat([i.points for i in items])
        z = torch.cat([i.z for i in items])
        cache = items[0].cache
        if cache is not None and all(i.cache is cache for i in items):
            return cls(points, z, cache, torch.cat([i._rows() for i in items]))
        return cls(points, z)

    def cpu(self) -> LatentSamples:
        """The samples on the CPU (the cache is kept only when it already lives there)."""
        if self.points.device.type == "cpu":
            return self
        return LatentSamples(self.points.cpu(), self.z.cpu())

    def detach(self) -> LatentSamples:
        """A copy without the cache, tensors detached (e.g. to save or send elsewhere)."""
        return LatentSamples(self.points.detach().clone(), self.z.detach().clone())


def _points_of(x: Any) -> Tensor:
    return x.points if isinstance(x, LatentSamples) else x


class LatentPriorVAE(nn.Module):
    """MACE-VAE: a frozen :class:`PointCloudVAE` with a tunable latent prior N(μ, diag σ²).

    Only ``mu`` and ``log_sigma`` are tunable (:meth:`tunable_parameters`); they start at
    μ = 0, σ = the VAE's σ_z. The encoder and decoder are frozen (``requires_grad=False``) and
    kept in eval mode.

    Log-likelihood proxies (``proxy``, changeable at any time):

    - ``"latent"`` (default): log p(x) ≈ log N(z; μ, σ²) with the z that produced the sample
      (exact in latent space, no encoder pass). A raw tensor (no z) is encoded once and its
      posterior mean stands in for z.
    - ``"encoder"``: log p(x) ≈ −KL(q(z|x) ‖ N(μ, σ²)) with q from the frozen encoder. For a
      :class:`LatentSamples` draw, q is computed at most once per cloud of the draw and cached
      in it (on first use, only for the clouds asked for); raw tensors are encoded on every
      call.

    Args:
        vae: the trained VAE (frozen in place).
        proxy: ``"latent"`` or ``"encoder"``.
        sigma: initial σ (default ``vae.sigma_z``).
    """

    def __init__(self, vae: PointCloudVAE, proxy: Proxy = "latent", sigma: float | None = None):
        super().__init__()
        self.vae = vae
        self.vae.requires_grad_(False)
        self.vae.eval()
        sigma0 = _validate.positive_real("sigma", vae.sigma_z if sigma is None else sigma)
        dim = vae.latent_dim
        p = next(vae.parameters())
        self.mu = nn.Parameter(torch.zeros(dim, device=p.device, dtype=p.dtype))
        self.log_sigma = nn.Parameter(
            torch.full((dim,), math.log(sigma0), device=p.device, dtype=p.dtype)
        )
        self.proxy = proxy
        self.initial_sigma = sigma0
        #: clouds pushed through the encoder by :meth:`log_prob` (diagnostics)
        self.encoded_clouds = 0

    @property
    def proxy(self) -> Proxy:
        return self._proxy

    @proxy.setter
    def proxy(self, value: Proxy) -> None:
        self._proxy = _validate.choice("proxy", value, ("latent", "encoder"))

    @property
    def latent_dim(self) -> int:
        return self.vae.latent_dim

    @property
    def sigma(self) -> Tensor:
        """σ = exp(log_sigma), (D,)."""
        return self.log_sigma.exp()

    def train(self, mode: bool = True) -> LatentPriorVAE:
        """Switch mode; the frozen VAE always stays in eval mode."""
        super().train(mode)
        self.vae.eval()
        return self

    def tunable_parameters(self) -> list[nn.Parameter]:
        """[mu, log_sigma]."""
        return [self.mu, self.log_sigma]

    def distribution(self) -> torch.distributions.Distribution:
        """The current latent prior as a torch distribution (event shape (D,))."""
        return torch.distributions.Independent(torch.distributions.Normal(self.mu, self.sigma), 1)

    @torch.no_grad()
    def sample_latent(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """n latents z ~ N(μ, σ²), (n, D)."""
        eps = torch.randn(
            n, self.latent_dim, generator=generator, device=self.mu.device, dtype=self.mu.dtype
        )
        return self.mu + self.sigma * eps

    @torch.no_grad()
    def decode(self, z: Tensor, chunk: int = 1024) -> Tensor:
        """Decode latents (n, D) → clouds (n, N, 3), no gradient."""
        parts = [self.vae.decode(z[i : i + chunk]) for i in range(0, z.shape[0], chunk)]
        if not parts:
            return torch.empty(0, self.vae.num_points, 3, device=z.device, dtype=z.dtype)
        return torch.cat(parts)

    @torch.no_grad()
    def sample(
        self, n: int, generator: torch.Generator | None = None, *, encode: bool = False
    ) -> LatentSamples:
        """Draw n clouds: z ~ N(μ, σ²), x = decoder(z).

        Args:
            n: number of samples.
            generator: torch RNG (default: the global one).
            encode: fill the posterior cache of the whole draw now (otherwise lazily).
        """
        n = _validate.nonneg_int("n", n)
        z = self.sample_latent(n, generator)
        points = self.decode(z)
        draw = LatentSamples(points, z, PosteriorCache(points, self.latent_dim))
        if encode:
            self._posterior(draw)
        return draw

    @property
    def noise_dim(self) -> int:
        """Standard-normal coordinates per sample (the optional noise protocol of
        :class:`mace.Model`): the latent dimension D."""
        return self.latent_dim

    @torch.no_grad()
    def sample_from_noise(self, eps: Tensor) -> LatentSamples:
        """The draw that standard-normal noise ``eps`` ``(n, D)`` maps to: z = μ + σ·eps,
        x = decoder(z). ``sample(n)`` is this map applied to fresh noise."""
        if not isinstance(eps, Tensor) or eps.ndim != 2 or eps.shape[1] != self.latent_dim:
            raise _validate.fail_shape(
                "eps", f"a tensor of shape (n, {self.latent_dim})", getattr(eps, "shape", ())
            )
        z = self.mu + self.sigma * eps.to(self.mu.device, self.mu.dtype)
        points = self.decode(z)
        return LatentSamples(points, z, PosteriorCache(points, self.latent_dim))

    @torch.no_grad()
    def initialize_from_(self, samples: LatentSamples | Tensor) -> LatentPriorVAE:
        """Set μ and σ to the moments of the latents of ``samples`` (a draw, or z ``(n, D)``)
        — the maximum-likelihood fit of the latent proxy — before ``method="subset"``'s Adam
        steps (optional protocol method). σ is floored at 1e-3 of the prior's."""
        z = samples.z if isinstance(samples, LatentSamples) else torch.as_tensor(samples)
        z = z.detach().to(self.mu.device, self.mu.dtype)
        if z.ndim != 2 or z.shape[1] != self.latent_dim or len(z) == 0:
            raise _validate.fail_shape(
                "samples", f"latents of shape (n ≥ 1, {self.latent_dim})", z.shape
            )
        floor = torch.full_like(self.mu, 1e-3 * self.initial_sigma)
        std = z.std(dim=0, unbiased=False) if len(z) > 1 else self.sigma
        self.mu.copy_(z.mean(dim=0))
        self.log_sigma.copy_(torch.maximum(std, floor).log())
        return self

    def kl_to(self, other: LatentPriorVAE) -> float:
        """KL(this latent prior ‖ ``other``'s), analytic (both diagonal Gaussians): the
        optional protocol method :func:`mace.tune` uses for its KL-to-the-prior diagnostic."""
        var, var_o = self.sigma.square(), other.sigma.square()
        kl = other.log_sigma - self.log_sigma + (var + (self.mu - other.mu).square()) / (2 * var_o)
        return float((kl - 0.5).sum())

    def encode(self, x: Tensor | LatentSamples) -> tuple[Tensor, Tensor]:
        """Posterior (μ_q, log σ_q²) of q(z|x), no gradient; cached for a draw."""
        return self._posterior(x)

    def _posterior(self, x: Tensor | LatentSamples) -> tuple[Tensor, Tensor]:
        if isinstance(x, LatentSamples) and x.cache is not None:
            rows = x._rows()
            before = x.cache.encoded
            x.cache.fill(rows, self.vae)
            self.encoded_clouds += x.cache.encoded - before
            return x.cache.mu[rows], x.cache.logvar[rows]
        points = _check_clouds(_points_of(x))
        with torch.no_grad():
            parts = [self.vae.encode(points[i : i + 64]) for i in range(0, len(points), 64)]
        self.encoded_clouds += len(points)
        if not parts:
            empty = points.new_zeros(0, self.latent_dim)
            return empty, empty
        return torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])

    def log_prob(self, x: Tensor | LatentSamples) -> Tensor:
        """The log-likelihood proxy (see the class doc), (n,), differentiable in mu/log_sigma."""
        if self.proxy == "latent":
            if isinstance(x, LatentSamples):
                z = x.z
            else:
                z = self._posterior(x)[0]
            return self.latent_log_prob(z)
        mu_q, logvar_q = self._posterior(x)
        return -self.kl_to_prior(mu_q, logvar_q)

    def latent_log_prob(self, z: Tensor) -> Tensor:
        """log N(z; μ, diag σ²) summed over the latent dims, (n,)."""
        return (-0.5 * ((z - self.mu) / self.sigma).square() - self.log_sigma - 0.5 * _LOG_2PI).sum(
            dim=-1
        )

    def kl_to_prior(self, mu_q: Tensor, logvar_q: Tensor) -> Tensor:
        """KL(N(μ_q, diag exp(logvar_q)) ‖ N(μ, diag σ²)) per row, (n,)."""
        var_q = logvar_q.exp()
        return (
            self.log_sigma
            - 0.5 * logvar_q
            + (var_q + (mu_q - self.mu).square()) / (2.0 * self.sigma.square())
            - 0.5
        ).sum(dim=-1)

    @torch.no_grad()
    def scale_spread_(self, factor: float) -> LatentPriorVAE:
        """σ times ``factor`` > 0, in place (μ kept): how subset simulation narrows its fit
        until enough of its samples keep to the event (:mod:`mace.inference.subset`).

        Returns:
            self.
        """
        factor = _validate.positive_real("factor", factor)
        self.log_sigma.add_(math.log(factor))
        return self

    @torch.no_grad()
    def reset(self) -> None:
        """Back to the untuned prior μ = 0, σ = the initial σ (σ_z by default)."""
        self.mu.zero_()
        self.log_sigma.fill_(math.log(self.initial_sigma))


__all__ = [
    "LatentPriorVAE",
    "LatentSamples",
    "MLPDecoder",
    "PointCloudVAE",
    "PointNetEncoder",
    "PosteriorCache",
    "VAELoss",
    "chamfer_distance",
]

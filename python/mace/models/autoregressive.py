"""The autoregressive inverse-kinematics prior of the paper (appendix B).

``p(q | target) = Π_i p(q_i | target, q_1 … q_{i-1})``: every joint has its own MLP (5 hidden
layers of 200 units, LeakyReLU) that maps the target and the joints before it to a
2-component Gaussian mixture over that joint. The log-likelihood is exact, so MACE tunes
all the weights.

Joints are modelled in normalised coordinates ``u = 2 (q − lower) / (upper − lower) − 1``
(the joint limits map to ±1); :meth:`AutoregressiveIK.log_prob` is the density of ``q``
itself (the constant Jacobian of the map included). Per joint and component the MLP's raw
outputs ``(logit, a, b)`` become

* weight ``softmax(logits)``;
* mean ``mean_range · tanh(a)`` with ``mean_range = 1.1``: the means stay within 1.1× the
  joint range (a 5 % margin beyond each limit);
* standard deviation ``σ_min + softplus(b)``, with ``σ_min = min_std · 2 / (upper − lower)``
  — ``min_std = 0.0025`` rad in joint units — so no component collapses to a spike.

Samples are clipped to the joint limits (``u`` to [−1, 1]; the clipped value is also what
the later joints are conditioned on). :meth:`~AutoregressiveIK.log_prob` is the exact
density of the *unclipped* mixture at ``q``: clipping only moves the rare tail mass beyond
a limit (means are at most 5 % of the range outside it) onto the limit, so the tuning's
elites — configurations within the limits — get their exact mixture log-likelihood, and the
density integrates to 1 over the real line.

On the CPU with float32 weights (the default), sampling and the log-likelihood with its
gradient run in mace's Rust core (``mace._core.ar_mixture_*``: the whole batch in one call,
the GIL released, the rows split over rayon's threads — ``RAYON_NUM_THREADS`` caps them —
the weights read zero-copy from the parameters); elsewhere (CUDA, float64, gradients with
respect to the configurations) the same maths runs in torch. ``model.native = False``
forces the torch implementation, the reference the tests compare the Rust kernels with.

A model is conditioned on one target at a time — :meth:`AutoregressiveIK.set_target` — so
that it satisfies the :class:`mace.Model` protocol (``sample(n)``, ``log_prob(x)``,
``tunable_parameters()``); ``sample`` and ``log_prob`` also take an explicit per-sample
``target`` for training.

Two kinds of condition (``condition=``):

* ``"position"`` (the paper's, the default): the hand position, fed as
  ``(p − base) / reach`` (3 numbers);
* ``"pose"``: the hand pose, fed as ``(p − base) / reach`` followed by the continuous 6-D
  representation of its orientation (Zhou et al., CVPR 2019: the first two columns of the
  rotation matrix, :func:`rotation_6d`) — 9 numbers. ``set_target(p, orientation=xyzw)``
  takes the orientation as a quaternion; an explicit per-sample ``target`` is ``(n, 9)``:
  positions then the 6-D rotations (:func:`pose_condition`).

Both run in the Rust kernels (their condition width is the model's ``cond_dim``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor, nn

from mace import _core, _validate
from mace._weights import FORMAT_VERSION, build_model, read_weights, save_weights
from mace.errors import InputError
from mace.models._ik_data import (
    CONDITIONS,
    ik_training_data,
    pose_condition,
    quaternion_matrix,
    rotation_6d,
)
from mace.models._stacked_mlp import StackedMLP

if TYPE_CHECKING:
    from mace.robots import UrdfRobot

__all__ = [
    "CONDITIONS",
    "WEIGHTS_FORMAT",
    "WEIGHTS_KIND",
    "AutoregressiveIK",
    "StackedMLP",
    "ik_training_data",
    "pose_condition",
    "quaternion_matrix",
    "rotation_6d",
]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)

#: Kind tag of the exported weight files (:meth:`AutoregressiveIK.export`, written by
#: :func:`mace._weights.save_weights`).
WEIGHTS_KIND = "autoregressive-ik"
#: Format tag of the files :meth:`AutoregressiveIK.export` writes (the shipped
#: ``panda-ik.pt`` is version 1, which :meth:`AutoregressiveIK.load` reads too).
WEIGHTS_FORMAT = f"mace-{WEIGHTS_KIND}/{FORMAT_VERSION}"

#: Batches of at least this many rows take the Rust log-likelihood (and gradient); smaller
#: ones stay in torch, whose small matrix products and autograd were as fast or faster in
#: ``benches/ik_sampler.py`` (16 rows, the box tuning's elites: about equal).
NATIVE_LOG_PROB_MIN_ROWS = 64

#: :meth:`AutoregressiveIK.nll_backward_` runs in Rust for at least this many rows; below,
#: torch's autograd was faster inside a tuning (window schedule, 2 elites a step: 5.9 s
#: against 7.2-7.8 s for the whole tuning; the gemm kernels pack each 200 × 200 weight for a
#: product with 2 columns), above it the Rust step wins (box, 16 elites: 7.2-8.2 s
#: against 8.1-8.8 s).
NATIVE_FUSED_MIN_ROWS = 8


class AutoregressiveIK(nn.Module):
    """Autoregressive Gaussian-mixture model of joint configurations given an ee target.

    Args:
        lower, upper: joint limits ``(dof,)`` (define the normalisation; finite).
        cond_dim: size of the condition (3: an end-effector position; 9 for a pose prior,
            whatever is passed, see ``condition``).
        components: mixture components per joint (the paper: 2).
        hidden, layers: MLP width and number of hidden layers (the paper: 200, 5).
        cond_center, cond_scale: the condition is fed as ``(target − center) / scale``
            (e.g. the robot's base position and its reach).
        min_std: smallest standard deviation of a component, in joint units (rad).
        mean_range: component means are ``mean_range · tanh(·)`` in normalised units, i.e.
            within ``mean_range`` × the joint range around its middle.
        condition: ``"position"`` (the target is the hand position) or ``"pose"`` (position
            and orientation; ``cond_center`` is then the base position, 3 numbers, and the
            6-D rotation is fed as is).
    """

    lower: Tensor
    upper: Tensor
    cond_center: Tensor
    cond_scale: Tensor
    target: Tensor

    def __init__(
        self,
        lower: Sequence[float] | np.ndarray | Tensor,
        upper: Sequence[float] | np.ndarray | Tensor,
        cond_dim: int = 3,
        components: int = 2,
        hidden: int = 200,
        layers: int = 5,
        cond_center: Sequence[float] | np.ndarray | Tensor | None = None,
        cond_scale: float = 1.0,
        min_std: float = 0.0025,
        mean_range: float = 1.1,
        condition: str = "position",
    ) -> None:
        super().__init__()
        condition = _validate.choice("condition", condition, tuple(CONDITIONS))
        if condition == "pose":
            cond_dim = CONDITIONS["pose"]
        lo64 = np.asarray(lower, dtype=np.float64)
        hi64 = np.asarray(upper, dtype=np.float64)
        # float32 limits rounded inwards, so that a sample clipped to them is within the
        # float64 limits too (what the arm checker compares against)
        with np.errstate(invalid="ignore"):
            lo32 = lo64.astype(np.float32)
            hi32 = hi64.astype(np.float32)
            lo32 = np.where(lo32 < lo64, np.nextafter(lo32, np.float32(np.inf)), lo32)
            hi32 = np.where(hi32 > hi64, np.nextafter(hi32, np.float32(-np.inf)), hi32)
        lo = torch.as_tensor(np.asarray(lo32, dtype=np.float32))
        hi = torch.as_tensor(np.asarray(hi32, dtype=np.float32))
        if lo.ndim != 1 or lo.numel() == 0:
            raise _validate.fail_shape("lower", "a non-empty 1-D array", lo.shape)
        if hi.shape != lo.shape:
            raise _validate.fail_shape("upper", f"shape {tuple(lo.shape)} like lower", hi.shape)
        if not bool(torch.isfinite(lo).all()):
            raise _validate.fail("lower", "finite joint limits", lo64.tolist())
        if not bool(torch.isfinite(hi).all() & (hi > lo).all()):
            raise _validate.fail("upper", "finite joint limits > lower", hi64.tolist())
        cond_dim = _validate.positive_int("cond_dim", cond_dim)
        components = _validate.positive_int("components", components)
        hidden = _validate.positive_int("hidden", hidden)
        layers = _validate.nonneg_int("layers", layers)
        cond_scale = _validate.positive_real("cond_scale", cond_scale)
        min_std = _validate.positive_real("min_std", min_std)
        mean_range = _validate.positive_real("mean_range", mean_range)
        center_dim = 3 if condition == "pose" else cond_dim
        center = (
            torch.zeros(center_dim)
            if cond_center is None
            else torch.as_tensor(np.asarray(cond_center, dtype=np.float64), dtype=torch.float32)
        )
        if center.shape != (center_dim,):
            raise _validate.fail_shape("cond_center", f"shape ({center_dim},)", center.shape)
        self.dof = int(lo.numel())
        self.cond_dim = cond_dim
        #: ``"position"`` or ``"pose"`` (see the module docstring)
        self.condition = condition
        self.components = components
        self.config: dict[str, Any] = {
            "lower": lo64.tolist(),
            "upper": hi64.tolist(),
            "cond_dim": cond_dim,
            "components": components,
            "hidden": hidden,
            "layers": layers,
            "cond_center": center.tolist(),
            "cond_scale": float(cond_scale),
            "min_std": float(min_std),
            "mean_range": float(mean_range),
        }
        if condition != "position":  # position priors keep the config of earlier releases
            self.config["condition"] = condition
        self.mean_range = float(mean_range)
        #: run sampling and the log-likelihood in the Rust core when the model is on the CPU
        #: in float32 (see the module docstring); False: always the torch implementation
        self.native = True
        self.register_buffer("min_std_u", (float(min_std) * 2 / (hi - lo)).float())
        self.register_buffer("lower", lo)
        self.register_buffer("upper", hi)
        self.register_buffer("cond_center", center)
        self.register_buffer("cond_scale", torch.tensor(float(cond_scale)))
        self.register_buffer("target", torch.zeros(cond_dim))
        #: the per-joint MLPs (joint i: the condition and joints 1..i-1 → 3K raw outputs)
        self.mlp = StackedMLP(
            [cond_dim + i for i in range(self.dof)], hidden, layers, 3 * components
        )

    @classmethod
    def for_robot(cls, robot: UrdfRobot, reach: float = 1.0, **kwargs: Any) -> AutoregressiveIK:
        """A model over ``robot``'s joints, the condition centred on its base."""
        return cls(
            robot.lower, robot.upper, cond_center=robot.base_position, cond_scale=reach, **kwargs
        )

    # ------------------------------------------------------------ conditioning

    def set_target(
        self,
        target: Sequence[float] | np.ndarray | Tensor,
        orientation: Sequence[float] | np.ndarray | Tensor | None = None,
    ) -> AutoregressiveIK:
        """Condition ``sample(n)`` / ``log_prob(x)`` on the hand position ``target`` and, for
        a pose prior, the hand ``orientation`` (an xyzw quaternion, normalised here; required
        for a pose prior, refused for a position prior); returns self.

        A position prior whose ``cond_dim`` is not 3 takes the whole raw condition as
        ``target``.

        Raises:
            InputError: a target of the wrong size or beyond float32, an orientation given
                to a position prior or missing for a pose prior, or not 4 finite numbers of
                non-zero norm.
        """
        if self.condition == "pose":
            if orientation is None:
                raise _validate.fail(
                    "orientation", "an xyzw quaternion (this prior conditions on a pose)", None
                )
            p = _validate.vector("target", target, 3)
            t64 = np.concatenate([p, rotation_6d(quaternion_matrix(orientation))])
        else:
            if orientation is not None:
                raise InputError(
                    "orientation: this prior conditions on the hand position only "
                    "(condition='position'); pass no orientation, or use a pose prior"
                )
            t64 = _validate.vector("target", target, self.cond_dim)
        if np.abs(t64).max(initial=0) > np.finfo(np.float32).max:
            raise _validate.fail(
                "target", "coordinates within float32 range (±3.4e38)", t64[:3].tolist()
            )
        t = torch.from_numpy(t64.astype(np.float32))
        self.target.copy_(t.to(self.target.device))
        return self

    @property
    def target_position(self) -> np.ndarray:
        """The hand position the model is conditioned on, ``(3,)`` (world frame)."""
        return self.target[:3].detach().cpu().numpy().astype(np.float64)

    @property
    def target_orientation(self) -> np.ndarray | None:
        """The hand orientation a pose prior is conditioned on as its rotation matrix
        ``(3, 3)`` (None for a position prior)."""
        if self.condition != "pose":
            return None
        r6 = self.target[3:9].detach().cpu().numpy().astype(np.float64)
        a, b = r6[:3], r6[3:]
        return np.stack([a, b, np.cross(a, b)], axis=1)

    def _condition(self, target: Tensor | None, n: int) -> Tensor:
        if target is None:
            c = self.target.expand(n, self.cond_dim)
        else:
            c = torch.as_tensor(target, dtype=torch.float32, device=self.lower.device)
            if c.shape == (self.cond_dim,):
                c = c.expand(n, self.cond_dim)
            if c.shape != (n, self.cond_dim):
                raise _validate.fail_shape(
                    "target", f"shape ({self.cond_dim},) or ({n}, {self.cond_dim})", c.shape
                )
        if self.condition == "pose":
            return torch.cat([(c[:, :3] - self.cond_center) / self.cond_scale, c[:, 3:]], dim=1)
        return (c - self.cond_center) / self.cond_scale

    def net_output(self, i: int, inp: Tensor) -> Tensor:
        """Raw outputs ``(n, 3K)`` (logits, mean and std pre-activations) of joint ``i``'s
        MLP for inputs ``(n, cond_dim + i)`` (normalised condition, normalised joints)."""
        return self.mlp.forward_one(i, inp)

    def _activate(self, out: Tensor, min_std: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        k = self.components
        logits, a, b = out[..., :k], out[..., k : 2 * k], out[..., 2 * k :]
        mu = self.mean_range * torch.tanh(a)
        std = min_std + nn.functional.softplus(b)
        return torch.log_softmax(logits, dim=-1), mu, std

    def _mixture(self, i: int, inp: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """log-weights, means and stds ``(n, K)`` of joint ``i`` (normalised units)."""
        return self._activate(self.net_output(i, inp), self.min_std_u[i])

    def _normalise(self, q: Tensor) -> Tensor:
        return 2 * (q - self.lower) / (self.upper - self.lower) - 1

    def _log_jacobian(self) -> Tensor:
        return torch.log(2 / (self.upper - self.lower)).sum()

    # ------------------------------------------------------------ the Model protocol

    def log_prob(self, x: Tensor, target: Tensor | None = None) -> Tensor:
        """Exact ``log p(q | target)`` of configurations ``x`` ``(n, dof)`` → ``(n,)``."""
        u, cond = self._inputs(x, target)
        n, d = u.shape
        native = n >= NATIVE_LOG_PROB_MIN_ROWS and self._native_ok()
        if native and not (u.requires_grad or cond.requires_grad):
            params = (*self.mlp.weights, *self.mlp.biases)
            lp = _NativeLogProb.apply(self, u.contiguous(), cond.contiguous(), *params)
            return lp + self._log_jacobian()
        # all nets at once: net i sees the condition and u_1..u_{i-1} (later joints zeroed)
        mask = torch.tril(torch.ones(d, d - 1, device=x.device), diagonal=-1)  # (J, J-1)
        prev = u[None, :, : d - 1] * mask[:, None, :]  # (J, n, J-1)
        inp = torch.cat([cond[None].expand(d, n, self.cond_dim), prev], dim=2)
        logw, mu, std = self._activate(self.mlp.forward_all(inp), self.min_std_u[:, None, None])
        z = (u.T[:, :, None] - mu) / std  # (J, n, K)
        comp = logw - 0.5 * z * z - torch.log(std) - _HALF_LOG_2PI
        return torch.logsumexp(comp, dim=2).sum(dim=0) + self._log_jacobian()

    def nll_backward_(self, x: Tensor, target: Tensor | None = None) -> Tensor:
        """``loss = −mean log p(x | target)``: sets the ``.grad`` of every parameter to
        ∂loss/∂θ (overwritten, not accumulated) and returns ``loss`` (detached, 0-d) — what
        ``zero_grad()`` then ``loss.backward()`` gives. :func:`mace.tune` calls it for its
        gradient steps (the optional fused step of the :class:`mace.Model` protocol). On the
        CPU in float32 it is one Rust call that writes straight into the existing ``.grad``
        buffers: no autograd graph, and no fresh 4.6 MB of gradient tensors every step for
        the allocator to fault in; elsewhere torch's autograd does it."""
        u, cond = self._inputs(x, target)
        params = list(self.parameters())
        n = u.shape[0]
        native = n >= NATIVE_FUSED_MIN_ROWS and self._native_ok()
        if not native or not all(p.requires_grad for p in params):
            for p in params:
                p.grad = None
            loss = -self.log_prob(x, target).mean()
            loss.backward()
            return loss.detach()
        u, cond = u.detach().contiguous(), cond.detach().contiguous()
        for p in params:
            if p.grad is None or p.grad.shape != p.shape or not p.grad.is_contiguous():
                p.grad = torch.empty_like(p, memory_format=torch.contiguous_format)
        g = np.full(n, -1.0 / n, dtype=np.float32)
        lp = _core.ar_mixture_log_prob_grad(
            self._native_args(),
            cond.numpy(),
            u.numpy(),
            g,
            [w.grad.numpy() for w in self.mlp.weights],  # type: ignore[union-attr]
            [b.grad.numpy() for b in self.mlp.biases],  # type: ignore[union-attr]
        )
        return -(torch.from_numpy(lp).mean() + self._log_jacobian())

    def _inputs(self, x: Tensor, target: Tensor | None) -> tuple[Tensor, Tensor]:
        """Normalised joints ``u`` and condition ``(n, cond_dim)`` of configurations ``x``
        ``(n, dof)`` (checked; moved to the model's device in float32)."""
        if not isinstance(x, Tensor):
            raise _validate.fail("x", f"a tensor of shape (n, {self.dof})", type(x))
        if x.ndim != 2 or x.shape[1] != self.dof:
            raise _validate.fail_shape("x", f"shape (n, {self.dof})", x.shape)
        x = x.to(device=self.lower.device, dtype=torch.float32)
        return self._normalise(x), self._condition(target, x.shape[0])

    def _native_ok(self) -> bool:
        """Whether the Rust kernels apply: CPU float32 contiguous weights, ``native`` set."""
        if not self.native or self.lower.device.type != "cpu":
            return False
        return all(
            p.dtype == torch.float32 and p.device.type == "cpu" and p.is_contiguous()
            for p in self.mlp.parameters()
        )

    def _native_args(self) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, float, int]:
        """The arguments the ``_core.ar_mixture_*`` kernels share (zero-copy views)."""
        return (
            [w.detach().numpy() for w in self.mlp.weights],
            [b.detach().numpy() for b in self.mlp.biases],
            self.min_std_u.numpy(),
            self.mean_range,
            self.components,
        )

    def sample(
        self, n: int, target: Tensor | None = None, generator: torch.Generator | None = None
    ) -> Tensor:
        """``n`` configurations ``(n, dof)`` drawn from ``p(q | target)``, clipped to the
        joint limits (see the module docstring)."""
        n = _validate.nonneg_int("n", n)
        with torch.no_grad():
            return self._sample(n, target, generator)

    def _sample(self, n: int, target: Tensor | None, generator: torch.Generator | None) -> Tensor:
        cond = self._condition(target, n)
        dev = cond.device
        # all the random numbers at once: a uniform per joint for the component, a normal
        # per joint for the offset
        pick = torch.rand((n, self.dof), device=dev, generator=generator)
        eps = torch.randn((n, self.dof), device=dev, generator=generator)
        return self._sample_with(n, target, cond, pick, eps)

    @property
    def noise_dim(self) -> int:
        """Standard-normal coordinates per sample (the optional noise protocol of
        :class:`mace.Model`): per joint one that picks the mixture component through Φ and
        one for the offset within it, ``2 · dof``."""
        return 2 * self.dof

    def sample_from_noise(self, eps: Tensor, target: Tensor | None = None) -> Tensor:
        """The configurations ``(n, dof)`` that standard-normal noise ``eps`` ``(n, 2·dof)``
        maps to: joint ``i``'s component is the first whose cumulative weight exceeds
        ``Φ(eps[:, i])``, its value ``μ + σ · eps[:, dof + i]`` (normalised units, clipped),
        joint by joint. ``sample(n)`` is this map applied to fresh noise."""
        if not isinstance(eps, Tensor) or eps.ndim != 2 or eps.shape[1] != self.noise_dim:
            raise _validate.fail_shape(
                "eps", f"a tensor of shape (n, {self.noise_dim})", getattr(eps, "shape", ())
            )
        n = eps.shape[0]
        with torch.no_grad():
            cond = self._condition(target, n)
            e = eps.detach().to(cond.device, cond.dtype)
            pick = torch.special.ndtr(e[:, : self.dof]).contiguous()
            return self._sample_with(n, target, cond, pick, e[:, self.dof :].contiguous())

    def _sample_with(
        self, n: int, target: Tensor | None, cond: Tensor, pick: Tensor, eps: Tensor
    ) -> Tensor:
        # with one target for all samples the first joint's net sees the same input in every
        # row: evaluate it once
        shared = n > 1 and (target is None or torch.as_tensor(target).ndim == 1)
        if self._native_ok() and n > 0:
            c = cond[0] if shared else cond
            u_np = _core.ar_mixture_sample(
                self._native_args(), c.contiguous().numpy(), pick.numpy(), eps.numpy()
            )
            u = torch.from_numpy(u_np)
        else:
            u = self._sample_torch(n, cond, pick, eps, shared)
        q = self.lower + (u + 1) * (self.upper - self.lower) / 2
        return torch.minimum(torch.maximum(q, self.lower), self.upper)

    def _sample_torch(
        self, n: int, cond: Tensor, pick: Tensor, eps: Tensor, shared: bool
    ) -> Tensor:
        """Normalised joints ``(n, dof)`` for the random numbers ``pick``, ``eps`` (torch)."""
        u = torch.empty((n, self.dof), device=cond.device, dtype=cond.dtype)
        inp = torch.empty((n, self.cond_dim + self.dof), device=cond.device, dtype=cond.dtype)
        inp[:, : self.cond_dim] = cond
        nets = self.mlp.inference_nets()
        scratch = cond.new_empty((2, n, nets[0][0][0].shape[1]))
        for i in range(self.dof):
            rows = 1 if (i == 0 and shared) else n
            out = self.mlp.forward_into(nets[i], inp[:rows, : self.cond_dim + i], scratch)
            logw, mu, std = (t.expand(n, -1) for t in self._activate(out, self.min_std_u[i]))
            # inverse-CDF pick of the component: k = #{cumulative weights below the uniform}
            cdf = torch.cumsum(logw.exp(), dim=1)[:, :-1]
            k = (pick[:, i : i + 1] > cdf).sum(dim=1, keepdim=True)
            ui = (mu.gather(1, k) + std.gather(1, k) * eps[:, i : i + 1]).clamp_(-1.0, 1.0)
            u[:, i : i + 1] = ui
            inp[:, self.cond_dim + i : self.cond_dim + i + 1] = ui
        return u

    def tunable_parameters(self) -> list[nn.Parameter]:
        """All the weights (the model's log-likelihood is exact)."""
        return list(self.parameters())

    # ------------------------------------------------------------ weights

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> AutoregressiveIK:
        """A fresh (untrained) model from :attr:`config`."""
        return cls(**config)

    def export(
        self,
        path: str | Path,
        metadata: dict[str, Any] | None = None,
        *,
        int8: bool = False,
    ) -> Path:
        """Write compact weights plus the config (format ``mace-autoregressive-ik/2``, see
        :mod:`mace._weights`); read back with :meth:`load`. Returns the path.

        Float16 by default: the stacked per-joint weights are 3-D, which ``int8`` (a flag of
        :func:`~mace._weights.save_weights`, for 2-D matrices) would not touch anyway.
        """
        return save_weights(path, WEIGHTS_KIND, self.config, self.state_dict(), metadata, int8=int8)

    @classmethod
    def load(cls, path: str | Path, map_location: str | torch.device = "cpu") -> AutoregressiveIK:
        """A model from a file written by :meth:`export` (or an earlier release's
        ``mace-autoregressive-ik/1`` file, like the shipped prior's), weights back in float32;
        the ``metadata`` attribute is the file's metadata (with ``format`` and
        ``mace_version``)."""
        config, state, metadata = read_weights(path, WEIGHTS_KIND, map_location)
        # the buffers that derive from the config are recomputed in float32, not read back
        derived = frozenset({"lower", "upper", "cond_center", "cond_scale", "min_std_u"})
        m = build_model(cls, config, state, path, ignore=derived)
        m.metadata = metadata
        return m

    # ------------------------------------------------------------ training

    def fit(
        self,
        q: Tensor | np.ndarray,
        targets: Tensor | np.ndarray,
        steps: int,
        batch_size: int = 1024,
        lr: float = 1e-3,
        seed: int = 0,
    ) -> list[float]:
        """Maximum-likelihood training on pairs ``(q (N, dof), targets (N, cond_dim))``
        with Adam; returns the loss (mean negative log-likelihood) of every step."""
        qt = torch.as_tensor(q, dtype=torch.float32, device=self.lower.device)
        tt = torch.as_tensor(targets, dtype=torch.float32, device=self.lower.device)
        if qt.ndim != 2 or qt.shape[1] != self.dof:
            raise _validate.fail_shape("q", f"shape (N, {self.dof})", qt.shape)
        if tt.shape != (qt.shape[0], self.cond_dim):
            raise _validate.fail_shape(
                "targets", f"shape ({qt.shape[0]}, {self.cond_dim})", tt.shape
            )
        gen = torch.Generator(device="cpu").manual_seed(seed)
        opt = torch.optim.Adam(self.parameters(), lr=lr)
        losses = []
        for _ in range(int(steps)):
            idx = torch.randint(0, qt.shape[0], (min(batch_size, qt.shape[0]),), generator=gen)
            idx = idx.to(qt.device)
            loss = -self.log_prob(qt[idx], tt[idx]).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        return losses


class _NativeLogProb(torch.autograd.Function):
    """The mixture log-likelihood (no Jacobian) of normalised joints in the Rust core, with
    the gradient with respect to every weight. When a gradient may be needed the forward
    pass keeps its activations (``_core.ArMixtureTape``, what autograd would keep) for the
    backward; the weights are saved so that torch's version check catches in-place edits in
    between. No gradient flows to the joints or the condition (the caller checks that none
    is needed)."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, model: AutoregressiveIK, u: Tensor, cond: Tensor, *params: Tensor
    ) -> Tensor:
        ctx.model = model
        args = model._native_args()
        if any(ctx.needs_input_grad[3:]):  # a weight needs its gradient
            lp, ctx.tape = _core.ar_mixture_log_prob_tape(args, cond.numpy(), u.numpy())
            ctx.save_for_backward(u, *params)
        else:
            lp = _core.ar_mixture_log_prob(args, cond.numpy(), u.numpy())
        return torch.from_numpy(lp)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        u, *params = ctx.saved_tensors
        g = grad.to(torch.float32).contiguous().numpy()
        grads = [torch.empty_like(p, memory_format=torch.contiguous_format) for p in params]
        half = len(grads) // 2
        _core.ar_mixture_backward(
            ctx.model._native_args(),
            ctx.tape,
            u.numpy(),
            g,
            [a.numpy() for a in grads[:half]],
            [a.numpy() for a in grads[half:]],
        )
        ctx.tape = None  # the activations are freed once used
        return (None, None, None, *grads)

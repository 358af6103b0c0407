"""Shipped pre-trained priors: ``mace.priors.load(name)``.

Weights live in ``mace/priors/weights/`` inside the package. Each call returns a fresh model
(the file is read once per process and cached), so tuning one never changes another.

=========  ===================================================================================
name       model
=========  ===================================================================================
boxes      :class:`mace.models.LatentPriorVAE` over the point-cloud VAE trained on 10K
           procedural boxes (completion domain); reproduce with ``mace train boxes``.
airplanes  :class:`mace.models.LatentPriorVAE` over the point-cloud VAE trained on 4000
           procedural airplanes (grasping domain, σ_z = 0.2); ``mace train airplanes``.
airplanes-cvae
           :class:`mace.models.ContactCVAE`, the grasping domain's baseline, conditioned on
           the default finger layout's contacts (frozen); ``mace train airplanes-cvae``.
panda-ik   :class:`IKPrior`: the Panda's :class:`mace.models.AutoregressiveIK` trained on
           collision-free ``(q, ee(q))`` pairs (inverse-kinematics domain);
           ``load("panda-ik").given(target)`` is the tunable model for one target (base at
           ``(−0.6, 0, 0)``, the scenes', unless ``base_position=`` says otherwise);
           reproduce with ``mace train panda-ik``.
=========  ===================================================================================

Other modules register further priors with :func:`register`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mace.errors import InputError

#: Folder of the shipped weight files.
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"

_LOADERS: dict[str, Callable[..., Any]] = {}
#: Registered priors whose weights this release does not ship yet.
_UNSHIPPED: frozenset[str] = frozenset()


def register(name: str, loader: Callable[..., Any]) -> None:
    """Make ``load(name, **kwargs)`` call ``loader(**kwargs)``."""
    _LOADERS[name] = loader


def available() -> list[str]:
    """Names accepted by :func:`load`."""
    return sorted(_LOADERS)


def load(name: str, **kwargs: Any) -> Any:
    """A fresh copy of the shipped prior ``name`` (keyword arguments go to its loader).

    ``load("boxes" | "airplanes", proxy="latent" | "encoder")`` →
    :class:`mace.models.LatentPriorVAE` (frozen VAE, tunable latent prior starting at
    N(0, σ_z²)); ``load("airplanes-cvae")`` → the frozen :class:`mace.models.ContactCVAE`;
    ``load("panda-ik", base_position=(−0.6, 0, 0))`` → :class:`IKPrior` (``.given(target)``).
    """
    try:
        loader = _LOADERS[name]
    except KeyError:
        raise InputError(f"unknown prior {name!r}; available: {available()}") from None
    return loader(**kwargs)


@functools.cache
def _read_file(filename: str, kind: str) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    from mace._weights import read_weights

    path = WEIGHTS_DIR / filename
    if not path.exists():
        name = Path(filename).stem
        raise FileNotFoundError(
            f"{path} is missing: reinstall mace, or train the weights with `mace train {name} "
            f"--export {path}`"
            + (" (not shipped yet: see docs/grasping.md)" if name in _UNSHIPPED else "")
        )
    return read_weights(path, kind)


def load_vae(filename: str) -> Any:
    """The frozen :class:`mace.models.PointCloudVAE` stored in ``weights/filename``."""
    from mace.models.vae import WEIGHTS_KIND, PointCloudVAE

    config, state, metadata = _read_file(filename, WEIGHTS_KIND)
    vae = PointCloudVAE.from_config(config)
    vae.load_state_dict(state)
    vae.metadata = dict(metadata)
    vae.requires_grad_(False)
    return vae.eval()


def _load_boxes(proxy: str = "latent", sigma: float | None = None) -> Any:
    from mace.models.vae import LatentPriorVAE

    return LatentPriorVAE(load_vae("boxes.pt"), proxy=proxy, sigma=sigma)  # type: ignore[arg-type]


def _load_airplanes(proxy: str = "latent", sigma: float | None = None) -> Any:
    from mace.models.vae import LatentPriorVAE

    return LatentPriorVAE(load_vae("airplanes.pt"), proxy=proxy, sigma=sigma)  # type: ignore[arg-type]


def _load_airplanes_cvae() -> Any:
    from mace.models.cvae import WEIGHTS_KIND, ContactCVAE

    config, state, metadata = _read_file("airplanes-cvae.pt", WEIGHTS_KIND)
    model = ContactCVAE.from_config(config)
    model.load_state_dict(state)
    model.metadata = dict(metadata)
    model.requires_grad_(False)
    return model.eval()


register("boxes", _load_boxes)
register("airplanes", _load_airplanes)
register("airplanes-cvae", _load_airplanes_cvae)


#: Kind tag of the autoregressive IK weights (format ``mace-autoregressive-ik/<version>``).
IK_KIND = "autoregressive-ik"


class IKPrior:
    """The shipped inverse-kinematics prior: :meth:`given` makes the tunable model for one
    end-effector target.

    The weights were trained with the robot's base at the origin and condition on
    ``target − base``, so they serve a base anywhere (no rotation).

    Args:
        filename: the weights file in :data:`WEIGHTS_DIR`.
        base_position: world position of the robot's base the targets refer to (default
            ``(−0.6, 0, 0)``: where :mod:`mace.tasks.scenes` place the Panda).
    """

    def __init__(
        self, filename: str = "panda-ik.pt", base_position: Any = (-0.6, 0.0, 0.0)
    ) -> None:
        import numpy as np

        base = np.asarray(base_position, dtype=np.float64)
        if base.shape != (3,) or not np.all(np.isfinite(base)):
            raise InputError(f"base_position: expected 3 finite numbers, got {base_position!r}")
        self.base_position = tuple(float(v) for v in base)
        self.filename = filename
        config, _, metadata = _read_file(filename, IK_KIND)
        self.config = dict(config)
        self.metadata = dict(metadata)

    def model(self) -> Any:
        """A fresh :class:`~mace.models.AutoregressiveIK` with the shipped weights (float32,
        all tunable), its condition centred on :attr:`base_position`, target unset (zeros)."""
        from mace.models.autoregressive import AutoregressiveIK

        config, state, metadata = _read_file(self.filename, IK_KIND)
        trained_center = config.get("cond_center", [0.0, 0.0, 0.0])
        center = [b + c for b, c in zip(self.base_position, trained_center, strict=True)]
        m = AutoregressiveIK.from_config(dict(config, cond_center=center))
        skip = {"lower", "upper", "cond_center", "cond_scale", "min_std_u", "target"}
        weights = {k: v.float() for k, v in state.items() if k not in skip}
        res = m.load_state_dict(weights, strict=False)
        if res.unexpected_keys or set(res.missing_keys) - skip:
            raise InputError(f"{self.filename} does not match its config")
        m.metadata = dict(metadata)
        return m

    def given(self, target: Any) -> Any:
        """A fresh tunable :class:`~mace.models.AutoregressiveIK` conditioned on
        ``target`` ``(3,)`` (world frame, m): ``sample(n)`` draws configurations for it."""
        return self.model().set_target(target)

    def __repr__(self) -> str:
        return f"IKPrior({self.filename!r}, base_position={self.base_position})"


def _load_panda_ik(base_position: Any = (-0.6, 0.0, 0.0)) -> IKPrior:
    return IKPrior("panda-ik.pt", base_position=base_position)


register("panda-ik", _load_panda_ik)

__all__ = ["WEIGHTS_DIR", "IKPrior", "available", "load", "load_vae", "register"]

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
    N(0, σ_z²)); ``load("airplanes-cvae")`` → the frozen :class:`mace.models.ContactCVAE`.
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
        raise FileNotFoundError(
            f"{path} is missing; it ships with mace — reinstall, or rebuild it with `mace train`"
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

__all__ = ["WEIGHTS_DIR", "available", "load", "load_vae", "register"]

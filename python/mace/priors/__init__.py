"""Shipped pre-trained priors: ``mace.priors.load(name)``.

Weights live in ``mace/priors/weights/`` inside the package. Each call returns a fresh model
(the file is read once per process and cached), so tuning one never changes another.

=========  ===================================================================================
name       model
=========  ===================================================================================
boxes      :class:`mace.models.LatentPriorVAE` over the point-cloud VAE trained on 10K
           procedural boxes (completion domain); reproduce with ``mace train boxes``.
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

    ``load("boxes", proxy="latent" | "encoder")`` → :class:`mace.models.LatentPriorVAE`
    (frozen VAE, tunable latent prior starting at N(0, σ_z²)).
    """
    try:
        loader = _LOADERS[name]
    except KeyError:
        raise InputError(f"unknown prior {name!r}; available: {available()}") from None
    return loader(**kwargs)


@functools.cache
def _read_vae_file(filename: str) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    import torch

    path = WEIGHTS_DIR / filename
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing; it ships with mace — reinstall, or rebuild it with `mace train`"
        )
    payload = torch.load(path, map_location="cpu", weights_only=True)
    from mace.models.vae import WEIGHTS_FORMAT

    if not isinstance(payload, dict) or payload.get("format") != WEIGHTS_FORMAT:
        raise InputError(f"{path} is not a mace point-cloud VAE weights file")
    return payload["config"], payload["state_dict"], payload.get("metadata", {})


def load_vae(filename: str) -> Any:
    """The frozen :class:`mace.models.PointCloudVAE` stored in ``weights/filename``."""
    from mace.models.vae import WEIGHTS_FORMAT, PointCloudVAE

    config, state, metadata = _read_vae_file(filename)
    vae = PointCloudVAE.from_config(config)
    vae.load_state_dict({k: v.float() for k, v in state.items()})
    vae.metadata = dict(metadata, format=WEIGHTS_FORMAT)
    vae.requires_grad_(False)
    return vae.eval()


def _load_boxes(proxy: str = "latent", sigma: float | None = None) -> Any:
    from mace.models.vae import LatentPriorVAE

    return LatentPriorVAE(load_vae("boxes.pt"), proxy=proxy, sigma=sigma)  # type: ignore[arg-type]


register("boxes", _load_boxes)

__all__ = ["WEIGHTS_DIR", "available", "load", "load_vae", "register"]

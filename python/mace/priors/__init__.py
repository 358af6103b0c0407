"""Shipped pre-trained priors: ``mace.priors.load(name)`` always returns a :class:`mace.Model`.

Weights live in ``mace/priors/weights/`` inside the package. Each call returns a fresh model
(the file is read once per process and cached), so tuning one never changes another.

=========  ===================================================================================
name       model
=========  ===================================================================================
boxes      :class:`mace.models.LatentPriorVAE` over the point-cloud VAE trained on 10K
           procedural boxes (completion domain); reproduce with ``mace train boxes``.
airplanes  :class:`mace.models.LatentPriorVAE` over the point-cloud VAE trained on 4000
           procedural airplanes (grasping domain, σ_z = 0.2); ``mace train airplanes``.
panda-ik   :class:`mace.models.AutoregressiveIK`, the Panda's inverse-kinematics prior trained
           on collision-free ``(q, ee(q))`` pairs (reach domain). It is conditional: pass the
           end-effector target at load time, ``load("panda-ik", target=(x, y, z))``, or later
           through its one documented method ``model.set_target(target)``. The base is at
           ``mace.robots.BASE_POSITION`` (the scenes') unless ``base_position=`` says
           otherwise; reproduce with ``mace train panda-ik``.
=========  ===================================================================================

Baselines that are not tunable priors (the grasping domain's CVAE) load from
:func:`mace.baselines.load`. Other modules register further priors with :func:`register`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mace.errors import FormatError, InputError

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
    """A fresh copy of the shipped prior ``name``, a :class:`mace.Model` (keyword arguments
    go to its loader).

    ``load("boxes" | "airplanes", proxy="latent" | "encoder")`` →
    :class:`mace.models.LatentPriorVAE` (frozen VAE, tunable latent prior starting at
    N(0, σ_z²)); ``load("panda-ik", target=(x, y, z), base_position=None)`` →
    :class:`mace.models.AutoregressiveIK` conditioned on ``target`` (see :func:`load_ik`).
    """
    if not isinstance(name, str):
        raise InputError(f"name: expected one of {available()}, got {name!r}")
    try:
        loader = _LOADERS[name]
    except KeyError:
        hint = " (the CVAE baseline: mace.baselines.load)" if name.endswith("-cvae") else ""
        raise InputError(f"name: expected one of {available()}, got {name!r}{hint}") from None
    return loader(**kwargs)


@functools.cache
def read_file(filename: str, kind: str) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``(config, state, metadata)`` of the shipped weights file ``filename`` of ``kind``
    (read once per process; callers must not modify what it returns)."""
    from mace import _files
    from mace._weights import read_weights

    if not _files.is_plain_name(filename):
        raise InputError(f"filename: expected a file name in {WEIGHTS_DIR}, got {filename!r}")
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
    from mace._weights import build_model
    from mace.models.vae import WEIGHTS_KIND, PointCloudVAE

    config, state, metadata = read_file(filename, WEIGHTS_KIND)
    vae = build_model(PointCloudVAE, config, state, WEIGHTS_DIR / filename)
    vae.metadata = dict(metadata)
    vae.requires_grad_(False)
    return vae.eval()


def _load_boxes(proxy: str = "latent", sigma: float | None = None) -> Any:
    from mace.models.vae import LatentPriorVAE

    return LatentPriorVAE(load_vae("boxes.pt"), proxy=proxy, sigma=sigma)  # type: ignore[arg-type]


def _load_airplanes(proxy: str = "latent", sigma: float | None = None) -> Any:
    from mace.models.vae import LatentPriorVAE

    return LatentPriorVAE(load_vae("airplanes.pt"), proxy=proxy, sigma=sigma)  # type: ignore[arg-type]


register("boxes", _load_boxes)
register("airplanes", _load_airplanes)


#: Kind tag of the autoregressive IK weights (format ``mace-autoregressive-ik/<version>``).
IK_KIND = "autoregressive-ik"


def load_ik(filename: str = "panda-ik.pt", *, target: Any = None, base_position: Any = None) -> Any:
    """A fresh tunable :class:`~mace.models.AutoregressiveIK` with the weights in
    ``weights/filename`` (float32, all weights tunable).

    The weights were trained with the robot's base at the origin and condition on
    ``target − base``, so they serve a base anywhere (no rotation): the condition is centred
    on ``base_position`` (default :data:`mace.robots.BASE_POSITION`). ``target`` ``(3,)``
    (world frame, m) conditions the model; without it, call ``model.set_target(target)``
    before sampling (until then the target is the origin)."""
    from mace import _validate as v
    from mace._weights import build_model
    from mace.models.autoregressive import AutoregressiveIK
    from mace.robots import BASE_POSITION

    base = v.vector("base_position", BASE_POSITION if base_position is None else base_position)
    config, state, metadata = read_file(filename, IK_KIND)
    path = WEIGHTS_DIR / filename
    trained_center = config.get("cond_center", [0.0, 0.0, 0.0])
    if not (
        isinstance(trained_center, list)
        and len(trained_center) == len(base)
        and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in trained_center)
    ):
        raise FormatError(
            f"{path}: config.cond_center: expected {len(base)} numbers, got {trained_center!r:.80}",
            path=str(path),
        )
    center = [float(b + c) for b, c in zip(base, trained_center, strict=True)]
    skip = frozenset({"lower", "upper", "cond_center", "cond_scale", "min_std_u", "target"})
    m = build_model(AutoregressiveIK, dict(config, cond_center=center), state, path, ignore=skip)
    m.metadata = dict(metadata, base_position=tuple(float(b) for b in base))
    if target is not None:
        m.set_target(v.vector("target", target))
    return m


def _load_panda_ik(target: Any = None, base_position: Any = None) -> Any:
    return load_ik("panda-ik.pt", target=target, base_position=base_position)


register("panda-ik", _load_panda_ik)

__all__ = [
    "IK_KIND",
    "WEIGHTS_DIR",
    "available",
    "load",
    "load_ik",
    "load_vae",
    "read_file",
    "register",
]

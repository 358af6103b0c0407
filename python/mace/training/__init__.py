"""Training of mace's priors: one trainer per model family, over one loop.

=================================  ==========================================================
module                             what is in it
=================================  ==========================================================
:mod:`mace.training.loop`          the one loop: :class:`RunState` (checkpoint, resume),
                                   :func:`run_loop` (progress, SIGTERM / Ctrl-C), :func:`finish`
:mod:`mace.training.vae`           the point-cloud VAE and contact-CVAE trainer:
                                   :class:`TrainConfig`, :func:`train_vae`
:mod:`mace.training.ik`            the inverse-kinematics prior trainer of any serial arm:
                                   :class:`IKTrainConfig`, :func:`train_ik`
:mod:`mace.training.shapes`        a VAE from a folder of meshes (``mace train shapes``):
                                   :class:`ShapesConfig`, :func:`train_shapes`
:mod:`mace.training.registry`      the families (:data:`FAMILIES`) and the ``mace train``
                                   commands over them (:class:`Trainer`, :func:`commands`)
=================================  ==========================================================

The VAE trainer's names are here too (``from mace.training import TrainConfig, train_vae``,
as before the package), and the other modules' public names are read from here on first use
(``mace.training.train_ik``). ``mace.training`` still acts as the VAE trainer's module it
was: every name of :mod:`mace.training.vae` reads from here, and setting one here (a
monkeypatch of ``mace.training.rotate_z``) sets it there too. The shipped priors' settings
live with their domains: ``mace.domains.completion.train.BOXES``,
``mace.domains.grasp.train.AIRPLANES`` and ``AIRPLANES_CVAE``,
``mace.domains.reach.train.PANDA_IK``, ``PANDA_POSE`` and ``ANY_ARM``.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

from mace.training import vae as _vae
from mace.training.vae import *  # noqa: F403  (the VAE trainer's names, as before the package)

__all__ = list(_vae.__all__)

#: The modules whose public names (``__all__``) are read from here on first use.
_LAZY = ("loop", "ik", "shapes", "registry")

#: The package's submodules (their names are never forwarded to the VAE trainer's module).
_SUBMODULES = frozenset({"ik", "loop", "registry", "shapes", "vae"})


def _forwarded(name: str) -> bool:
    return not name.startswith("__") and name not in _SUBMODULES and hasattr(_vae, name)


def __getattr__(name: str) -> Any:
    if _forwarded(name):  # the VAE trainer's other names (mace.training was its module)
        return getattr(_vae, name)
    if not name.startswith("__"):
        for stem in _LAZY:  # the other modules' names (mace.training.train_ik)
            module = importlib.import_module(f"mace.training.{stem}")
            if name in module.__all__:
                value = getattr(module, name)
                globals()[name] = value
                return value
    raise AttributeError(f"module 'mace.training' has no attribute {name!r}")


def __dir__() -> list[str]:
    lazy = [n for s in _LAZY for n in importlib.import_module(f"mace.training.{s}").__all__]
    return sorted({*globals(), *lazy})


class _Package(types.ModuleType):
    """``mace.training``: setting a name of the VAE trainer's module here sets it there too,
    so that ``train_vae`` sees it, as when ``mace.training`` was that module."""

    def __setattr__(self, name: str, value: Any) -> None:
        if _forwarded(name):
            setattr(_vae, name, value)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

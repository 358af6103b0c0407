"""The trainers of mace, one per model family, and the ``mace train`` commands over them.

=========  ==================================  ======================  ==================
family     what it trains                      config                  train
=========  ==================================  ======================  ==================
vae        a point-cloud VAE, or the CVAE      :class:`TrainConfig`    :func:`train_vae`
ik         an arm's autoregressive IK prior    :class:`IKTrainConfig`  :func:`train_ik`
shapes     a point-cloud VAE from a folder     :class:`ShapesConfig`   :func:`train_shapes`
=========  ==================================  ======================  ==================

All three run on the one loop of :mod:`mace.training.loop`. A ``mace train <name>`` command is
a :class:`Trainer`: a family's trainer with settings — a domain's shipped prior (its recipe
lives with the domain: ``mace.domains.<domain>.train.TRAINERS``) or the library's own
``shapes`` (:data:`TRAINERS`). :func:`commands` gathers them, each checked against its family;
the command line builds its sub-commands and their options from them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from mace import _validate
from mace.training import shapes as _shapes
from mace.training.ik import IKTrainConfig, ik_summary, train_ik
from mace.training.shapes import SHAPES, ShapesConfig, shapes_summary, train_shapes
from mace.training.vae import TrainConfig, train_vae, vae_summary

__all__ = [
    "FAMILIES",
    "TRAINERS",
    "Family",
    "Trainer",
    "commands",
    "family",
    "family_of",
    "overview",
]


@dataclass(frozen=True)
class Family:
    """A trainer of one model family.

    Attributes:
        name: its name (``"vae"``, ``"ik"``, ``"shapes"``).
        config: its settings' class (a dataclass with ``validate()``).
        train: ``train(config, out_dir, resume=..., progress=..., log=...) -> result``.
        summary: the closing line about a result (iterations, time, final loss, held-out
            figure).
        description: what it trains, one line.
    """

    name: str
    config: type
    train: Callable[..., Any]
    summary: Callable[[Any], str]
    description: str


#: The trainers, by family name.
FAMILIES: dict[str, Family] = {
    f.name: f
    for f in (
        Family(
            "vae",
            TrainConfig,
            train_vae,
            vae_summary,
            "a point-cloud VAE prior (or the contact CVAE baseline) on generated clouds",
        ),
        Family(
            "ik",
            IKTrainConfig,
            train_ik,
            ik_summary,
            "an autoregressive inverse-kinematics prior of a serial arm (the Panda or a URDF)",
        ),
        Family(
            "shapes",
            ShapesConfig,
            train_shapes,
            shapes_summary,
            "a point-cloud VAE prior on a folder of meshes or point clouds",
        ),
    )
}


def family(name: str) -> Family:
    """The trainer of family ``name``."""
    if name not in FAMILIES:
        raise _validate.fail("family", f"one of {', '.join(map(repr, FAMILIES))}", name)
    return FAMILIES[name]


def family_of(config: Any) -> Family:
    """The family whose settings ``config`` is (its class exactly, else a subclass)."""
    for f in FAMILIES.values():
        if type(config) is f.config:
            return f
    for f in FAMILIES.values():
        if isinstance(config, f.config):
            return f
    raise _validate.fail("config", "the settings of a mace.training family", type(config).__name__)


@dataclass(frozen=True)
class Trainer:
    """A ``mace train <name>`` command: a family's trainer with settings (a shipped prior's,
    or defaults), and how to train it.

    Attributes:
        name: the prior's name (and of its weights file, ``<name>.pt``).
        help, description: the CLI's short (one line) and long help.
        config: the settings (a dataclass instance of a family's config class; every int /
            float / str / bool field becomes a ``--field-name`` option).
        train: ``train(config, out_dir, resume=..., progress=...) -> result``.
        summary: one line about the result (iterations, time, final loss, held-out figure).
    """

    name: str
    help: str
    description: str
    config: Any
    train: Callable[..., Any]
    summary: Callable[[Any], str]
    #: Options where 0 on the command line means None (e.g. "all points").
    zero_is_none: tuple[str, ...] = ()

    @property
    def family(self) -> Family:
        """The family of its settings (:func:`family_of`)."""
        return family_of(self.config)


#: The library's own command: ``mace train shapes``, a prior from the user's folder.
TRAINERS: dict[str, Trainer] = {
    "shapes": Trainer(
        name="shapes",
        help=_shapes.HELP,
        description=_shapes.DESCRIPTION,
        config=SHAPES,
        train=train_shapes,
        summary=shapes_summary,
        zero_is_none=("encoder_points",),
    )
}


def commands(*groups: Mapping[str, Trainer]) -> dict[str, Trainer]:
    """The ``mace train`` commands of ``groups`` (each ``{name: Trainer}``, e.g. a domain's
    ``TRAINERS``), in order; each is checked to be a :class:`Trainer` under its own name,
    of a known family, and no name may come twice."""
    out: dict[str, Trainer] = {}
    for group in groups:
        for name, t in group.items():
            if not isinstance(t, Trainer) or t.name != name:
                raise _validate.fail(f"trainer {name!r}", "a Trainer of that name", t)
            if name in out:
                raise _validate.fail("trainer", "a name no other trainer has", name)
            family_of(t.config)
            out[name] = t
    return out


def overview(trainers: Mapping[str, Trainer], width: int = 88) -> str:
    """``mace train --help``'s text: what the commands do, then each family's trainer with
    the names of its commands among ``trainers``."""
    import textwrap

    lines = textwrap.wrap(
        "Reproduce a shipped prior, or train an IK prior for any arm (train ik) or a prior on "
        "your own folder of shapes (train shapes). Every command runs one of mace's trainers "
        "(mace.training), one per model family, over one loop: checkpoints, --resume, a clean "
        "stop on Ctrl-C or SIGTERM.",
        width,
    )
    lines += ["", "trainers:"]
    for f in FAMILIES.values():
        names = [n for n, t in trainers.items() if t.family is f]
        lines += [f"  {f.name:8}{f.description}", f"  {'':8}commands: {', '.join(names) or '-'}"]
    return "\n".join(lines)

"""The objects of a shape prior trained on a folder (``mace train shapes``): its held-out
meshes as observations, its training clouds for retrieval.

A ``mace train shapes`` prior records its data convention (:mod:`mace.data.folder`): the
split's seed and fraction, axes, scale, points and the digest of the files it was trained on.
Given the folder again, :func:`shape_set` prepares it exactly as the training did and checks
the digest, so the held-out objects are the ones the prior never saw, normalised the way its
training clouds were. The shipped ``objects`` prior was trained on pybullet_data's
``random_urdfs`` (:func:`objects_folder` finds them in the installed wheel).

:func:`heldout_object` gives one held-out object: its mesh in prior units (for depth views
and finger contacts) and its cloud (the truth the metrics compare with).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mace import _validate as v
from mace.errors import InputError

__all__ = [
    "OBJECTS_PRIOR",
    "HeldoutObject",
    "heldout_files",
    "heldout_object",
    "objects_folder",
    "prior_convention",
    "shape_set",
    "training_clouds",
]

#: The shipped prior trained on pybullet_data's ``random_urdfs`` (``mace.priors.load``).
OBJECTS_PRIOR = "objects"


@dataclass(frozen=True)
class HeldoutObject:
    """One held-out object of a folder prior, in the prior's units and frame.

    Attributes:
        file: its path relative to the folder.
        vertices: ``(V, 3)`` float64 mesh vertices, centred and scaled as its training
            clouds were (the convention).
        faces: ``(F, 3)`` int64 triangles.
        truth: ``(points, 3)`` float32, its surface sample as the training prepared it.
    """

    file: str
    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray = field(repr=False)
    truth: np.ndarray = field(repr=False)

    @property
    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices, faces)``, as :func:`mace.data.depth_view` and the grasp task take."""
        return self.vertices, self.faces


def objects_folder(prior_source: str, data: str | None) -> Path:
    """The folder of a prior's objects: ``data`` when given, else pybullet_data's
    ``random_urdfs`` for the shipped ``objects`` prior.

    Raises:
        InputError: neither (a prior of one's own needs its folder, ``--data DIR``).
    """
    if data is not None:
        return Path(data)
    if prior_source == OBJECTS_PRIOR:
        import pybullet_data

        return Path(pybullet_data.getDataPath()) / "random_urdfs"
    raise InputError(
        f"data: the folder prior {prior_source!r} was trained on (needed for its held-out "
        "objects; the shipped 'objects' prior finds pybullet_data's random_urdfs itself)"
    )


@functools.lru_cache(maxsize=8)
def _prior_convention(prior_source: str) -> str:
    from mace import priors

    meta = getattr(priors.load(prior_source), "metadata", None) or {}
    conv = meta.get("convention") if isinstance(meta, dict) else None
    if not isinstance(conv, dict):
        raise InputError(
            f"prior: {prior_source!r} is not a prior trained on a folder (mace train shapes): "
            "it records no data convention"
        )
    return json.dumps(conv, sort_keys=True)


def prior_convention(prior_source: str) -> dict[str, Any]:
    """The data convention of a folder prior (``metadata["convention"]``)."""
    return dict(json.loads(_prior_convention(prior_source)))


@functools.lru_cache(maxsize=4)
def _shape_set(folder: str, convention: str) -> Any:
    from mace.data import folder as shape_folder

    conv = json.loads(convention)
    split = conv["split"]
    shapes = shape_folder.prepare_shapes(
        folder,
        points=int(conv["points"]),
        seed=int(split["seed"]),
        heldout_fraction=float(split["heldout_fraction"]),
        axes=str(conv["axes"]),
        scale=str(conv["scale"]),
        metres_per_unit=float(conv["metres_per_unit"]),
    )
    if shapes.digest != conv["digest"]:
        raise InputError(
            f"data: {folder!r} is not the folder the prior was trained on (the digest of its "
            f"files and split is {shapes.digest[:12]}…, the prior's {str(conv['digest'])[:12]}…)"
        )
    return shapes


def shape_set(prior_source: str, data: str | None = None) -> Any:
    """The prior's folder prepared as its training did (a :class:`mace.data.folder.ShapeSet`,
    cached per process), its digest checked against the prior's."""
    folder = objects_folder(prior_source, data)
    return _shape_set(str(folder), _prior_convention(prior_source))


def heldout_files(prior_source: str, data: str | None = None) -> list[str]:
    """The readable held-out files of the prior's folder, sorted."""
    shapes = shape_set(prior_source, data)
    return [f for f, s in zip(shapes.files, shapes.split, strict=True) if s == "heldout"]


def training_clouds(prior_source: str, data: str | None = None) -> np.ndarray:
    """``(n, points, 3)`` float32: the prior's training clouds, normalised."""
    return shape_set(prior_source, data).part("train")


def heldout_object(prior_source: str, index: int, data: str | None = None) -> HeldoutObject:
    """Held-out object ``index`` (modulo their number) of the prior's folder."""
    from mace.data import folder as shape_folder

    shapes = shape_set(prior_source, data)
    files = heldout_files(prior_source, data)
    if not files:
        raise InputError("data: the prior's folder has no readable held-out object")
    rel = files[v.int_at_least("index", index, 0) % len(files)]
    i = shapes.files.index(rel)
    conv = shapes.convention
    vertices, faces = shape_folder.read_mesh(objects_folder(prior_source, data) / rel)
    vertices = shape_folder._turn(vertices, str(conv["axes"]))
    scale = conv["scale_file_units"]
    scale = float(shapes.radii[i]) if scale is None else float(scale)
    vertices = (vertices - shapes.centres[i]) / scale
    return HeldoutObject(rel, vertices, faces, shapes.clouds[i])

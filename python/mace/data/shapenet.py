"""ShapeNet point clouds from a local copy of the point-cloud release (for users who have it).

Layout read: one folder per class, named by the ShapeNetCore synset id, holding one ``.ply``
point cloud per model (2048 points each in the common release of uniform surface samples,
``shape_net_core_uniform_samples_2048/<synset>/<model>.ply``); sub-folders of a class folder
(e.g. splits) are searched too. PLY files may be ASCII or binary (little- or big-endian);
only the ``x``, ``y``, ``z`` properties of the ``vertex`` element are read.

By default the clouds are brought into the convention of :mod:`mace.data.airplanes`, so the
real data and the procedural stand-in are interchangeable: ShapeNet's axes (up +y, front −z)
are rotated to mace's (front +x, up +z) and each cloud is centred at its mean and scaled so its
farthest point is at distance 1.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from mace import _validate
from mace.data.io import read_ply_vertices
from mace.errors import InputError

__all__ = ["SYNSETS", "ShapeNetClouds", "read_ply_points"]

#: ShapeNetCore synset ids of common class names (any 8-digit synset id is accepted too).
SYNSETS: dict[str, str] = {
    "airplane": "02691156",
    "bench": "02828884",
    "cabinet": "02933112",
    "car": "02958343",
    "chair": "03001627",
    "display": "03211117",
    "lamp": "03636649",
    "speaker": "03691459",
    "rifle": "04090263",
    "sofa": "04256520",
    "table": "04379243",
    "telephone": "04401088",
    "watercraft": "04530566",
}


def read_ply_points(path: str | Path) -> np.ndarray:
    """The ``(N, 3)`` float32 ``x, y, z`` of the ``vertex`` element of a PLY file.

    Supports ``ascii``, ``binary_little_endian`` and ``binary_big_endian``, any scalar
    property types, other vertex properties (skipped) and other elements (checked). The
    hardened reader of :mod:`mace.data.io` (:func:`~mace.data.io.read_ply_vertices`): a bad
    file is an :class:`~mace.errors.ObservationError` naming it.
    """
    return read_ply_vertices(path)


def _synset(name: str) -> str:
    if re.fullmatch(r"\d{8}", name):
        return name
    try:
        return SYNSETS[name]
    except KeyError:
        raise InputError(
            f"classes: unknown class {name!r}; use a synset id or one of {sorted(SYNSETS)}"
        ) from None


class ShapeNetClouds:
    """The point clouds of some ShapeNet classes found under ``root`` (see the module doc).

    Args:
        root: folder holding one sub-folder per synset id (e.g. ``root/02691156/*.ply``).
        classes: class names (``"airplane"`` …, see :data:`SYNSETS`) or synset ids.
        axes: ``"shapenet"`` (default) rotates ShapeNet's y-up, −z-front axes to mace's
            x-front, z-up ones: ``(x, y, z) → (−z, −x, y)``; ``None`` keeps the file's axes.
        normalize: centre each cloud at its mean and scale it to fit the unit sphere.

    ``len(ds)`` models; ``ds[i]`` is an ``(N, 3)`` float32 cloud, ``ds.labels[i]`` its class
    name and ``ds.paths[i]`` its file; :meth:`array` stacks clouds into ``(n, N, 3)``.

    Raises:
        InputError: ``root`` or a class folder missing, no ``.ply`` files, unknown class.
    """

    def __init__(
        self,
        root: str | Path,
        classes: Iterable[str] = ("airplane",),
        axes: str | None = "shapenet",
        normalize: bool = True,
    ) -> None:
        root = Path(root)
        if not root.is_dir():
            raise _validate.fail("root", "a directory", str(root))
        if isinstance(classes, str):
            classes = (classes,)
        _validate.choice("axes", axes, ("shapenet", None))
        self.root = root
        self.axes = axes
        self.normalize = bool(normalize)
        self.paths: list[Path] = []
        self.labels: list[str] = []
        self.classes = tuple(classes)
        if not self.classes:
            raise _validate.fail("classes", "at least one class", self.classes)
        for name in self.classes:
            folder = root / _synset(name)
            if not folder.is_dir():
                raise InputError(
                    f"classes: no folder {folder} for class {name!r} under root {root}"
                )
            files = sorted(folder.rglob("*.ply"))
            if not files:
                raise InputError(f"classes: folder {folder} of class {name!r} has no .ply files")
            self.paths += files
            self.labels += [name] * len(files)

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> np.ndarray:
        pts = read_ply_points(self.paths[index])
        if self.axes == "shapenet":
            pts = np.stack([-pts[:, 2], -pts[:, 0], pts[:, 1]], axis=1)
        if self.normalize:
            pts = pts - pts.mean(axis=0)
            scale = float(np.linalg.norm(pts, axis=1).max())
            if scale > 0:
                pts = pts / scale
        return np.ascontiguousarray(pts, dtype=np.float32)

    def __iter__(self) -> Iterator[np.ndarray]:
        for i in range(len(self)):
            yield self[i]

    def array(self, points: int | None = None, seed: int = 0) -> np.ndarray:
        """All clouds stacked, ``(len, N, 3)`` float32.

        With ``points``, each cloud is subsampled to that many points (a random subset,
        drawn with replacement only if a cloud has fewer); without it all clouds must have
        the same number of points.
        """
        rng = _validate.rng("seed", seed)
        clouds = []
        for pts in self:
            if points is not None:
                idx = rng.choice(len(pts), points, replace=len(pts) < points)
                pts = pts[idx]
            clouds.append(pts)
        sizes = {len(c) for c in clouds}
        if len(sizes) > 1:
            raise InputError(
                f"points: the clouds have different sizes {sorted(sizes)}; pass points="
            )
        return np.stack(clouds) if clouds else np.zeros((0, points or 0, 3), np.float32)

    def __repr__(self) -> str:
        return f"ShapeNetClouds({str(self.root)!r}, classes={self.classes}, n={len(self)})"

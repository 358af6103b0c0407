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

import io
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from mace import _validate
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

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def read_ply_points(path: str | Path) -> np.ndarray:
    """The ``(N, 3)`` float32 ``x, y, z`` of the ``vertex`` element of a PLY file.

    Supports ``ascii``, ``binary_little_endian`` and ``binary_big_endian``, any scalar
    property types, other vertex properties (skipped) and elements after ``vertex`` (ignored).
    Elements before ``vertex`` must not have list properties in binary files.
    """
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise InputError(f"path: {path} is not a PLY file (no 'ply' magic / end_header)")
    nl = data.find(b"\n", end)
    body = data[nl + 1 :] if nl >= 0 else b""
    header = data[:end].decode("ascii", errors="replace").splitlines()
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for line in header:
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if words[1] == "list":
                elements[-1][2].append((words[-1], "list"))
            else:
                if words[1] not in _PLY_TYPES:
                    raise InputError(f"path: {path}: unknown PLY property type {words[1]!r}")
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise InputError(f"path: {path}: PLY file has no vertex element")
    vi = names.index("vertex")
    _, count, props = elements[vi]
    pnames = [p[0] for p in props]
    if not {"x", "y", "z"} <= set(pnames):
        raise InputError(f"path: {path}: vertex element lacks x, y, z (has {pnames})")
    if any(t == "list" for _, t in props):
        raise InputError(f"path: {path}: list properties in the vertex element are unsupported")
    if fmt == "ascii":
        skip = sum(e[1] for e in elements[:vi])
        cols = [pnames.index(a) for a in "xyz"]
        try:
            table = np.loadtxt(
                io.StringIO(body.decode("ascii", errors="replace")),
                skiprows=skip,
                max_rows=count,
                usecols=cols,
                ndmin=2,
                dtype=np.float64,
            )
        except ValueError as e:
            raise InputError(f"path: {path}: bad ASCII vertex data: {e}") from e
        if table.shape[0] < count:
            raise InputError(f"path: {path}: expected {count} vertices, found {table.shape[0]}")
        return np.ascontiguousarray(table, dtype=np.float32)
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        raise InputError(f"path: {path}: unsupported PLY format {fmt!r}")
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = 0
    for _, n, ps in elements[:vi]:
        if any(t == "list" for _, t in ps):
            raise InputError(f"path: {path}: list properties before the vertex element")
        offset += n * sum(np.dtype(t).itemsize for _, t in ps)
    dtype = np.dtype([(name, order + t) for name, t in props])
    if len(body) < offset + count * dtype.itemsize:
        raise InputError(f"path: {path}: truncated PLY file ({count} vertices declared)")
    table = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
    return np.stack([table[a].astype(np.float32) for a in "xyz"], axis=1)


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

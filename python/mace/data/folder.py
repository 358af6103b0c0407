"""A folder of a user's objects — meshes or point clouds — as normalised training clouds.

:func:`list_shape_files` walks a folder (recursively, in sorted order, hidden entries and
symbolic links to folders skipped) for the files :data:`SHAPE_SUFFIXES` names;
:func:`read_shape` turns one into ``points`` points; :func:`prepare_shapes` does the whole
folder: reading, a held-out split by file, normalisation, and the record of what was done (the
data *convention* a prior trained on it carries).

Formats (by suffix, case-insensitive):

- meshes — ``.obj``, ``.stl``, ``.glb`` (parsed by trimesh from the bytes read, so it opens no
  file a mesh names), ``.off`` and ``.ply`` with faces (mace's own bounded readers): sampled
  uniformly by area on the surface (trimesh's area-weighted sampling), seeded per file;
- point clouds — ``.ply`` without faces, ``.pcd`` (``ascii``, ``binary``,
  ``binary_compressed``; mace's bounded reader, header at most 1 MiB), ``.npy`` (an ``(M, 3)``
  array, ``allow_pickle=False``), ``.xyz`` (text, ``x y z`` first): a seeded random subset of
  ``points`` of the points (all of them plus random repeats when there are fewer); a cloud of
  fewer than :data:`MIN_CLOUD_POINTS` points is skipped.

The ShapeNet layouts read as they are: the point-cloud release
(``shape_net_core_uniform_samples_2048/<synset>/<model>.ply``), ShapeNetCore
(``<synset>/<model>/models/model_normalized.obj``) and ShapeNet-55's ``.npy`` clouds. Their
axes are y-up: pass ``axes="y-up"``.

Broken files are skipped, never fatal: unreadable or empty, not the format their name says,
NaN or infinite coordinates, a zero-area mesh, a cloud of one point or one line, a file larger
than ``max_file_bytes``, a FIFO or device. Each one is listed (:class:`SkippedFile`) with the
reason. Every size a header claims is bounded before anything is allocated (the readers of
:mod:`mace.data.io`).

Convention (:attr:`ShapeSet.convention`, what a prior trained on the set records):

- axes: the file's, with +z up (``axes="z-up"``, the default); ``axes="y-up"`` turns y-up
  files (ShapeNet, glTF) to z-up: ``(x, y, z) → (x, −z, y)`` (+90° about x). The training's
  rotation augmentation is about z;
- centre: each object's cloud is centred at its mean (the surface's area centroid, estimated
  from the sample — the convention of :mod:`mace.data.airplanes` and ShapeNet);
- scale: ``scale="dataset"`` (default) divides every object by one length, the median over
  the training objects of their radius (the farthest sampled point from the centre): objects
  keep their relative sizes, and a cloud in prior units times ``convention["scale_m"]`` is in
  metres (``scale_file_units`` × ``metres_per_unit``, the files' unit in metres, 1 unless
  told; pybullet_data's ``random_urdfs`` meshes are scaled by 0.015 in their URDFs).
  ``scale="object"`` makes each object's radius 1 (shapes only; each object's radius is
  kept in :attr:`ShapeSet.radii`);
- units: file units before normalisation (:attr:`ShapeSet.centres`, :attr:`ShapeSet.radii`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mace import _files
from mace import _validate as v
from mace.data import io as _io
from mace.errors import InputError

__all__ = [
    "AXES",
    "MAX_FILES",
    "MAX_FILE_BYTES",
    "MIN_CLOUD_POINTS",
    "SCALES",
    "SHAPE_SUFFIXES",
    "ShapeSet",
    "SkippedFile",
    "from_prior_units",
    "list_shape_files",
    "prepare_shapes",
    "read_mesh",
    "read_shape",
    "to_prior_units",
]

#: The suffixes :func:`list_shape_files` takes (meshes and point clouds).
SHAPE_SUFFIXES = (".obj", ".off", ".stl", ".ply", ".glb", ".pcd", ".npy", ".xyz")
#: The most shape files a folder may hold (``max_files``' default).
MAX_FILES = 100_000
#: The largest shape file read (``max_file_bytes``' default): 64 MiB; larger ones are skipped.
MAX_FILE_BYTES = 64 * 2**20
#: A point cloud of fewer points is skipped (too sparse to resample to ``points``).
MIN_CLOUD_POINTS = 32
#: The axes conventions of :func:`prepare_shapes`.
AXES = ("z-up", "y-up")
#: The scale conventions of :func:`prepare_shapes`.
SCALES = ("dataset", "object")

_MESHES = (".obj", ".stl", ".glb")


@dataclass(frozen=True)
class SkippedFile:
    """A file of the folder that was not used: its path relative to the folder, and why."""

    path: str
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


@dataclass
class ShapeSet:
    """A prepared folder of shapes (see the module doc).

    Attributes:
        clouds: ``(n, points, 3)`` float32, normalised (the convention).
        files: each cloud's file, relative to the folder (``/``-separated), sorted.
        split: ``"train"`` or ``"heldout"`` per cloud.
        centres: ``(n, 3)`` each object's centre, file units (after the axes turn).
        radii: ``(n,)`` each object's radius (farthest sampled point from the centre), file
            units.
        sha256: each file's SHA-256 (hex).
        skipped: the files not used, with the reason.
        convention: the data convention (a JSON-able dict; see the module doc).
        digest: SHA-256 of the used files' list, contents and split (``convention["digest"]``).
    """

    clouds: np.ndarray
    files: list[str]
    split: list[str]
    centres: np.ndarray
    radii: np.ndarray
    sha256: list[str]
    skipped: list[SkippedFile] = field(default_factory=list)
    convention: dict[str, Any] = field(default_factory=dict)
    digest: str = ""

    def part(self, name: str) -> np.ndarray:
        """The clouds of the ``"train"`` or ``"heldout"`` split, ``(k, points, 3)``."""
        v.choice("name", name, ("train", "heldout"))
        keep = np.array([s == name for s in self.split], dtype=bool)
        return self.clouds[keep] if len(keep) else self.clouds[:0]


def _relative(root: Path, path: Path) -> str:
    return path.relative_to(root).as_posix()


def list_shape_files(
    root: str | os.PathLike[str],
    *,
    max_files: int = MAX_FILES,
    max_file_bytes: int = MAX_FILE_BYTES,
    exclude: Sequence[str | os.PathLike[str]] = (),
) -> tuple[list[str], list[SkippedFile]]:
    """The shape files under ``root`` (relative, ``/``-separated, sorted) and those skipped
    unread (larger than ``max_file_bytes``, not a regular file).

    Walks recursively in sorted order; entries whose name starts with ``.`` and symbolic links
    to folders are not followed; folders in ``exclude`` (e.g. the run's own output) are left
    out.

    Raises:
        InputError: ``root`` is not a folder, holds no shape file, or more than
            ``max_files`` of them (the walk stops there).
    """
    max_files = v.positive_int("max_files", max_files)
    max_file_bytes = v.positive_int("max_file_bytes", max_file_bytes)
    base = Path(root)
    if not base.is_dir():
        raise v.fail("data", "a folder of meshes or point clouds", str(root))
    skip_dirs = {os.path.realpath(e) for e in exclude}
    found: list[str] = []
    skipped: list[SkippedFile] = []
    for folder, dirs, names in os.walk(base, followlinks=False):
        dirs[:] = sorted(
            d
            for d in dirs
            if not d.startswith(".") and os.path.realpath(os.path.join(folder, d)) not in skip_dirs
        )
        for name in sorted(names):
            if name.startswith(".") or Path(name).suffix.lower() not in SHAPE_SUFFIXES:
                continue
            path = Path(folder) / name
            rel = _relative(base, path)
            if len(found) + len(skipped) >= max_files:
                raise InputError(
                    f"data: more than {max_files:,} shape files under {str(base)!r} "
                    "(max_files; pass a larger bound or a smaller folder)"
                )
            try:
                _files.check_regular(path, max_file_bytes)
            except _files.FileProblem as e:
                skipped.append(SkippedFile(rel, str(e)))
                continue
            found.append(rel)
    found.sort()
    if not found and not skipped:
        raise InputError(f"data: no shape files ({', '.join(SHAPE_SUFFIXES)}) under {str(base)!r}")
    return found, skipped


def _reason(path: Path, err: BaseException) -> str:
    """An error's message without the file's path in front (the list names the file)."""
    msg = str(err)
    for prefix in (f"{path}: ", f"{path}"):
        if msg.startswith(prefix):
            msg = msg[len(prefix) :]
            break
    msg = msg.strip() or type(err).__name__
    return msg if len(msg) <= 300 else msg[:296] + " ..."


def file_seed(seed: int, rel: str) -> int:
    """The seed of one file's sampling: from the run's seed and the file's relative path, so
    a file's points do not change when other files are added or removed."""
    h = hashlib.sha256(f"{int(seed)}\0{rel}".encode()).digest()
    return int.from_bytes(h[:4], "little")


def read_shape(
    path: str | os.PathLike[str],
    points: int = 2048,
    seed: int = 0,
    *,
    max_file_bytes: int = MAX_FILE_BYTES,
) -> tuple[np.ndarray, str]:
    """One shape file as ``(points, 3)`` float32 points (file units and axes) and the SHA-256
    of its bytes (see the module doc for the formats and the sampling).

    Raises:
        ObservationError: the file is missing, unreadable, malformed, empty, has a NaN / inf
            coordinate, a zero-area surface, fewer than :data:`MIN_CLOUD_POINTS` points, or
            all its points on one line (the message names the file and the field).
    """
    points = v.positive_int("points", points)
    seed = v.seed("seed", seed) & 0xFFFFFFFF
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SHAPE_SUFFIXES:
        raise _io._bad(path, None, f"a shape file ending in {', '.join(SHAPE_SUFFIXES)}",
                       repr(path.suffix))  # fmt: skip
    data = _io._read_file(path, max_file_bytes)
    digest = hashlib.sha256(data).hexdigest()
    if not data.strip():
        raise _io._bad(path, None, "a mesh or a point cloud", "an empty file")
    if suffix == ".ply":
        xyz = _io._read_ply(path, data, points, seed)
    elif suffix == ".off":
        xyz = _io._read_off(path, data, points, seed)
    elif suffix in _MESHES:
        xyz = _io._read_trimesh(path, suffix, data, points, seed)
    elif suffix == ".pcd":
        xyz = _io._read_pcd(path, data)
    elif suffix == ".npy":
        xyz = _io._read_npy(path, data)
    else:
        xyz = _io._read_text_cloud(path, suffix)
    cloud = _io._finish_cloud(path, xyz, False)
    n = len(cloud)
    if n < MIN_CLOUD_POINTS:
        raise _io._bad(path, "points", f"at least {MIN_CLOUD_POINTS} points", f"{n}")
    if n != points:
        rng = np.random.default_rng(seed)
        if n > points:
            idx = np.sort(rng.choice(n, size=points, replace=False))
        else:
            idx = np.concatenate([np.arange(n), rng.integers(0, n, size=points - n)])
        cloud = np.ascontiguousarray(cloud[idx])
    centred = cloud.astype(np.float64) - cloud.mean(axis=0, dtype=np.float64)
    radius = float(np.sqrt((centred**2).sum(axis=1).max()))
    size = max(1.0, float(np.abs(cloud).max()))
    if not (math.isfinite(radius) and radius > 1e-9 * size):
        raise _io._bad(path, "points", "points spread in space", "all at one place (extent 0)")
    spread = np.linalg.svd(centred, compute_uv=False)
    if spread[1] <= 1e-6 * spread[0]:
        raise _io._bad(path, "points", "points spread in space", "all on one line")
    return cloud, digest


def read_mesh(
    path: str | os.PathLike[str], *, max_file_bytes: int = MAX_FILE_BYTES
) -> tuple[np.ndarray, np.ndarray]:
    """A mesh file (``.obj .stl .glb .off .ply``, parsed by trimesh from the bytes read, so
    it opens no file the mesh names) as ``(V, 3)`` float64 vertices (file units and axes) and
    ``(F, 3)`` int64 triangles: the surface that :func:`read_shape` samples.

    Raises:
        ObservationError: the file is missing, unreadable, not a mesh (no faces), or has a
            NaN / inf vertex (naming the file and the field).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (*_MESHES, ".off", ".ply"):
        raise _io._bad(path, None, "a mesh file (.obj .stl .glb .off .ply)", repr(path.suffix))
    data = _io._read_file(path, v.positive_int("max_file_bytes", max_file_bytes))
    vertices, faces = _io.trimesh_arrays(path, suffix, data)
    if faces.size == 0:
        raise _io._bad(path, "faces", "a mesh with triangles", "no faces")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _io._bad(path, f"vertices[{i}]", "finite x y z", str(vertices[i].tolist()))
    return vertices, faces


def _turn(cloud: np.ndarray, axes: str) -> np.ndarray:
    if axes == "y-up":  # +90° about x: y → z, z → −y
        return np.stack([cloud[..., 0], -cloud[..., 2], cloud[..., 1]], axis=-1)
    return cloud


def split_files(files: Sequence[str], heldout_fraction: float, seed: int) -> set[str]:
    """The held-out files of a listing: a seeded random ``round(fraction · n)`` of them (at
    least one and at most ``n − 1`` when the fraction is > 0 and there are ≥ 2 files)."""
    n = len(files)
    k = int(round(heldout_fraction * n))
    if heldout_fraction > 0 and n >= 2:
        k = min(max(k, 1), n - 1)
    order = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5A17]).permutation(n)
    return {files[i] for i in order[:k]}


def files_digest(files: Sequence[str], split: Sequence[str], sha: Sequence[str]) -> str:
    """SHA-256 of the lines ``split \\t path \\t sha256(content)`` of the used files, sorted."""
    h = hashlib.sha256()
    for f, s, d in sorted(zip(files, split, sha, strict=True)):
        h.update(f"{s}\t{f}\t{d}\n".encode())
    return h.hexdigest()


def prepare_shapes(
    root: str | os.PathLike[str],
    *,
    points: int = 2048,
    seed: int = 0,
    heldout_fraction: float = 0.1,
    axes: str = "z-up",
    scale: str = "dataset",
    metres_per_unit: float = 1.0,
    max_files: int = MAX_FILES,
    max_file_bytes: int = MAX_FILE_BYTES,
    exclude: Sequence[str | os.PathLike[str]] = (),
    progress: bool = False,
    say: Callable[[str], None] | None = None,
) -> ShapeSet:
    """Read every shape file under ``root`` into a :class:`ShapeSet` (see the module doc).

    The split is by file, over the whole sorted listing (broken files included, so which
    files are held out does not depend on which ones break): a seeded random
    ``heldout_fraction`` of them. Each skipped file is passed to ``say`` as it is found.

    Raises:
        InputError: a bad argument, ``root`` not a folder or without shape files, or no
            training file left readable (the message gives the first reasons).
    """
    points = v.positive_int("points", points)
    seed = v.seed("seed", seed)
    heldout_fraction = v.real_in("heldout_fraction", heldout_fraction, 0.0, 1.0, hi_open=True)
    v.choice("axes", axes, AXES)
    v.choice("scale", scale, SCALES)
    metres_per_unit = v.positive_real("metres_per_unit", metres_per_unit)
    base = Path(root)
    listed, skipped = list_shape_files(
        base, max_files=max_files, max_file_bytes=max_file_bytes, exclude=exclude
    )
    if len(listed) * points > v.MAX_POINTS:
        raise InputError(
            f"data: {len(listed):,} files × {points} points is more than {v.MAX_POINTS:,} "
            "points in all (fewer files or --points)"
        )
    for s in skipped:
        if say is not None:
            say(f"skipped {s}")
    held = split_files(sorted([*listed, *(s.path for s in skipped)]), heldout_fraction, seed)
    from tqdm.auto import tqdm

    clouds, files, split, sha = [], [], [], []
    t0 = time.perf_counter()
    for rel in tqdm(listed, desc="read shapes", disable=not progress, mininterval=2.0):
        path = base / rel
        try:
            cloud, digest = read_shape(
                path, points, file_seed(seed, rel), max_file_bytes=max_file_bytes
            )
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as e:  # a hostile file must never stop the run: listed, skipped
            item = SkippedFile(rel, _reason(path, e))
            skipped.append(item)
            if say is not None:
                say(f"skipped {item}")
            continue
        clouds.append(_turn(cloud, axes))
        files.append(rel)
        split.append("heldout" if rel in held else "train")
        sha.append(digest)
    skipped.sort(key=lambda s: s.path)
    n_train = sum(s == "train" for s in split)
    if n_train == 0:
        first = "; ".join(str(s) for s in skipped[:3])
        raise InputError(
            f"data: no readable training shape under {str(base)!r} ({len(skipped)} file(s) "
            f"skipped{': ' + first if first else ''})"
        )
    arr = np.stack(clouds).astype(np.float64)
    centres = arr.mean(axis=1)
    arr -= centres[:, None, :]
    radii = np.sqrt((arr**2).sum(axis=2).max(axis=1))
    train = np.array([s == "train" for s in split])
    if scale == "dataset":
        s_file = float(np.median(radii[train]))
        arr /= s_file
    else:
        s_file = None
        arr /= radii[:, None, None]
    digest = files_digest(files, split, sha)
    r_train = radii[train]
    convention = {
        "points": points,
        "axes": axes,
        "up": "+z",
        "centre": "mean of the surface sample (area centroid)",
        "scale": scale,
        "scale_file_units": s_file,
        "metres_per_unit": metres_per_unit,
        "scale_m": None if s_file is None else s_file * metres_per_unit,
        "radius_file_units": {
            "min": float(r_train.min()),
            "median": float(np.median(r_train)),
            "max": float(r_train.max()),
        },
        "digest": digest,
        "split": {
            "by": "file",
            "seed": seed,
            "heldout_fraction": heldout_fraction,
            "train": n_train,
            "heldout": len(split) - n_train,
            "skipped": len(skipped),
        },
        "source": base.resolve().name,
    }
    if say is not None:
        say(
            f"read {len(files)} shapes ({n_train} train, {len(files) - n_train} held out) in "
            f"{time.perf_counter() - t0:.1f} s; skipped {len(skipped)}"
        )
    clouds32 = np.ascontiguousarray(arr, dtype=np.float32)
    return ShapeSet(clouds32, files, split, centres, radii, sha, skipped, convention, digest)


# ------------------------------------------------------------------ units of a prior


def _scale_of(convention: Any, unit: str) -> float:
    v.choice("unit", unit, ("m", "file"))
    if not isinstance(convention, dict):
        raise v.fail("convention", "a prior's data convention (a dict)", type(convention).__name__)
    key = "scale_m" if unit == "m" else "scale_file_units"
    value = convention.get(key)
    if convention.get("scale") != "dataset" or not isinstance(value, (int, float)):
        raise InputError(
            f"convention: a prior of scale {convention.get('scale')!r} has no common {key} "
            "(each object was scaled alone: its sizes are not kept); train with scale 'dataset'"
        )
    return v.positive_real(f"convention[{key!r}]", value)


def to_prior_units(
    points: Any, convention: dict[str, Any], centre: Any = None, unit: str = "m"
) -> np.ndarray:
    """A cloud ``(M, 3)`` in metres (``unit="m"``) or file units (``"file"``), with the
    prior's axes, as the prior sees it: ``(points − centre) / scale`` (``scale_m`` or
    ``scale_file_units`` of the convention; ``centre`` default: the cloud's mean — of a
    partial scan only an estimate of the object's centre).

    Raises:
        InputError: a bad cloud or centre, or a convention of ``scale="object"`` (no common
            scale: a metric scan cannot be put into its units).
    """
    s = _scale_of(convention, unit)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.isfinite(pts).all():
        raise v.fail_shape("points", "finite points of shape (M ≥ 1, 3)", pts.shape)
    c = pts.mean(axis=0) if centre is None else v.vector("centre", centre)
    return ((pts - c) / s).astype(np.float32)


def from_prior_units(
    points: Any, convention: dict[str, Any], centre: Any = (0.0, 0.0, 0.0), unit: str = "m"
) -> np.ndarray:
    """The inverse of :func:`to_prior_units`: clouds ``(..., 3)`` of the prior (its samples)
    in metres or file units, ``points · scale + centre``."""
    s = _scale_of(convention, unit)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim < 2 or pts.shape[-1] != 3:
        raise v.fail_shape("points", "clouds of shape (..., M, 3)", pts.shape)
    return pts * s + v.vector("centre", centre)


# ------------------------------------------------------------------ the cache of a run

_CACHE_NPZ, _CACHE_JSON = "shapes.npz", "shapes.json"


def save_cache(shapes: ShapeSet, folder: Path, params: dict[str, Any],
               listing: list[str]) -> None:  # fmt: skip
    """Write the prepared set into ``folder`` (``shapes.npz`` + ``shapes.json``, atomically):
    the clouds, the per-object centres and radii, and the record ``params`` (how it was
    prepared) and ``listing`` (the files found) that :func:`load_cache` compares."""
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / (_CACHE_NPZ + ".tmp.npz")
    np.savez(tmp, clouds=shapes.clouds, centres=shapes.centres, radii=shapes.radii)
    tmp.replace(folder / _CACHE_NPZ)
    doc = {
        "params": params,
        "listing": listing,
        "files": shapes.files,
        "split": shapes.split,
        "sha256": shapes.sha256,
        "skipped": [[s.path, s.reason] for s in shapes.skipped],
        "convention": shapes.convention,
        "digest": shapes.digest,
    }
    tmp_json = folder / (_CACHE_JSON + ".tmp")
    tmp_json.write_text(json.dumps(doc, indent=1))
    tmp_json.replace(folder / _CACHE_JSON)


def load_cache(folder: Path, params: dict[str, Any], listing: list[str]) -> ShapeSet | None:
    """The set :func:`save_cache` wrote into ``folder`` (None when there is none).

    Raises:
        InputError: the cache was prepared with other settings (naming them) or from other
            files than ``listing`` (files added or removed since), or is damaged.
    """
    npz, js = folder / _CACHE_NPZ, folder / _CACHE_JSON
    if not (npz.exists() and js.exists()):
        return None
    where = str(folder)
    try:
        doc = _files.parse_json(_files.read_text(js))
        diff = [k for k in params if doc["params"].get(k) != params[k]]
        if diff:
            raise InputError(
                f"cannot resume from {where}: the prepared data differ in {diff} (start a new "
                "run in another --out)"
            )
        if doc["listing"] != listing:
            raise InputError(
                f"cannot resume from {where}: the files under the data folder changed since "
                "the run began (start a new run in another --out)"
            )
        files, split, sha = list(doc["files"]), list(doc["split"]), list(doc["sha256"])
        size = _files.check_regular(npz, 1 << 34)
        with np.load(npz, allow_pickle=False) as z:
            clouds, centres, radii = z["clouds"], z["centres"], z["radii"]
        n, p = len(files), int(params["points"])
        if not (
            clouds.shape == (n, p, 3)
            and clouds.dtype == np.float32
            and centres.shape == (n, 3)
            and radii.shape == (n,)
            and len(split) == n == len(sha)
            and set(split) <= {"train", "heldout"}
            and np.isfinite(clouds).all()
        ):
            raise ValueError(f"arrays do not match the record ({size} bytes)")
        skipped = [SkippedFile(str(a), str(b)) for a, b in doc["skipped"]]
        convention = dict(doc["convention"])
        digest = str(doc["digest"])
    except InputError:
        raise
    except (_files.FileProblem, KeyError, TypeError, ValueError, OSError) as e:
        raise InputError(
            f"cannot resume from {where}: its prepared data are damaged ({str(e)[:200]}); "
            "start a new run in another --out"
        ) from None
    return ShapeSet(clouds, files, split, centres, radii, sha, skipped, convention, digest)

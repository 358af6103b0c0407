"""Observation files: point clouds, finger contacts and obstacle scenes, read and written.

What a user brings to ``mace infer`` — a scan, the contacts of a real grasp, a scene of
obstacles — is read here into the arrays and objects the tasks take:

- :func:`read_cloud` — an ``(M, 3)`` float32 cloud from ``.ply`` (a point cloud, or a mesh
  sampled on its surface), ``.obj`` / ``.stl`` / ``.off`` (meshes, sampled), ``.pcd``
  (``ascii``, ``binary`` and ``binary_compressed``), ``.xyz`` / ``.txt`` / ``.csv`` (text,
  ``x y z`` first) and ``.npy`` (an ``(M, 3)`` array); :func:`write_cloud` writes ``.npy``,
  ``.ply``, ``.pcd``, ``.xyz`` / ``.txt`` and ``.csv``.
- :func:`read_contacts` — a :class:`Contacts` observation for
  :meth:`mace.tasks.GraspTask.from_observation`, from JSON (or YAML); :func:`write_contacts`
  writes one.
- :func:`mace.data.read_scene` (in :mod:`mace.tasks.scenes`, with the scenes; its format is
  below) — a :class:`mace.tasks.Scene` for :class:`mace.tasks.ReachTask`, from JSON or YAML.

Every problem with a file — missing, unreadable, not the format its name says, a field
missing or of the wrong shape, NaN — raises :class:`mace.errors.ObservationError` (an
:class:`~mace.InputError`) whose message names the file and the field::

    scene.yaml: boxes[1].size: expected 3 finite numbers, got [0.1, 0.2]

Files are hostile until checked. Only regular files are read (a FIFO, a device such as
``/dev/zero`` or a directory is refused before it is opened), each with a size bound
(:data:`MAX_CLOUD_BYTES`, 1 GiB, for clouds and meshes; 64 MiB for JSON / YAML); every
count a header announces (PCD ``POINTS``, PLY elements, OFF counts, an npy shape, LZF
sizes) is bounded (:data:`MAX_POINTS`, :data:`MAX_FACES`) and checked against the data that
follows before anything of that size is allocated; JSON / YAML documents are parsed with
bounded nesting and integers, no duplicate keys and no YAML aliases
(:mod:`mace._files`). Nothing is imported, evaluated or unpickled by a name read from a
file (``.npy`` arrays are read with ``allow_pickle=False``; trimesh is handed bytes, so it
opens no file a mesh names). Text is parsed in one vectorised pass by the Rust core (about
2 s for a 10-million-point ``.xyz``), LZF by the Rust core too; big clouds can be
subsampled as they are read (``read_cloud(..., max_points=N)``).

The contacts file's format is in :mod:`mace.tasks.contacts_file` (with its reader).

Scene file (JSON or YAML)::

    name: my_shelf                     # optional (default: the file's stem)
    target: [-0.17, 0.0, 0.56]         # end-effector target, world frame (m)
    base_position: [-0.6, 0.0, 0.0]    # optional: the Panda's base (default: the scenes')
    boxes:                             # optional (default: none; the floor z = 0 always)
      - center: [-0.1, 0.0, 0.5]
        size: [0.2, 0.8, 0.01]         # full edge lengths, each > 0
        quat_xyzw: [0.0, 0.0, 0.0, 1.0]  # optional (default: axis-aligned)

Unknown keys are refused (a misspelt ``"boxs"`` would otherwise silently give an empty
scene). YAML numbers that PyYAML reads as strings (``1e-3`` without a dot) are accepted.
"""

from __future__ import annotations

import ast
import io
import math
import struct
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from mace import _validate
from mace._arrays import float_array
from mace._documents import (  # noqa: F401 (shim: the helpers of the readers)
    _DOC_SUFFIXES,
    _MISSING,
    _bad,
    _check_keys,
    _from_input_error,
    _load_document,
    _number,
    _numbers,
    _problem,
    _read_file,
    _show,
    _suffix,
)
from mace.data import pcd as _pcd
from mace.data import ply as _ply
from mace.data._text import _BLOCK, _HEADER_BYTES, Limits, _stack_xyz, _too_many  # noqa: F401
from mace.data._text import _read_text_cloud as _text_cloud
from mace.data.pcd import _lzf, _lzf_decompress, _lzf_decompress_py  # noqa: F401
from mace.data.ply import _check_faces, _fan, _sample_mesh  # noqa: F401
from mace.errors import InputError, ObservationError  # noqa: F401
from mace.tasks.contacts_file import Contacts, read_contacts, write_contacts

__all__ = [
    "CLOUD_SUFFIXES",
    "LARGE_CLOUD",
    "MAX_CLOUD_BYTES",
    "MAX_FACES",
    "MAX_POINTS",
    "MAX_TRIMESH_BYTES",
    "Contacts",
    "LargeCloudWarning",
    "read_cloud",
    "read_contacts",
    "write_cloud",
    "write_contacts",
]

#: File suffixes :func:`read_cloud` reads (mesh formats are sampled on their surface).
CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".csv", ".npy", ".obj", ".stl", ".off")
_TEXT_SUFFIXES = (".xyz", ".txt", ".csv")
_WRITE_SUFFIXES = (".npy", ".ply", ".pcd", ".xyz", ".txt", ".csv")

#: The largest cloud or mesh file :func:`read_cloud` reads, in bytes (1 GiB); ``.obj`` and
#: ``.stl``, parsed by trimesh (which holds several copies), at most
#: :data:`MAX_TRIMESH_BYTES`.
MAX_CLOUD_BYTES = 1 << 30
#: The largest ``.obj`` / ``.stl`` file :func:`read_cloud` reads, in bytes (256 MiB).
MAX_TRIMESH_BYTES = 1 << 28
#: The most points a cloud file may hold, and the most vertices a mesh may have (10
#: million): a header announcing more, or a text file with more lines of points, is refused
#: before anything of that size is allocated. (A 10-million-point ``.xyz`` reads in about
#: 2 s and 0.6 GB.)
MAX_POINTS = 10_000_000
#: The most faces a mesh may have (5 million; sampling its surface takes ~150 bytes a face).
MAX_FACES = 5_000_000
#: A cloud of more points than this (1 million) returned whole by :func:`read_cloud` comes
#: with a :class:`LargeCloudWarning` (scoring against it is slow); ``max_points``
#: subsamples it instead.
LARGE_CLOUD = 1_000_000


class LargeCloudWarning(UserWarning):
    """:func:`read_cloud` returned a cloud of more than :data:`LARGE_CLOUD` points whole
    (pass ``max_points`` to subsample it)."""


# --- the formats, held to the limits as they are now ---------------------------------------


def _limits() -> Limits:
    return Limits(MAX_POINTS, MAX_FACES, MAX_CLOUD_BYTES)


def _read_ply(path: Path, data: bytes, count: int, seed: int) -> np.ndarray:
    return _ply._read_ply(path, data, count, seed, _limits())


def _read_off(path: Path, data: bytes, count: int, seed: int) -> np.ndarray:
    return _ply._read_off(path, data, count, seed, _limits())


def _read_pcd(path: Path, data: bytes) -> np.ndarray:
    return _pcd._read_pcd(path, data, _limits())


def _read_text_cloud(path: Path, suffix: str) -> np.ndarray:
    return _text_cloud(path, suffix, _limits())


# --- clouds -----------------------------------------------------------------------------------


def read_cloud(
    path: str | Path,
    *,
    points: int = 2048,
    seed: int = 0,
    drop_nonfinite: bool = False,
    max_points: int | None = None,
) -> np.ndarray:
    """Read an observed point cloud: ``(M, 3)`` float32, every coordinate finite, M ≥ 1.

    Formats, by suffix (case-insensitive):

    - ``.ply`` — a point cloud (its vertices, all of them) or a mesh (faces present:
      ``points`` points sampled uniformly on its surface, with ``seed``), ``ascii`` (one
      element row a line) or binary; ``.off`` — a mesh (``OFF`` / ``COFF`` / ``NOFF``
      text), sampled the same way; ``.obj``, ``.stl`` — meshes read by trimesh, sampled;
    - ``.pcd`` — the Point Cloud Library's format, ``DATA ascii``, ``binary`` or
      ``binary_compressed`` (LZF), with fields ``x y z`` of any type and any other fields
      (ignored);
    - ``.xyz``, ``.txt``, ``.csv`` — text, one point a line, ``x y z`` as the first three
      columns (more are ignored), separated by whitespace or commas; ``#`` starts a comment;
      a ``.csv`` may start with one header line (``x,y,z``);
    - ``.npy`` — an ``(M, 3)`` numeric array (no pickles).

    Limits, each refused with an :class:`~mace.errors.ObservationError` before anything of
    that size is read or allocated: only regular files (a FIFO or a device such as
    ``/dev/zero`` is refused unopened); at most :data:`MAX_CLOUD_BYTES` (1 GiB; ``.obj`` /
    ``.stl`` :data:`MAX_TRIMESH_BYTES`, 256 MiB); at most :data:`MAX_POINTS` points or mesh
    vertices (10 million) and :data:`MAX_FACES` faces; every count in a header must match
    the data that follows it.

    Big clouds: ``max_points`` keeps a random ``max_points`` of the points (without
    replacement, in file order, drawn with ``seed``: the same file always gives the same
    subset). A cloud of more than :data:`LARGE_CLOUD` points (1 million) returned whole
    comes with a :class:`LargeCloudWarning`.

    Args:
        path: the file.
        points: points sampled on a mesh's surface (clouds are returned whole).
        seed: seed of that sampling and of ``max_points``' subset.
        drop_nonfinite: drop points with a NaN or infinite coordinate (organised PCD scans
            mark invalid pixels so) instead of refusing the file.
        max_points: at most this many points are returned (None: all of them).

    Raises:
        ObservationError: a missing or unreadable file, an unknown suffix, a malformed file,
            no points, a NaN / inf coordinate (unless ``drop_nonfinite``), a limit passed.
        InputError: ``points``, ``seed`` or ``max_points`` out of range.
    """
    points = _validate.positive_int("points", points)
    seed = _validate.seed("seed", seed)
    if max_points is not None:
        max_points = _validate.positive_int("max_points", max_points)
    path = Path(path)
    suffix = _suffix(path, CLOUD_SUFFIXES, "point-cloud")
    if suffix == ".ply":
        xyz = _read_ply(path, _read_file(path, MAX_CLOUD_BYTES), points, seed)
    elif suffix == ".off":
        xyz = _read_off(path, _read_file(path, MAX_CLOUD_BYTES), points, seed)
    elif suffix in (".obj", ".stl"):
        xyz = _read_trimesh(path, suffix, _read_file(path, MAX_TRIMESH_BYTES), points, seed)
    elif suffix == ".pcd":
        xyz = _read_pcd(path, _read_file(path, MAX_CLOUD_BYTES))
    elif suffix == ".npy":
        xyz = _read_npy(path, _read_file(path, MAX_CLOUD_BYTES))
    else:
        xyz = _read_text_cloud(path, suffix)
    out = _finish_cloud(path, xyz, bool(drop_nonfinite))
    m = out.shape[0]
    if max_points is not None and m > max_points:
        out = subsample(out, max_points, seed)
    elif m > LARGE_CLOUD:
        warnings.warn(
            f"{path}: {m:,} points; scoring against a cloud this big is slow "
            "(read_cloud(..., max_points=N) keeps a random N of them)",
            LargeCloudWarning,
            stacklevel=2,
        )
    return out


def subsample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """A seeded random ``n`` of the rows of ``points`` (without repeats, in their order):
    the subset ``read_cloud(..., max_points=n, seed=seed)`` keeps."""
    keep = np.random.default_rng(seed).choice(len(points), size=n, replace=False)
    return np.ascontiguousarray(points[np.sort(keep)])


def _finish_cloud(path: Path, xyz: np.ndarray, drop_nonfinite: bool) -> np.ndarray:
    """Checks common to every format; the float32 result."""
    if xyz.shape[0] == 0:
        raise _bad(path, "points", "at least one point", "none (an empty cloud)")
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.ascontiguousarray(xyz, dtype=np.float32)
    ok = np.isfinite(out).all(axis=1)
    if not ok.all():
        if not drop_nonfinite:
            i = int(np.flatnonzero(~ok)[0])
            value = np.asarray(xyz[i], dtype=np.float64)
            big = " (too large for float32)" if np.isfinite(value).all() else ""
            raise _bad(
                path,
                f"points[{i}]",
                "finite x y z (read with drop_nonfinite=True to drop such points)",
                f"{value.tolist()}{big}; {int((~ok).sum())} of {ok.shape[0]} points are not finite",
            )
        out = np.ascontiguousarray(out[ok])
        if out.shape[0] == 0:
            raise _bad(path, "points", "at least one finite point", "none")
    return out


# --- npy ----------------------------------------------------------------------------------------


def _read_npy(path: Path, data: bytes) -> np.ndarray:
    """An ``(M, 3)`` array of a .npy file: its header checked against the file's size before
    numpy reads it (no pickles: ``allow_pickle=False``)."""
    dtype, shape, start = npy_header(path, data)
    if len(shape) != 2 or shape[1] != 3:
        raise _bad(path, "array", "an (M, 3) array", _show(shape))
    if shape[0] > MAX_POINTS:
        raise _too_many(path, "array", "points (MAX_POINTS)", MAX_POINTS, f"shape {shape}")
    return npy_load(path, data, dtype, shape, start).astype(np.float64)


def npy_header(path: Path, data: bytes) -> tuple[np.dtype, tuple[int, ...], int]:
    """The ``(dtype, shape, data offset)`` of the .npy file ``data``, read without numpy
    (nothing is evaluated but literals): a real-valued numeric dtype, a non-negative
    shape; an :class:`ObservationError` naming ``path`` otherwise."""
    if data[:2] == b"PK":
        raise _bad(
            path, None, "a .npy array", "a zip archive (an .npz? save one array with np.save)"
        )
    if data[:6] != b"\x93NUMPY" or len(data) < 10:
        raise _bad(path, None, "a .npy array (a file starting with \\x93NUMPY)", _show(data[:10]))
    major = data[6]
    if major == 1:
        hlen, start = struct.unpack("<H", data[8:10])[0], 10
    elif major in (2, 3) and len(data) >= 12:
        hlen, start = struct.unpack("<I", data[8:12])[0], 12
    else:
        raise _bad(path, None, "a .npy array of format version 1, 2 or 3", f"version {major}")
    if hlen > 65536 or start + hlen > len(data):
        raise _bad(
            path, "header", "a .npy header of at most 64 KiB within the file", f"{hlen:,} bytes"
        )
    try:
        text = data[start : start + hlen].decode("utf-8" if major == 3 else "latin1")
        head = ast.literal_eval(text)
        if not isinstance(head, dict) or set(head) != {"descr", "fortran_order", "shape"}:
            raise ValueError("not a .npy header")
        dtype = np.lib.format.descr_to_dtype(head["descr"])
        shape = head["shape"]
        if not (isinstance(shape, tuple) and all(type(s) is int and s >= 0 for s in shape)):
            raise ValueError(f"shape {_show(shape)}")
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError) as e:
        raise _bad(
            path, "header", "a .npy header", f"an unreadable one ({_show(str(e), 60)})"
        ) from None
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise _bad(path, "array", "a real-valued numeric array", f"dtype {_show(str(dtype), 60)}")
    if dtype.kind not in "fiu":
        raise _bad(path, "array", "a real-valued numeric array", f"dtype {dtype}")
    return dtype, shape, start + hlen


def npy_load(
    path: Path, data: bytes, dtype: np.dtype, shape: tuple[int, ...], start: int
) -> np.ndarray:
    """The array of a .npy file whose :func:`npy_header` is ``(dtype, shape, start)`` and
    whose shape the caller has bounded: the data's size checked first, then read by numpy
    with ``allow_pickle=False``."""
    need = math.prod(shape) * dtype.itemsize
    if len(data) - start != need:
        raise _bad(
            path,
            "array",
            f"{need:,} bytes of data (shape {shape}, {dtype})",
            f"{len(data) - start:,} bytes",
        )
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as e:  # numpy's checks: ValueError / OSError / EOFError
        raise _bad(path, None, "a .npy array", f"unreadable data ({type(e).__name__}: {e})") from e
    return np.asarray(arr)


def _read_trimesh(path: Path, suffix: str, data: bytes, count: int, seed: int) -> np.ndarray:
    """An .obj / .stl mesh, parsed by trimesh from the bytes already read (so trimesh opens
    no file, not even one the mesh names, such as a material library)."""
    vertices, faces = trimesh_arrays(path, suffix, data)
    if faces.size == 0:
        return vertices
    return _sample_mesh(path, vertices, faces, count, seed)


def trimesh_arrays(path: Path, suffix: str, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """A mesh file's bytes parsed by trimesh: ``(V, 3)`` float64 vertices and ``(F, 3)``
    int64 faces (none for a file without faces), sizes bounded and indices checked."""
    import trimesh

    kind = suffix[1:].upper()
    try:
        obj = trimesh.load(io.BytesIO(data), file_type=suffix[1:], process=False)
        if isinstance(obj, trimesh.Scene):  # several parts: one geometry, transforms applied
            if not obj.geometry:
                obj = trimesh.PointCloud(np.zeros((0, 3)))
            elif hasattr(obj, "to_geometry"):  # trimesh ≥ 4.5
                obj = obj.to_geometry()
            else:
                obj = obj.dump(concatenate=True)  # type: ignore[assignment]
        vertices = np.asarray(getattr(obj, "vertices", np.zeros((0, 3))), dtype=np.float64)
        faces = np.asarray(getattr(obj, "faces", np.zeros((0, 3))))
    except Exception as e:  # trimesh raises anything on a malformed file
        raise _bad(
            path,
            None,
            f"a {kind} file",
            f"unreadable data ({type(e).__name__}: {_show(str(e), 80)})",
        ) from None
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise _bad(path, "vertices", "an (N, 3) array", str(vertices.shape))
    if vertices.shape[0] > MAX_POINTS:
        raise _too_many(path, "vertices", "vertices (MAX_POINTS)", MAX_POINTS, vertices.shape[0])
    if faces.size == 0:
        return vertices, np.zeros((0, 3), dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu":
        raise _bad(path, "faces", "(F, 3) vertex indices", f"{faces.shape} {faces.dtype}")
    if faces.shape[0] > MAX_FACES:
        raise _too_many(path, "faces", "faces (MAX_FACES)", MAX_FACES, faces.shape[0])
    _check_faces(path, "faces", faces, vertices.shape[0])
    return vertices, faces.astype(np.int64)


def read_ply_vertices(path: str | Path) -> np.ndarray:
    """The ``(N, 3)`` float32 ``x, y, z`` of a PLY file's ``vertex`` element (faces are
    checked, not sampled), read as :func:`read_cloud` reads a PLY: a regular file of at most
    :data:`MAX_CLOUD_BYTES`, every count bounded by the file's size."""
    path = Path(path)
    xyz = _ply._ply_vertices(path, _read_file(path, MAX_CLOUD_BYTES), _limits())
    return np.ascontiguousarray(xyz, dtype=np.float32)


def write_cloud(path: str | Path, points: Any) -> Path:
    """Write an ``(M, 3)`` cloud (numpy or torch) so that :func:`read_cloud` reads it back.

    By suffix: ``.npy`` (float32 array), ``.ply`` (binary PLY point cloud, through trimesh),
    ``.pcd`` (binary PCD, fields ``x y z`` float32), ``.xyz`` / ``.txt`` (``x y z`` a line)
    and ``.csv`` (``x,y,z`` a line). Coordinates are written as float32, exactly (the text
    formats with 9 significant digits). Returns the path.

    Raises:
        InputError: ``points`` not a finite ``(M, 3)`` array with M ≥ 1, an unknown suffix.
    """
    pts, _ = float_array(points, "points", dtype=np.dtype(np.float32))
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise _validate.fail("points", "shape (M, 3) with M ≥ 1", pts.shape)
    if not np.isfinite(pts).all():
        raise _validate.fail("points", "finite coordinates", "NaN or inf")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in _WRITE_SUFFIXES:
        raise _validate.fail("path", f"a file ending in {', '.join(_WRITE_SUFFIXES)}", str(path))
    if suffix == ".npy":
        with path.open("wb") as f:
            np.save(f, pts)
    elif suffix == ".ply":
        import trimesh

        trimesh.PointCloud(pts.astype(np.float64)).export(str(path), file_type="ply")
    elif suffix == ".pcd":
        m = pts.shape[0]
        head = (
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
            f"SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {m}\nHEIGHT 1\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {m}\nDATA binary\n"
        )
        path.write_bytes(head.encode("ascii") + pts.astype("<f4").tobytes())
    else:
        np.savetxt(path, pts, fmt="%.9g", delimiter="," if suffix == ".csv" else " ")
    return path

"""The scene-file form of obstacles (``docs/obstacles.md``): :func:`obstacle_to_dict` /
:func:`obstacle_from_dict` (JSON / YAML-ready dicts, meshes and clouds inline or from
files) and :func:`read_mesh` (``.obj`` / ``.stl``, read with bounds). Re-exported by
:mod:`mace.collision`.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mace import _files, _validate
from mace.errors import InputError, ObservationError
from mace.obstacles import (
    MAX_ELEMENTS,
    MAX_MESH_BYTES,
    Box,
    Capsule,
    ConvexMesh,
    Cylinder,
    Obstacle,
    PointCloud,
    Sphere,
    TriangleMesh,
    _points,
)

_KEYS: dict[str, tuple[set[str], set[str]]] = {
    # type: (required keys, optional keys), "type" aside
    "box": ({"center", "size"}, {"quat_xyzw"}),
    "sphere": ({"center", "radius"}, set()),
    "cylinder": ({"center", "radius", "length"}, {"quat_xyzw"}),
    "capsule": ({"center", "radius", "length"}, {"quat_xyzw"}),
    "convex_mesh": (set(), {"vertices", "file", "position", "quat_xyzw", "scale"}),
    "mesh": (set(), {"vertices", "faces", "file", "position", "quat_xyzw", "scale"}),
    "points": ({"radius"}, {"points", "file"}),
}


def obstacle_to_dict(o: Obstacle) -> dict[str, Any]:
    """The scene-file form of an obstacle (JSON/YAML-ready: lists and floats; meshes and
    clouds inline). :func:`obstacle_from_dict` reads it back to an equal obstacle."""
    if isinstance(o, Box):
        return {
            "type": "box",
            "center": list(o.center),
            "size": list(o.size),
            "quat_xyzw": list(o.quat_xyzw),
        }
    if isinstance(o, Sphere):
        return {"type": "sphere", "center": list(o.center), "radius": o.radius}
    if isinstance(o, (Cylinder, Capsule)):
        return {
            "type": "cylinder" if isinstance(o, Cylinder) else "capsule",
            "center": list(o.center),
            "radius": o.radius,
            "length": o.length,
            "quat_xyzw": list(o.quat_xyzw),
        }
    if isinstance(o, ConvexMesh):
        return {
            "type": "convex_mesh",
            "vertices": o.vertices.tolist(),
            "position": list(o.position),
            "quat_xyzw": list(o.quat_xyzw),
        }
    if isinstance(o, TriangleMesh):
        return {
            "type": "mesh",
            "vertices": o.vertices.tolist(),
            "faces": o.faces.tolist(),
            "position": list(o.position),
            "quat_xyzw": list(o.quat_xyzw),
        }
    if isinstance(o, PointCloud):
        return {"type": "points", "points": o.points.tolist(), "radius": o.radius}
    raise _validate.fail("o", "an obstacle (Box, Sphere, ..., PointCloud)", type(o))


def obstacle_from_dict(
    d: Mapping[str, Any], base_dir: str | os.PathLike[str] | None = None
) -> Obstacle:
    """An obstacle from its scene-file form (see :func:`obstacle_to_dict` and
    ``docs/obstacles.md``).

    Args:
        d: ``{"type": "box" | "sphere" | "cylinder" | "capsule" | "convex_mesh" | "mesh" |
            "points", ...}``.
        base_dir: the folder ``"file"`` paths are relative to (None: the working folder).

    Raises:
        InputError: an unknown type, a missing or unknown key (named), a bad value (named
            ``<type>.<key>``); a mesh or cloud file that cannot be read
            (:class:`~mace.errors.ObservationError` naming the file).
    """
    if not isinstance(d, Mapping):
        raise _validate.fail("obstacle", "a mapping with a 'type'", type(d))
    kind = d.get("type")
    if kind not in _KEYS:
        raise _validate.fail("type", f"one of {sorted(_KEYS)}", kind)
    required, optional = _KEYS[kind]
    keys = set(d) - {"type"}
    for k in sorted(required - keys):
        raise InputError(f"{kind}.{k}: missing")
    for k in sorted(keys - required - optional, key=str):
        raise InputError(
            f"{k}: unknown key of a {kind!r} obstacle (expected {sorted(required | optional)})"
        )
    try:
        if kind == "box":
            return Box(d["center"], d["size"], d.get("quat_xyzw", (0.0, 0.0, 0.0, 1.0)))
        if kind == "sphere":
            return Sphere(d["center"], d["radius"])
        if kind in ("cylinder", "capsule"):
            cls = Cylinder if kind == "cylinder" else Capsule
            return cls(
                d["center"], d["radius"], d["length"], d.get("quat_xyzw", (0.0, 0.0, 0.0, 1.0))
            )
        if kind == "points":
            if ("points" in d) == ("file" in d):
                raise InputError("points.points: give exactly one of 'points' and 'file'")
            pts = d["points"] if "points" in d else _read_cloud_file(d["file"], base_dir)
            return PointCloud(pts, d["radius"])
        # meshes
        if ("vertices" in d) == ("file" in d):
            raise InputError(f"{kind}.vertices: give exactly one of 'vertices' and 'file'")
        if kind == "mesh" and "file" in d and "faces" in d:
            raise InputError("mesh.faces: only with inline 'vertices' (a file has its faces)")
        if kind == "mesh" and "vertices" in d and "faces" not in d:
            raise InputError("mesh.faces: missing (inline 'vertices' need 'faces')")
        faces: Any
        if "file" in d:
            verts, faces = read_mesh(_resolve(d["file"], base_dir))
        else:
            verts, faces = _points(d["vertices"], "vertices"), d.get("faces")
        scale = _scale(d.get("scale", 1.0))
        verts = np.asarray(verts, dtype=np.float64) * scale
        pos = d.get("position", (0.0, 0.0, 0.0))
        quat = d.get("quat_xyzw", (0.0, 0.0, 0.0, 1.0))
        if kind == "convex_mesh":
            return ConvexMesh(verts, pos, quat)
        return TriangleMesh(verts, faces, pos, quat)
    except ObservationError:
        raise
    except InputError as e:
        msg = str(e)
        if msg.startswith(f"{kind}."):
            raise
        raise InputError(f"{kind}.{msg}") from None


def _scale(value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _validate.fail("scale", "a number > 0 or 3 of them", value) from None
    if arr.shape not in ((), (3,)) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise _validate.fail("scale", "a number > 0 or 3 of them", value)
    return arr


def _resolve(name: Any, base_dir: str | os.PathLike[str] | None) -> Path:
    if not isinstance(name, str) or not name or "\x00" in name:
        raise _validate.fail("file", "a file name", name)
    p = Path(name)
    if base_dir is not None and not p.is_absolute():
        p = Path(base_dir) / p
    return p


def _read_cloud_file(name: Any, base_dir: str | os.PathLike[str] | None) -> np.ndarray:
    from mace.data.io import read_cloud

    return read_cloud(_resolve(name, base_dir), max_points=MAX_ELEMENTS).astype(np.float64)


def read_mesh(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (n, 3) float64, faces (m, 3) int64)`` of a Wavefront ``.obj`` (polygons
    split into fans of triangles; ``v/vt/vn`` and negative indices understood) or an ``.stl``
    (binary or ASCII) file, read with bounds: a regular file of at most
    :data:`MAX_MESH_BYTES`, at most :data:`MAX_ELEMENTS` vertices and faces.

    Raises:
        ObservationError: the file is missing, not regular, too big, of another suffix,
            malformed (naming the line or facet), or holds no triangle.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".obj", ".stl"):
        raise ObservationError(f"{path}: expected an .obj or .stl mesh", str(path), None)
    try:
        data = _files.read_regular(path, MAX_MESH_BYTES)
    except _files.FileProblem as e:
        raise ObservationError(f"{path}: {e}", str(path), None) from None
    if suffix == ".obj":
        verts, faces = _parse_obj(path, data)
    else:
        verts, faces = _parse_stl(path, data)
    if faces.shape[0] == 0:
        raise ObservationError(
            f"{path}: expected at least one triangle, got none", str(path), "faces"
        )
    if not np.isfinite(verts).all():
        raise ObservationError(
            f"{path}: expected finite vertices, got NaN or inf", str(path), "vertices"
        )
    return verts, faces


def _parse_obj(path: Path, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    verts: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []
    for lineno, raw in enumerate(data.splitlines(), 1):
        parts = raw.split()
        if not parts:
            continue
        tag = parts[0]
        try:
            if tag == b"v":
                if len(parts) < 4:
                    raise ValueError("a vertex needs x y z")
                verts.append((float(parts[1]), float(parts[2]), float(parts[3])))
                if len(verts) > MAX_ELEMENTS:
                    raise ValueError(f"more than {MAX_ELEMENTS:,} vertices")
            elif tag == b"f":
                idx = []
                for p in parts[1:]:
                    i = int(p.split(b"/")[0])
                    if i == 0:
                        raise ValueError("index 0 (OBJ indices start at 1)")
                    i = i - 1 if i > 0 else len(verts) + i
                    if not 0 <= i < len(verts):
                        raise ValueError(f"vertex index {int(p.split(b'/')[0])} out of range")
                    idx.append(i)
                if len(idx) < 3:
                    raise ValueError("a face needs 3 vertices")
                for k in range(1, len(idx) - 1):
                    faces.append((idx[0], idx[k], idx[k + 1]))
                if len(faces) > MAX_ELEMENTS:
                    raise ValueError(f"more than {MAX_ELEMENTS:,} faces")
        except ValueError as e:
            raise ObservationError(
                f"{path}: line {lineno}: {e}", str(path), f"line {lineno}"
            ) from None
    return (
        np.array(verts, dtype=np.float64).reshape(-1, 3),
        np.array(faces, dtype=np.int64).reshape(-1, 3),
    )


def _parse_stl(path: Path, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    n = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else -1
    if n >= 0 and len(data) == 84 + 50 * n:  # binary: 80-byte header, count, 50 bytes a facet
        if n > MAX_ELEMENTS:
            raise ObservationError(
                f"{path}: more than {MAX_ELEMENTS:,} facets", str(path), "facets"
            )
        rec = np.frombuffer(data, dtype=np.uint8, offset=84, count=50 * n).reshape(n, 50)
        verts = rec[:, 12:48].copy().view("<f4").reshape(n * 3, 3).astype(np.float64)
    else:
        rows: list[tuple[float, float, float]] = []
        for lineno, raw in enumerate(data.splitlines(), 1):
            parts = raw.split()
            if parts and parts[0] == b"vertex":
                try:
                    rows.append((float(parts[1]), float(parts[2]), float(parts[3])))
                except (ValueError, IndexError):
                    raise ObservationError(
                        f"{path}: line {lineno}: expected 'vertex x y z'",
                        str(path),
                        f"line {lineno}",
                    ) from None
                if len(rows) > 3 * MAX_ELEMENTS:
                    raise ObservationError(
                        f"{path}: more than {MAX_ELEMENTS:,} facets", str(path), "facets"
                    )
        if len(rows) % 3:
            raise ObservationError(
                f"{path}: expected 3 vertices a facet, got {len(rows)} vertices",
                str(path),
                "facets",
            )
        verts = np.array(rows, dtype=np.float64).reshape(-1, 3)
    faces = np.arange(verts.shape[0], dtype=np.int64).reshape(-1, 3)
    return verts, faces

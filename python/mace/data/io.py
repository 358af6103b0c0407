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
- :func:`read_scene` — a :class:`mace.tasks.Scene` for :class:`mace.tasks.ReachTask`, from
  JSON or YAML.

Every problem with a file — missing, unreadable, not the format its name says, a field
missing or of the wrong shape, NaN — raises :class:`mace.errors.ObservationError` (an
:class:`~mace.InputError`) whose message names the file and the field::

    scene.yaml: boxes[1].size: expected 3 finite numbers, got [0.1, 0.2]

Contacts file (JSON; YAML with the same keys is read too)::

    {
      "fingers": "default",            # optional: "default" (the default), "ood",
                                       #   or [[dx, dy, dz], ...], one direction per finger
      "radius": 0.04,                  # optional: finger radius > 0 (default 0.04)
      "contacts": [[x, y, z], null, ...]   # one entry per finger, null where it missed
    }

or, instead of ``"contacts"``, ``"depths": [d, null, ...]`` — the depth of each finger's
contact along its axis, null where it missed (exactly one of the two). Depth is the one of
:func:`mace.scoring.finger_contacts`: ``depth_f = c_f · d_f`` with ``d_f`` the unit direction
(the signed position of the contact along the finger's axis, negative before the origin),
so a file of contacts and one of their depths make the same observation. A contact must lie
within ``radius`` of its finger's axis (the simulator's fingers touch nothing farther).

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

import json
import math
import numbers
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mace import _validate
from mace._arrays import bool_array, float_array
from mace.errors import InputError, ObservationError

if TYPE_CHECKING:
    from mace.tasks.scenes import Scene

__all__ = [
    "CLOUD_SUFFIXES",
    "Contacts",
    "read_cloud",
    "read_contacts",
    "read_scene",
    "write_cloud",
    "write_contacts",
]

#: File suffixes :func:`read_cloud` reads (mesh formats are sampled on their surface).
CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".csv", ".npy", ".obj", ".stl", ".off")
_MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off")
_TEXT_SUFFIXES = (".xyz", ".txt", ".csv")
_WRITE_SUFFIXES = (".npy", ".ply", ".pcd", ".xyz", ".txt", ".csv")
_DOC_SUFFIXES = (".json", ".yaml", ".yml")
_MISSING: Any = object()


# --- errors -----------------------------------------------------------------------------------


def _show(value: Any, limit: int = 80) -> str:
    """A short repr of a value for a message."""
    if value is _MISSING:
        return "nothing (the field is missing)"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 5] + " ...]"


def _bad(path: Path, field: str | None, expected: str, got: str) -> ObservationError:
    """``"<file>: <field>: expected <expected>, got <got>"`` as an ObservationError."""
    where = f"{path}: {field}: " if field else f"{path}: "
    return ObservationError(f"{where}expected {expected}, got {got}", str(path), field)


def _from_input_error(path: Path, err: InputError) -> ObservationError:
    """An InputError of a builder (message ``"<field>: ..."``) as one naming the file."""
    msg = str(err)
    field = msg.split(":", 1)[0] if ":" in msg else None
    return ObservationError(f"{path}: {msg}", str(path), field)


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as e:
        raise _bad(path, None, "a readable file", f"{type(e).__name__}: {e.strerror or e}") from e


def _suffix(path: Path, allowed: tuple[str, ...], what: str) -> str:
    suffix = path.suffix.lower()
    if suffix not in allowed:
        raise _bad(path, None, f"a {what} file ending in {', '.join(allowed)}", repr(path.suffix))
    return suffix


# --- clouds -----------------------------------------------------------------------------------


def read_cloud(
    path: str | Path,
    *,
    points: int = 2048,
    seed: int = 0,
    drop_nonfinite: bool = False,
) -> np.ndarray:
    """Read an observed point cloud: ``(M, 3)`` float32, every coordinate finite, M ≥ 1.

    Formats, by suffix (case-insensitive):

    - ``.ply`` — a point cloud (its vertices, all of them) or a mesh (faces present:
      ``points`` points sampled uniformly on its surface, with ``seed``), read by trimesh;
      ``.obj``, ``.stl``, ``.off`` — meshes, sampled the same way;
    - ``.pcd`` — the Point Cloud Library's format, ``DATA ascii``, ``binary`` or
      ``binary_compressed`` (LZF, decoded in Python: slower on big clouds), with fields
      ``x y z`` of any type and any other fields (ignored);
    - ``.xyz``, ``.txt``, ``.csv`` — text, one point a line, ``x y z`` as the first three
      columns (more are ignored), separated by whitespace or commas; ``#`` starts a comment;
      a ``.csv`` may start with one header line (``x,y,z``);
    - ``.npy`` — an ``(M, 3)`` numeric array (no pickles).

    Args:
        path: the file.
        points: points sampled on a mesh's surface (clouds are returned whole).
        seed: seed of that sampling (the same file always gives the same cloud).
        drop_nonfinite: drop points with a NaN or infinite coordinate (organised PCD scans
            mark invalid pixels so) instead of refusing the file.

    Raises:
        ObservationError: a missing or unreadable file, an unknown suffix, a malformed file,
            no points, a NaN / inf coordinate (unless ``drop_nonfinite``).
        InputError: ``points`` or ``seed`` out of range.
    """
    points = _validate.positive_int("points", points)
    seed = _validate.seed("seed", seed)
    path = Path(path)
    suffix = _suffix(path, CLOUD_SUFFIXES, "point-cloud")
    if suffix in _MESH_SUFFIXES:
        xyz = _read_trimesh(path, suffix, points, seed)
    elif suffix == ".pcd":
        xyz = _read_pcd(path, _read_bytes(path))
    elif suffix == ".npy":
        xyz = _read_npy(path)
    else:
        xyz = _read_text_cloud(path, suffix)
    return _finish_cloud(path, xyz, bool(drop_nonfinite))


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


def _read_trimesh(path: Path, suffix: str, count: int, seed: int) -> np.ndarray:
    import trimesh

    _read_bytes(path)  # a missing / unreadable file is reported as such, not as a bad mesh
    kind = "PLY" if suffix == ".ply" else suffix[1:].upper()
    try:
        obj = trimesh.load(str(path), file_type=suffix[1:], process=False)
        if isinstance(obj, trimesh.Scene):  # several parts: one geometry, transforms applied
            if not obj.geometry:
                obj = trimesh.PointCloud(np.zeros((0, 3)))
            elif hasattr(obj, "to_geometry"):  # trimesh ≥ 4.5
                obj = obj.to_geometry()
            else:
                obj = obj.dump(concatenate=True)  # type: ignore[assignment]
    except Exception as e:  # trimesh raises anything on a malformed file
        raise _bad(
            path, None, f"a {kind} file", f"unreadable data ({type(e).__name__}: {e})"
        ) from e
    vertices = np.asarray(getattr(obj, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(obj, "faces", np.zeros((0, 3))))
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise _bad(path, "vertices", "an (N, 3) array", str(vertices.shape))
    if faces.size == 0:
        return vertices
    if not np.isfinite(vertices).all():
        i = int(np.flatnonzero(~np.isfinite(vertices).all(axis=1))[0])
        raise _bad(path, f"vertices[{i}]", "finite x y z", str(vertices[i].tolist()))
    mesh = obj if isinstance(obj, trimesh.Trimesh) else trimesh.Trimesh(vertices, faces)
    area = float(mesh.area)
    if not (math.isfinite(area) and area > 0):
        raise _bad(path, "faces", "a surface of nonzero area to sample", f"area {area}")
    samples, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(samples, dtype=np.float64)


def _read_npy(path: Path) -> np.ndarray:
    _read_bytes(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except Exception as e:  # ValueError / OSError / EOFError / UnpicklingError
        raise _bad(path, None, "a .npy array", f"unreadable data ({type(e).__name__}: {e})") from e
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
        raise _bad(path, "array", "a real-valued numeric array", f"dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise _bad(path, "array", "an (M, 3) array", str(arr.shape))
    return arr.astype(np.float64)


def _read_text_cloud(path: Path, suffix: str) -> np.ndarray:
    data = _read_bytes(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise _bad(path, None, "a UTF-8 text file", f"undecodable bytes ({e.reason})") from e
    rows: list[tuple[int, list[str]]] = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        words = raw.split("#", 1)[0].replace(",", " ").split()
        if words:
            rows.append((lineno, words))
    header_allowed = suffix == ".csv"
    values: list[list[float]] = []
    for i, (lineno, words) in enumerate(rows):
        try:
            if len(words) < 3:
                raise ValueError
            values.append([float(w) for w in words[:3]])
        except ValueError:
            if i == 0 and header_allowed:
                continue  # a header line such as x,y,z
            got = " ".join(words)
            raise _bad(path, f"line {lineno}", "3 numbers x y z first", _show(got, 60)) from None
    return np.array(values, dtype=np.float64).reshape(-1, 3)


_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT")
_PCD_TYPES = {"F": (2, 4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}


def _pcd_ints(path: Path, header: dict[str, list[str]], key: str, fields: int = 0) -> list[int]:
    """The integers of a header line: one per field, or a single one (``fields`` 0)."""
    words = header[key]
    try:
        vals = [int(w) for w in words]
    except ValueError:
        vals = []
    n = fields or 1
    if len(vals) != n or min(vals) < 0:
        want = f"{n} non-negative integers (one per field)" if fields else "an integer ≥ 0"
        raise _bad(path, key, want, repr(" ".join(words)))
    return vals


def _read_pcd(path: Path, data: bytes) -> np.ndarray:
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        nl = data.find(b"\n", pos)
        line_bytes = data[pos:] if nl < 0 else data[pos:nl]
        line = line_bytes.decode("ascii", errors="replace").strip()
        pos = len(data) if nl < 0 else nl + 1
        if line and not line.startswith("#"):
            words = line.split()
            key = words[0].upper()
            if key != "DATA" and key not in _PCD_KEYS + ("POINTS",):
                raise _bad(
                    path, "header", "a PCD header (VERSION, FIELDS, ..., DATA)", repr(line[:60])
                )
            header[key] = words[1:]
            if key == "DATA":
                break
        if nl < 0:
            raise _bad(path, "DATA", "a PCD header ending in a DATA line", "none")
    body = data[pos:]
    for key in ("FIELDS", "SIZE", "TYPE"):
        if key not in header:
            raise _bad(path, key, "a PCD header line", "nothing (the line is missing)")
    fields = header["FIELDS"]
    nf = len(fields)
    sizes = _pcd_ints(path, header, "SIZE", nf)
    counts = _pcd_ints(path, header, "COUNT", nf) if "COUNT" in header else [1] * nf
    types = [t.upper() for t in header["TYPE"]]
    if len(types) != nf:
        raise _bad(path, "TYPE", f"{nf} types (one per field)", repr(" ".join(header["TYPE"])))
    dtypes: list[np.dtype] = []
    for name, t, s in zip(fields, types, sizes, strict=True):
        if t not in _PCD_TYPES or s not in _PCD_TYPES[t]:
            raise _bad(
                path, "TYPE", f"F (2, 4, 8), I or U (1, 2, 4, 8) for field {name}", f"{t}{s}"
            )
        dtypes.append(np.dtype(f"<{t.lower()}{s}"))
    for axis in "xyz":
        if axis not in fields:
            raise _bad(path, "FIELDS", "x, y and z among the fields", repr(" ".join(fields)))
        if counts[fields.index(axis)] != 1:
            raise _bad(path, "COUNT", f"1 for field {axis}", str(counts[fields.index(axis)]))
    if "POINTS" in header:
        n = _pcd_ints(path, header, "POINTS")[0]
    else:
        n = _pcd_ints(path, header, "WIDTH")[0] * (
            _pcd_ints(path, header, "HEIGHT")[0] if "HEIGHT" in header else 1
        )
    mode = (header["DATA"] or [""])[0].lower()
    cols = [fields.index(a) for a in "xyz"]
    if mode == "ascii":
        return _pcd_ascii(path, body, data[:pos].count(b"\n"), n, fields, counts, cols)
    if mode == "binary":
        rec = np.dtype(
            [
                (f"f{i}", dt, (c,)) if c > 1 else (f"f{i}", dt)
                for i, (dt, c) in enumerate(zip(dtypes, counts, strict=True))
            ]
        )
        need = n * rec.itemsize
        if len(body) < need:
            raise _bad(
                path,
                "DATA",
                f"{need} bytes of binary data ({n} points of {rec.itemsize} bytes)",
                f"{len(body)} bytes",
            )
        arr = np.frombuffer(body, dtype=rec, count=n)
        return np.stack([arr[f"f{i}"].astype(np.float64) for i in cols], axis=1)
    if mode == "binary_compressed":
        if len(body) < 8:
            raise _bad(
                path, "DATA", "the sizes of the compressed data (8 bytes)", f"{len(body)} bytes"
            )
        csize, usize = struct.unpack("<II", body[:8])
        itemsize = sum(dt.itemsize * c for dt, c in zip(dtypes, counts, strict=True))
        if usize != n * itemsize:
            raise _bad(
                path,
                "DATA",
                f"{n * itemsize} uncompressed bytes ({n} points of {itemsize} bytes)",
                f"{usize}",
            )
        if len(body) < 8 + csize:
            raise _bad(path, "DATA", f"{csize} bytes of compressed data", f"{len(body) - 8} bytes")
        try:
            raw = _lzf_decompress(body[8 : 8 + csize], usize)
        except ValueError as e:
            raise _bad(path, "DATA", "valid LZF-compressed data", f"corrupt data ({e})") from None
        if len(raw) != usize:
            raise _bad(path, "DATA", f"{usize} bytes once decompressed", f"{len(raw)}")
        columns = []
        offset = 0
        for dt, c in zip(dtypes, counts, strict=True):  # field-major ("structure of arrays")
            columns.append(np.frombuffer(raw, dtype=dt, count=n * c, offset=offset).reshape(n, c))
            offset += n * c * dt.itemsize
        return np.stack([columns[i][:, 0].astype(np.float64) for i in cols], axis=1)
    raise _bad(path, "DATA", "ascii, binary or binary_compressed", repr(" ".join(header["DATA"])))


def _pcd_ascii(
    path: Path,
    body: bytes,
    header_lines: int,
    n: int,
    fields: list[str],
    counts: list[int],
    cols: list[int],
) -> np.ndarray:
    total = sum(counts)
    offsets = [sum(counts[:i]) for i in range(len(counts))]
    lines = [
        (header_lines + j + 1, line.split())
        for j, line in enumerate(body.decode("ascii", errors="replace").splitlines())
        if line.strip()
    ]
    if len(lines) != n:
        raise _bad(path, "DATA", f"{n} lines of points (POINTS {n})", f"{len(lines)} lines")
    out = np.empty((n, 3), dtype=np.float64)
    want = " ".join(fields)
    for row, (lineno, words) in enumerate(lines):
        try:
            if len(words) != total:
                raise ValueError
            out[row] = [float(words[offsets[i]]) for i in cols]
        except ValueError:
            got = _show(" ".join(words), 60)
            raise _bad(path, f"line {lineno}", f"{total} numbers ({want})", got) from None
    return out


def _lzf_decompress(src: bytes, size: int) -> bytes:
    """Decode an LZF stream (liblzf's format, as PCL's ``binary_compressed`` writes it)."""
    out = bytearray()
    i, n = 0, len(src)
    while i < n:
        ctrl = src[i]
        i += 1
        if ctrl < 32:  # a run of ctrl + 1 literal bytes
            length = ctrl + 1
            if i + length > n:
                raise ValueError("a literal run goes past the end")
            out += src[i : i + length]
            i += length
        else:  # a back reference: length (3 bits, or 7 + a byte) and offset (13 bits)
            length = ctrl >> 5
            if length == 7:
                if i >= n:
                    raise ValueError("a back reference is cut short")
                length += src[i]
                i += 1
            if i >= n:
                raise ValueError("a back reference is cut short")
            ref = len(out) - ((ctrl & 0x1F) << 8) - src[i] - 1
            i += 1
            length += 2
            if ref < 0:
                raise ValueError("a back reference points before the start")
            if ref + length <= len(out):
                out += out[ref : ref + length]
            else:  # overlapping copy: repeats the last bytes
                for k in range(length):
                    out.append(out[ref + k])
        if len(out) > size:
            raise ValueError(f"more than the announced {size} bytes")
    return bytes(out)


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


# --- JSON / YAML documents --------------------------------------------------------------------


def _load_document(path: Path) -> tuple[dict[str, Any], bool]:
    """The top-level mapping of a JSON or YAML file, and whether it was YAML."""
    suffix = _suffix(path, _DOC_SUFFIXES, "JSON or YAML")
    data = _read_bytes(path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise _bad(path, None, "a UTF-8 text file", f"undecodable bytes ({e.reason})") from e
    is_yaml = suffix != ".json"
    if is_yaml:
        import yaml

        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f" at line {mark.line + 1} column {mark.column + 1}" if mark else ""
            problem = getattr(e, "problem", None) or type(e).__name__
            raise _bad(path, None, "a YAML document", f"invalid YAML{where}: {problem}") from None
    else:
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise _bad(
                path,
                None,
                "a JSON document",
                f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}",
            ) from None
    if not isinstance(doc, dict):
        got = "an empty document" if doc is None else f"{type(doc).__name__} {_show(doc, 40)}"
        raise _bad(path, None, "a mapping (a JSON object) at the top level", got)
    return doc, is_yaml


def _check_keys(path: Path, doc: dict[str, Any], allowed: tuple[str, ...], where: str = "") -> None:
    for key in doc:
        if key not in allowed:
            field = f"{where}.{key}" if where else str(key)
            raise _bad(path, field, f"only the fields {', '.join(allowed)}", "an unknown field")


def _number(value: Any, is_yaml: bool) -> float | None:
    """A finite float of a JSON / YAML value, or None if it is not one."""
    if is_yaml and isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def _numbers(
    path: Path, field: str, value: Any, n: int, is_yaml: bool, what: str = ""
) -> list[float]:
    expected = f"{n} finite numbers{what}"
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise _bad(path, field, expected, _show(value))
    out = [_number(v, is_yaml) for v in value]
    if any(v is None for v in out):
        raise _bad(path, field, expected, _show(value))
    return out  # type: ignore[return-value]


# --- contacts ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Contacts:
    """Where the F fingers of a grasp touched the object: the grasping task's observation.

    Attributes:
        directions: ``(F, 3)`` float64 unit finger directions (as
            :func:`mace.tasks.grasp.finger_layout` makes them).
        radius: the finger radius.
        depth: ``(F,)`` float64 depth of each contact along its finger's axis,
            ``c_f · d_f`` as :func:`mace.scoring.finger_contacts` reports it; NaN for misses.
        hit: ``(F,)`` bool, whether each finger touched.
        contacts: ``(F, 3)`` float64 contact points, NaN for misses. For an observation of
            depths only (``measured`` False) these are the points ``depth_f · d_f`` on the
            axes, not measured points.
        measured: whether ``contacts`` were observed (False: derived from depths).

    Build one with :meth:`from_arrays` or read it with :func:`read_contacts`; the arrays are
    read-only.
    """

    directions: np.ndarray
    radius: float
    depth: np.ndarray
    hit: np.ndarray
    contacts: np.ndarray
    measured: bool = True

    @property
    def fingers(self) -> int:
        """Number of fingers F."""
        return int(self.directions.shape[0])

    @classmethod
    def from_arrays(
        cls,
        fingers: str | Any = "default",
        radius: float = 0.04,
        contacts: Any | None = None,
        depth: Any | None = None,
        hit: Any | None = None,
    ) -> Contacts:
        """Contacts from contact points or from depths (exactly one of the two).

        Args:
            fingers: ``"default"``, ``"ood"`` or an ``(F, 3)`` array of directions (as for
                :class:`mace.tasks.GraspTask`).
            radius: finger radius > 0.
            contacts: ``(F, 3)`` contact points, a NaN row where a finger missed; each must
                lie within ``radius`` of its finger's axis.
            depth: ``(F,)`` depths along the axes, NaN where a finger missed.
            hit: optional ``(F,)`` bool; where False the finger missed whatever the
                contacts / depth say there, where True they must be finite. Default: hit
                where the contact / depth is finite.

        Raises:
            InputError: a message starting with the argument's name (``contacts[2]: ...``).
        """
        from mace.tasks.grasp import finger_layout

        d = finger_layout(fingers)
        if not isinstance(fingers, str):
            # directions already of unit length are kept bit for bit (finger_layout would
            # renormalise them, off by an ulp), so that a written observation reads back
            # with the very directions it was written with
            raw, _ = float_array(fingers, "fingers", dtype=np.dtype(np.float64))
            unit = np.abs(np.linalg.norm(raw, axis=1) - 1.0) < 1e-12
            d[unit] = raw[unit]
        r = _validate.positive_real("radius", radius)
        f = d.shape[0]
        if (contacts is None) == (depth is None):
            got = "both" if contacts is not None else "neither"
            raise _validate.fail("contacts", "exactly one of contacts or depth", got)
        # the unit directions exactly as the Rust core normalises them, so that depths from
        # contact points equal the ones finger_contacts reports to the last bit
        n = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        du = d / n[:, None]
        if contacts is not None:
            c, _ = float_array(contacts, "contacts", dtype=np.dtype(np.float64))
            if c.shape != (f, 3):
                raise _validate.fail("contacts", f"shape ({f}, 3), one row per finger", c.shape)
            c = c.copy()
            h = _hits(hit, f, np.isfinite(c).all(axis=1))
            c[~h] = np.nan
            for i in np.flatnonzero(h):
                if not np.isfinite(c[i]).all():
                    raise _validate.fail(
                        f"contacts[{i}]", "3 finite numbers (a finger that hit)", c[i].tolist()
                    )
            depth_arr = c[:, 0] * du[:, 0] + c[:, 1] * du[:, 1] + c[:, 2] * du[:, 2]
            depth_arr[~h] = np.nan
            off = np.linalg.norm(np.nan_to_num(c - depth_arr[:, None] * du), axis=1)
            for i in np.flatnonzero(h & (off > r * (1 + 1e-6) + 1e-9)):
                raise _validate.fail(
                    f"contacts[{i}]",
                    f"a point at most the radius {r:g} from finger {i}'s axis "
                    f"(this one is {off[i]:.3g} from it)",
                    c[i].tolist(),
                )
            measured = True
        else:
            depth_arr, _ = float_array(depth, "depth", dtype=np.dtype(np.float64))
            if depth_arr.shape != (f,):
                raise _validate.fail(
                    "depth", f"shape ({f},), one depth per finger", depth_arr.shape
                )
            depth_arr = depth_arr.copy()
            h = _hits(hit, f, np.isfinite(depth_arr))
            depth_arr[~h] = np.nan
            for i in np.flatnonzero(h):
                if not math.isfinite(depth_arr[i]):
                    raise _validate.fail(
                        f"depth[{i}]", "a finite number (a finger that hit)", float(depth_arr[i])
                    )
            c = depth_arr[:, None] * du
            measured = False
        for a in (d, depth_arr, h, c):
            a.setflags(write=False)
        return cls(directions=d, radius=r, depth=depth_arr, hit=h, contacts=c, measured=measured)


def _hits(hit: Any | None, f: int, default: np.ndarray) -> np.ndarray:
    if hit is None:
        return default.copy()
    h = bool_array(hit, "hit")
    if h.shape != (f,):
        raise _validate.fail("hit", f"shape ({f},), one per finger", h.shape)
    return h.copy()


def read_contacts(path: str | Path) -> Contacts:
    """Read an observed grasp (see the module doc for the format) as :class:`Contacts`.

    Raises:
        ObservationError: a missing or malformed file, naming the field
            (``contacts.json: contacts[2]: expected 3 finite numbers or null, got [1, 2]``).
    """
    path = Path(path)
    doc, is_yaml = _load_document(path)
    _check_keys(path, doc, ("fingers", "radius", "contacts", "depths"))
    fingers: Any = doc.get("fingers", "default")
    if isinstance(fingers, str):
        if fingers not in ("default", "ood"):
            raise _bad(
                path, "fingers", "'default', 'ood' or a list of [dx, dy, dz]", _show(fingers)
            )
    elif isinstance(fingers, list) and fingers:
        fingers = [_numbers(path, f"fingers[{i}]", v, 3, is_yaml) for i, v in enumerate(fingers)]
        for i, v in enumerate(fingers):
            if not any(v):
                raise _bad(path, f"fingers[{i}]", "a direction of nonzero length", _show(v))
    else:
        raise _bad(path, "fingers", "'default', 'ood' or a list of [dx, dy, dz]", _show(fingers))
    from mace.tasks.grasp import finger_layout

    nf = finger_layout(fingers).shape[0] if isinstance(fingers, str) else len(fingers)
    radius = doc.get("radius", 0.04)
    r = _number(radius, is_yaml)
    if r is None or r <= 0:
        raise _bad(path, "radius", "a finite number > 0", _show(radius))
    has_c, has_d = "contacts" in doc, "depths" in doc
    if has_c == has_d:
        got = "both" if has_c else "neither"
        raise _bad(path, "contacts", "exactly one of the fields contacts or depths", got)
    key = "contacts" if has_c else "depths"
    entries = doc[key]
    if not isinstance(entries, list) or len(entries) != nf:
        got = f"a list of {len(entries)}" if isinstance(entries, list) else _show(entries)
        raise _bad(path, key, f"a list of {nf} entries (one per finger)", got)
    try:
        if has_c:
            pts = np.full((nf, 3), np.nan)
            for i, v in enumerate(entries):
                if v is not None:
                    pts[i] = _numbers(path, f"contacts[{i}]", v, 3, is_yaml, " or null")
            return Contacts.from_arrays(fingers, r, contacts=pts)
        depth = np.full(nf, np.nan)
        for i, v in enumerate(entries):
            if v is not None:
                x = _number(v, is_yaml)
                if x is None:
                    raise _bad(path, f"depths[{i}]", "a finite number or null", _show(v))
                depth[i] = x
        return Contacts.from_arrays(fingers, r, depth=depth)
    except ObservationError:
        raise
    except InputError as e:
        raise _from_input_error(path, e) from None


def write_contacts(path: str | Path, contacts: Contacts) -> Path:
    """Write :class:`Contacts` as the JSON :func:`read_contacts` reads (``.json``).

    Measured contacts are written as ``"contacts"``, depth-only observations as ``"depths"``;
    the layout as ``"default"`` / ``"ood"`` when it is one of them. Floats are written in
    full (``repr``), so the file reads back to the same arrays. Returns the path.
    """
    from mace.tasks.grasp import DEFAULT_FINGERS, OOD_FINGERS

    if not isinstance(contacts, Contacts):
        raise _validate.fail("contacts", "a mace.data.Contacts", type(contacts).__name__)
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise _validate.fail("path", "a file ending in .json", str(path))
    d = contacts.directions
    fingers: Any = d.tolist()
    if d.shape == DEFAULT_FINGERS.shape and np.array_equal(d, DEFAULT_FINGERS):
        fingers = "default"
    elif d.shape == OOD_FINGERS.shape and np.array_equal(d, OOD_FINGERS):
        fingers = "ood"
    doc: dict[str, Any] = {"fingers": fingers, "radius": contacts.radius}
    if contacts.measured:
        doc["contacts"] = [
            c.tolist() if h else None for c, h in zip(contacts.contacts, contacts.hit, strict=True)
        ]
    else:
        doc["depths"] = [
            float(x) if h else None for x, h in zip(contacts.depth, contacts.hit, strict=True)
        ]
    key = "contacts" if contacts.measured else "depths"
    head = ",\n".join(f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in doc.items() if k != key)
    rows = ",\n".join(f"    {json.dumps(v)}" for v in doc[key])
    path.write_text(f"{{\n{head},\n  {json.dumps(key)}: [\n{rows}\n  ]\n}}\n", encoding="utf-8")
    return path


# --- scenes -----------------------------------------------------------------------------------


def read_scene(path: str | Path) -> Scene:
    """Read an obstacle scene (see the module doc for the format) as a :class:`mace.tasks.Scene`,
    with the Panda placed at ``base_position`` (default
    :data:`mace.tasks.scenes.BASE_POSITION`, where the paper's scenes put it).

    Raises:
        ObservationError: a missing or malformed file, naming the field
            (``scene.yaml: boxes[1].size: expected 3 finite numbers, got [0.1, 0.2]``).
    """
    from mace.collision import Box
    from mace.robots import Panda
    from mace.tasks.scenes import BASE_POSITION, Scene

    path = Path(path)
    doc, is_yaml = _load_document(path)
    _check_keys(path, doc, ("name", "target", "base_position", "boxes"))
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise _bad(path, "name", "a non-empty string", _show(name))
    target = np.array(_numbers(path, "target", doc.get("target", _MISSING), 3, is_yaml))
    target.setflags(write=False)
    base = tuple(
        _numbers(path, "base_position", doc.get("base_position", list(BASE_POSITION)), 3, is_yaml)
    )
    raw_boxes = doc.get("boxes", [])
    if raw_boxes is None:
        raw_boxes = []
    if not isinstance(raw_boxes, list):
        raise _bad(path, "boxes", "a list of boxes", _show(raw_boxes))
    boxes = []
    for i, b in enumerate(raw_boxes):
        where = f"boxes[{i}]"
        if not isinstance(b, dict):
            raise _bad(path, where, "a mapping with center and size", _show(b))
        _check_keys(path, b, ("center", "size", "quat_xyzw"), where)
        center = _numbers(path, f"{where}.center", b.get("center", _MISSING), 3, is_yaml)
        size = _numbers(path, f"{where}.size", b.get("size", _MISSING), 3, is_yaml)
        if min(size) <= 0:
            raise _bad(
                path, f"{where}.size", "3 finite numbers > 0 (full edge lengths)", _show(b["size"])
            )
        quat = _numbers(
            path, f"{where}.quat_xyzw", b.get("quat_xyzw", [0.0, 0.0, 0.0, 1.0]), 4, is_yaml
        )
        if math.sqrt(sum(q * q for q in quat)) < 1e-12:
            raise _bad(
                path,
                f"{where}.quat_xyzw",
                "a quaternion (x, y, z, w) of nonzero norm",
                _show(b["quat_xyzw"]),
            )
        try:
            boxes.append(Box(center, size, quat))
        except InputError as e:
            raise ObservationError(f"{path}: {where}.{e}", str(path), where) from None
    return Scene(name=name, obstacles=boxes, target=target, robot=Panda(base_position=base))

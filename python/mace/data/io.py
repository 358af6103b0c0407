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

import ast
import io
import json
import math
import numbers
import re
import reprlib
import struct
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mace import _files, _validate
from mace._arrays import bool_array, float_array
from mace._fingers import DEFAULT_FINGERS, OOD_FINGERS, finger_layout
from mace.errors import InputError, ObservationError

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
_DOC_SUFFIXES = (".json", ".yaml", ".yml")
_MISSING: Any = object()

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
_HEADER_BYTES = 1 << 20  # PCD / PLY / OFF headers: at most 1 MiB
_BLOCK = 1 << 22  # text is parsed 4 MiB at a time; a longer line is refused


class LargeCloudWarning(UserWarning):
    """:func:`read_cloud` returned a cloud of more than :data:`LARGE_CLOUD` points whole
    (pass ``max_points`` to subsample it)."""


# --- errors -----------------------------------------------------------------------------------

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict = 3, 12, 12, 6
_REPR.maxstring, _REPR.maxlong, _REPR.maxother = 60, 40, 60


def _show(value: Any, limit: int = 80) -> str:
    """A short repr of a value for a message (bounded work, whatever its size)."""
    if value is _MISSING:
        return "nothing (the field is missing)"
    text = _REPR.repr(value)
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


def _problem(path: Path, e: _files.FileProblem) -> ObservationError:
    return _bad(path, e.field, e.expected, e.got)


def _read_file(path: Path, limit: int) -> bytes:
    """A regular file of at most ``limit`` bytes (a FIFO or a device refused unopened)."""
    try:
        return _files.read_regular(path, limit)
    except _files.FileProblem as e:
        raise _problem(path, e) from None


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


def _stack_xyz(columns: list[np.ndarray]) -> np.ndarray:
    """``(n, 3)`` of three columns: float32 when that holds them exactly (floats of at most
    4 bytes, integers of at most 4 bytes: rounded once, as through float64), float64 else."""
    exact = all(c.dtype.itemsize <= 4 and c.dtype.kind in "fiu" for c in columns)
    out = np.empty((columns[0].shape[0], 3), dtype=np.float32 if exact else np.float64)
    for i, c in enumerate(columns):
        out[:, i] = c
    return out


def _too_many(path: Path, field: str, what: str, limit: int, got: Any) -> ObservationError:
    return _bad(path, field, f"at most {limit:,} {what}", f"{got}")


# --- text: lines of numbers, parsed a block at a time ------------------------------------------

_WS = np.zeros(256, dtype=bool)
_WS[[9, 10, 11, 12, 13, 32]] = True  # what bytes.split() splits on
_COMMENT = re.compile(rb"#[^\n]*")


@dataclass
class _Lines:
    """The non-blank lines of a block of text: each one's number, its count of numbers and
    where they start in ``values`` (every number of the block, in order)."""

    values: np.ndarray
    count: np.ndarray
    start: np.ndarray
    lineno: np.ndarray
    block: bytes
    first: int

    def __len__(self) -> int:
        return int(self.count.shape[0])

    def text(self, i: int) -> str:
        """Line ``i`` (of these) as text, for a message."""
        k = int(self.lineno[i]) - self.first
        line = self.block.split(b"\n", k + 1)[k]
        return _show(line.decode("utf-8", errors="replace").strip(), 60)

    def sub(self, i: int, j: int) -> _Lines:
        return _Lines(
            self.values,
            self.count[i:j],
            self.start[i:j],
            self.lineno[i:j],
            self.block,
            self.first,
        )

    def columns(self, index: Any) -> np.ndarray:
        """``(len, len(index))`` numbers at ``index`` (positions within each line)."""
        idx = np.asarray(index, dtype=np.int64)
        c = self.count
        if len(c) and (c == c[0]).all():
            table = self.values[self.start[0] : self.start[0] + len(c) * int(c[0])]
            return table.reshape(len(c), int(c[0]))[:, idx]
        return self.values[self.start[:, None] + idx]


def _split_blocks(data: bytes | memoryview, start: int = 0) -> Iterator[bytes]:
    for i in range(start, len(data), _BLOCK):
        yield bytes(data[i : i + _BLOCK])


def _file_blocks(path: Path, limit: int) -> Iterator[bytes]:
    """The blocks of a regular file, FileProblem as ObservationError."""
    blocks = _files.read_chunks(path, limit, _BLOCK)
    try:
        yield from blocks
    except _files.FileProblem as e:
        raise _problem(path, e) from None
    finally:
        blocks.close()


def _line_blocks(path: Path, blocks: Iterable[bytes], first: int) -> Iterator[tuple[bytes, int]]:
    """Blocks of whole lines, each with the number of its first line (a line longer than
    the block size is refused)."""
    rest = b""
    line = first
    for block in blocks:
        data = rest + block if rest else block
        cut = data.rfind(b"\n") + 1
        if cut == 0:
            rest = data
        else:
            yield data[:cut], line
            line += data.count(b"\n", 0, cut)
            rest = data[cut:]
        if len(rest) > _BLOCK:
            raise _bad(path, f"line {line}", f"a line of at most {_BLOCK:,} bytes", "a longer one")
    if rest:
        yield rest, line


def _parse_lines(
    path: Path, block: bytes, first: int, expected: str, *, comments: bool, commas: bool
) -> _Lines:
    """The numbers of a block of lines; a word that is not a number is refused, naming its
    line. Read by the Rust core in one pass (or, vectorised, by numpy and a byte mask)."""
    if not block.isascii():
        try:
            block.decode("utf-8")
        except UnicodeDecodeError as e:
            raise _bad(path, None, "a UTF-8 text file", f"undecodable bytes ({e.reason})") from e
    from mace import _core

    fast = getattr(_core, "parse_number_lines", None)
    if fast is not None:  # the Rust core's parser (~20 ns a number)
        numbers, count, index, bad = fast(block, comments, commas)
        if bad >= 0:
            line = block.split(b"\n", bad + 1)[bad]
            got = _show(line.decode("utf-8", errors="replace").strip(), 60)
            raise _bad(path, f"line {first + bad}", expected, got)
        return _Lines(numbers, count, np.cumsum(count) - count, index + first, block, first)
    # an extension built before the parser was added: numpy's (~0.3 us a number)
    if comments and b"#" in block:
        block = _COMMENT.sub(b"", block)
    if commas and b"," in block:
        block = block.replace(b",", b" ")
    b = np.frombuffer(block, dtype=np.uint8)
    ws = _WS[b]
    starts = ~ws
    starts[1:] &= ws[:-1]
    tokens = np.flatnonzero(starts)
    del ws, starts
    line_of = np.searchsorted(np.flatnonzero(b == 10), tokens)
    if len(tokens):
        brk = np.flatnonzero(line_of[1:] != line_of[:-1]) + 1
        begin = np.concatenate(([0], brk))
        count = np.diff(np.concatenate((begin, [len(tokens)])))
        lineno = line_of[begin] + first
    else:
        begin = count = lineno = np.zeros(0, dtype=np.int64)
    values: np.ndarray | None = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)  # numpy < 2.3: a warning
            values = np.fromstring(block, dtype=np.float64, sep=" ")  # type: ignore[call-overload]
    except (ValueError, DeprecationWarning):
        values = None
    if values is None or values.shape[0] != len(tokens):
        values = _parse_slowly(path, block, first, expected)
    return _Lines(values, count, begin, lineno, block, first)


def _parse_slowly(path: Path, block: bytes, first: int, expected: str) -> np.ndarray:
    """The numbers of a block the fast parser would not read: the first line with a word
    that is not a number is refused."""
    out: list[float] = []
    for k, line in enumerate(block.split(b"\n")):
        for word in line.split():
            try:
                out.append(float(word))
            except ValueError:
                got = _show(line.decode("utf-8", errors="replace").strip(), 60)
                raise _bad(path, f"line {first + k}", expected, got) from None
    return np.array(out, dtype=np.float64)


class _Section:
    """A run of ``rows`` lines that ``take`` checks and reads (a PLY element, OFF vertices)."""

    def __init__(self, name: str, rows: int, take: Callable[[_Lines], None]) -> None:
        self.name, self.rows, self.take = name, rows, take


def _read_sections(
    path: Path,
    blocks: Iterable[tuple[bytes, int]],
    sections: list[_Section],
    expected: str,
    *,
    comments: bool,
) -> None:
    """Feed the non-blank lines of ``blocks`` to the sections in turn, each exactly its
    ``rows`` lines; more lines, or fewer, are refused."""
    k, done = 0, 0
    for block, first in blocks:
        lines = _parse_lines(path, block, first, expected, comments=comments, commas=False)
        i = 0
        while i < len(lines):
            while k < len(sections) and done == sections[k].rows:
                k, done = k + 1, 0
            if k == len(sections):
                raise _bad(
                    path,
                    f"line {int(lines.lineno[i])}",
                    "the end of the file (after the rows the header counts)",
                    lines.text(i),
                )
            n = min(len(lines) - i, sections[k].rows - done)
            sections[k].take(lines.sub(i, i + n))
            i += n
            done += n
    while k < len(sections) and done == sections[k].rows:
        k, done = k + 1, 0
    if k < len(sections):
        s = sections[k]
        raise _bad(
            path, s.name, f"{s.rows:,} rows (the header's count)", f"{done:,} (the file ends)"
        )


def _read_text_cloud(path: Path, suffix: str) -> np.ndarray:
    header = suffix == ".csv"
    want = "3 numbers x y z first"
    parts: list[np.ndarray] = []
    total = 0
    for block, first in _line_blocks(path, _file_blocks(path, MAX_CLOUD_BYTES), 1):
        if header:
            block, header = _drop_csv_header(block)
        lines = _parse_lines(path, block, first, want, comments=True, commas=True)
        if not len(lines):
            continue
        short = lines.count < 3
        if short.any():
            i = int(np.argmax(short))
            raise _bad(path, f"line {int(lines.lineno[i])}", want, lines.text(i))
        total += len(lines)
        if total > MAX_POINTS:
            raise _too_many(
                path, "points", "points (MAX_POINTS)", MAX_POINTS, f"more (line {lines.lineno[-1]})"
            )
        parts.append(np.array(lines.columns([0, 1, 2])))
    if not parts:
        return np.zeros((0, 3))
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def _drop_csv_header(block: bytes) -> tuple[bytes, bool]:
    """A block with its first non-blank line blanked if it is not 3 numbers (a header such
    as ``x,y,z``), and whether the first non-blank line is still to come."""
    pos = 0
    while pos < len(block):
        end = block.find(b"\n", pos)
        end = len(block) if end < 0 else end
        words = block[pos:end].split(b"#", 1)[0].replace(b",", b" ").split()
        if words:
            try:
                if len(words) < 3:
                    raise ValueError
                [float(w) for w in words[:3]]
            except ValueError:
                return block[:pos] + b" " * (end - pos) + block[end:], False
            return block, False
        pos = end + 1
    return block, True


# --- PCD ----------------------------------------------------------------------------------------

_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT")
_PCD_TYPES = {"F": (2, 4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}


def _pcd_ints(path: Path, header: dict[str, list[str]], key: str, fields: int = 0) -> list[int]:
    """The integers of a header line: one per field, or a single one (``fields`` 0)."""
    words = header[key]
    try:
        vals = [int(w) for w in words if len(w) <= 20]
    except ValueError:
        vals = []
    n = fields or 1
    if len(vals) != n or min(vals) < 0:
        want = f"{n} integers ≥ 0 (one per field)" if fields else "an integer ≥ 0"
        raise _bad(path, key, want, _show(" ".join(words), 60))
    return vals


def _read_pcd(path: Path, data: bytes) -> np.ndarray:
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        nl = data.find(b"\n", pos, _HEADER_BYTES)
        if nl < 0 and (len(data) > _HEADER_BYTES or pos >= len(data)):
            raise _bad(
                path,
                "DATA",
                f"a PCD header ending in a DATA line within {_HEADER_BYTES:,} bytes",
                "none",
            )
        line_bytes = data[pos:] if nl < 0 else data[pos:nl]
        line = line_bytes.decode("ascii", errors="replace").strip()
        pos = len(data) if nl < 0 else nl + 1
        if line and not line.startswith("#"):
            words = line.split()
            key = words[0].upper()
            if key != "DATA" and key not in _PCD_KEYS + ("POINTS",):
                raise _bad(
                    path, "header", "a PCD header (VERSION, FIELDS, ..., DATA)", _show(line, 60)
                )
            if key in header:
                raise _bad(path, key, "one such line in the header", "two")
            header[key] = words[1:]
            if key == "DATA":
                break
        if nl < 0:
            raise _bad(path, "DATA", "a PCD header ending in a DATA line", "none")
    body = memoryview(data)[pos:]
    for key in ("FIELDS", "SIZE", "TYPE"):
        if key not in header:
            raise _bad(path, key, "a PCD header line", "nothing (the line is missing)")
    fields = header["FIELDS"]
    nf = len(fields)
    sizes = _pcd_ints(path, header, "SIZE", nf)
    counts = _pcd_ints(path, header, "COUNT", nf) if "COUNT" in header else [1] * nf
    types = [t.upper() for t in header["TYPE"]]
    if len(types) != nf:
        raise _bad(path, "TYPE", f"{nf} types (one per field)", _show(" ".join(header["TYPE"]), 60))
    for name, t, s in zip(fields, types, sizes, strict=True):
        if t not in _PCD_TYPES or s not in _PCD_TYPES[t]:
            raise _bad(
                path, "TYPE", f"F (2, 4, 8), I or U (1, 2, 4, 8) for field {name}", f"{t}{s}"
            )
    for axis in "xyz":
        if axis not in fields:
            raise _bad(path, "FIELDS", "x, y and z among the fields", _show(" ".join(fields), 60))
        if counts[fields.index(axis)] != 1:
            raise _bad(path, "COUNT", f"1 for field {axis}", str(counts[fields.index(axis)]))
    n = None
    if "WIDTH" in header:
        n = _pcd_ints(path, header, "WIDTH")[0] * (
            _pcd_ints(path, header, "HEIGHT")[0] if "HEIGHT" in header else 1
        )
    if "POINTS" in header:
        points = _pcd_ints(path, header, "POINTS")[0]
        if n is not None and points != n:
            raise _bad(path, "POINTS", f"WIDTH × HEIGHT = {n} points", str(points))
        n = points
    if n is None:
        raise _bad(path, "POINTS", "a POINTS (or WIDTH) line", "nothing (the line is missing)")
    if n > MAX_POINTS:
        raise _too_many(path, "POINTS", "points (MAX_POINTS)", MAX_POINTS, n)
    if n == 0:
        raise _bad(path, "points", "at least one point", "none (POINTS 0)")
    mode = (header["DATA"] or [""])[0].lower()
    cols = [fields.index(a) for a in "xyz"]
    itemsize = sum(s * c for s, c in zip(sizes, counts, strict=True))  # ≥ 3: x, y, z
    if mode == "ascii":
        return _pcd_ascii(path, data, pos, data[:pos].count(b"\n"), n, fields, counts, cols)
    if mode not in ("binary", "binary_compressed"):
        raise _bad(
            path, "DATA", "ascii, binary or binary_compressed", _show(" ".join(header["DATA"]), 60)
        )
    dtypes = [np.dtype(f"<{t.lower()}{s}") for t, s in zip(types, sizes, strict=True)]
    if mode == "binary":
        need = n * itemsize
        if len(body) < need:
            raise _bad(
                path,
                "DATA",
                f"{need:,} bytes of binary data ({n:,} points of {itemsize} bytes)",
                f"{len(body):,} bytes",
            )
        if len(body) - need >= itemsize:
            raise _bad(
                path,
                "DATA",
                f"{need:,} bytes of binary data ({n:,} points of {itemsize} bytes, POINTS {n})",
                f"{len(body):,} bytes (more points than the header counts)",
            )
        rec = np.dtype(
            [
                (f"f{i}", dt, (c,)) if c > 1 else (f"f{i}", dt)
                for i, (dt, c) in enumerate(zip(dtypes, counts, strict=True))
            ]
        )
        arr = np.frombuffer(body, dtype=rec, count=n)
        return _stack_xyz([arr[f"f{i}"] for i in cols])
    if len(body) < 8:
        raise _bad(path, "DATA", "the sizes of the compressed data (8 bytes)", f"{len(body)} bytes")
    csize, usize = struct.unpack("<II", body[:8])
    if usize != n * itemsize:
        raise _bad(
            path,
            "DATA",
            f"{n * itemsize:,} uncompressed bytes ({n:,} points of {itemsize} bytes)",
            f"{usize:,}",
        )
    if len(body) < 8 + csize:
        raise _bad(path, "DATA", f"{csize:,} bytes of compressed data", f"{len(body) - 8:,} bytes")
    if usize > 90 * csize + 64:  # LZF expands 88 times at most
        raise _bad(
            path, "DATA", f"at most {90 * csize + 64:,} bytes from {csize:,} of LZF", f"{usize:,}"
        )
    try:
        raw = _lzf(bytes(body[8 : 8 + csize]), usize)
    except ValueError as e:
        raise _bad(path, "DATA", "valid LZF-compressed data", f"corrupt data ({e})") from None
    if len(raw) != usize:
        raise _bad(path, "DATA", f"{usize:,} bytes once decompressed", f"{len(raw):,}")
    columns = []
    offset = 0
    for dt, c in zip(dtypes, counts, strict=True):  # field-major ("structure of arrays")
        columns.append(np.frombuffer(raw, dtype=dt, count=n * c, offset=offset).reshape(n, c))
        offset += n * c * dt.itemsize
    return _stack_xyz([columns[i][:, 0] for i in cols])


def _pcd_ascii(
    path: Path,
    data: bytes,
    pos: int,
    header_lines: int,
    n: int,
    fields: list[str],
    counts: list[int],
    cols: list[int],
) -> np.ndarray:
    total = sum(counts)
    offsets = [sum(counts[:i]) for i in range(len(counts))]
    want = f"{total} numbers ({' '.join(fields)})"
    parts: list[np.ndarray] = []
    got = 0
    for block, first in _line_blocks(path, _split_blocks(data, pos), header_lines + 1):
        lines = _parse_lines(path, block, first, want, comments=False, commas=False)
        bad = lines.count != total
        if bad.any():
            i = int(np.argmax(bad))
            raise _bad(path, f"line {int(lines.lineno[i])}", want, lines.text(i))
        got += len(lines)
        if got > n:
            raise _bad(path, "DATA", f"{n:,} lines of points (POINTS {n})", "more lines")
        if len(lines):
            parts.append(np.array(lines.columns([offsets[i] for i in cols])))
    if got != n:
        raise _bad(path, "DATA", f"{n:,} lines of points (POINTS {n})", f"{got:,} lines")
    return np.concatenate(parts)


def _lzf(src: bytes, size: int) -> np.ndarray | bytes:
    """An LZF stream decoded into at most ``size`` bytes (the Rust core's decoder)."""
    from mace import _core

    decode = getattr(_core, "lzf_decompress", None)
    if decode is None:  # an extension built before the decoder was added
        return _lzf_decompress_py(src, size)
    return decode(src, size)


def _lzf_decompress(src: bytes, size: int) -> bytes:
    """Decode an LZF stream (liblzf's format, as PCL's ``binary_compressed`` writes it) into
    at most ``size`` bytes; ValueError on a corrupt stream."""
    out = _lzf(src, size)
    return out if isinstance(out, bytes) else out.tobytes()


def _lzf_decompress_py(src: bytes, size: int) -> bytes:
    """The pure-Python decoder (slow: ~20 s for 100 MB), used only when the extension
    lacks ``lzf_decompress``."""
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


# --- meshes -------------------------------------------------------------------------------------


def _sample_mesh(
    path: Path, vertices: np.ndarray, faces: np.ndarray, count: int, seed: int
) -> np.ndarray:
    """``count`` points on the surface of a mesh whose face indices are already in range."""
    import trimesh

    if not np.isfinite(vertices).all():
        i = int(np.flatnonzero(~np.isfinite(vertices).all(axis=1))[0])
        raise _bad(path, f"vertices[{i}]", "finite x y z", str(vertices[i].tolist()))
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    with np.errstate(over="ignore", invalid="ignore"):
        area = float(mesh.area)
    if not (math.isfinite(area) and area > 0):
        raise _bad(path, "faces", "a surface of nonzero, finite area to sample", f"area {area}")
    samples, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(samples, dtype=np.float64)


def _check_faces(path: Path, field: str, faces: np.ndarray, nv: int) -> None:
    """Vertex indices of ``faces`` (rows of a face element) in ``0 .. nv - 1``."""
    if faces.size == 0:
        return
    bad = ((faces < 0) | (faces >= nv)).any(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise _bad(
            path,
            field,
            f"vertex indices in 0 .. {nv - 1} (there are {nv} vertices)",
            f"a face {_show(faces[i].tolist())}",
        )


def _fan(polygons: list[np.ndarray]) -> np.ndarray:
    """Triangles of polygons (a fan from each one's first vertex), ``(T, 3)`` int64."""
    tris = []
    for poly in polygons:  # (n, k) arrays of k-gons
        k = poly.shape[1]
        for j in range(1, k - 1):
            tris.append(poly[:, [0, j, j + 1]])
    if not tris:
        return np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(tris).astype(np.int64)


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


# --- PLY ----------------------------------------------------------------------------------------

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
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
_FACE_LISTS = ("vertex_indices", "vertex_index")


@dataclass
class _PlyProperty:
    name: str
    type: str  # numpy type code, no byte order
    count: str | None = None  # list properties: the type of the count


@dataclass
class _PlyElement:
    name: str
    rows: int
    props: list[_PlyProperty]

    @property
    def field(self) -> str:
        return f"element {self.name}"


def _ply_header(path: Path, data: bytes) -> tuple[str, list[_PlyElement], int]:
    """The format, the elements and where the body starts."""
    if not re.match(rb"ply[ \t\r]*\n", data[:16]):
        raise _bad(path, None, "a PLY file (a first line 'ply')", _show(data[:16]))
    m = re.compile(rb"\nend_header[ \t\r]*(\n|$)").search(data, 0, _HEADER_BYTES)
    if m is None:
        raise _bad(
            path,
            "header",
            f"a PLY header ending in end_header within {_HEADER_BYTES:,} bytes",
            "none",
        )
    fmt: str | None = None
    elements: list[_PlyElement] = []
    lines = data[: m.start()].decode("ascii", errors="replace").split("\n")
    for lineno, raw in enumerate(lines[1:], 2):
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        key, where = words[0], f"line {lineno}"
        if key == "format":
            if fmt is not None or len(words) != 3 or words[1] not in _PLY_FORMATS:
                raise _bad(
                    path,
                    "format",
                    f"one line 'format {' | '.join(_PLY_FORMATS)} 1.0'",
                    _show(raw, 60),
                )
            fmt = words[1]
        elif key == "element":
            if len(words) != 3 or not re.fullmatch(r"[0-9]{1,20}", words[2]):
                field = f"element {words[1]}" if len(words) > 1 else where
                raise _bad(path, field, "'element <name> <count ≥ 0>'", _show(raw.strip(), 60))
            if any(e.name == words[1] for e in elements):
                raise _bad(path, f"element {words[1]}", "one element of that name", "two")
            elements.append(_PlyElement(words[1], int(words[2]), []))
        elif key == "property":
            if not elements:
                raise _bad(path, where, "a property after an element line", _show(raw.strip(), 60))
            el = elements[-1]
            if len(words) == 5 and words[1] == "list":
                count, item, name = _PLY_TYPES.get(words[2]), _PLY_TYPES.get(words[3]), words[4]
                if count is None or count[0] == "f" or item is None:
                    raise _bad(
                        path,
                        where,
                        "'property list <int type> <type> <name>'",
                        _show(raw.strip(), 60),
                    )
                prop = _PlyProperty(name, item, count)
            elif len(words) == 3 and words[1] in _PLY_TYPES:
                prop = _PlyProperty(words[2], _PLY_TYPES[words[1]])
            else:
                raise _bad(path, where, "'property <type> <name>'", _show(raw.strip(), 60))
            if any(p.name == prop.name for p in el.props):
                raise _bad(path, el.field, f"one property {prop.name}", "two")
            el.props.append(prop)
        else:
            raise _bad(
                path,
                where,
                "a PLY header line (format, element, property, comment)",
                _show(raw.strip(), 60),
            )
    if fmt is None:
        raise _bad(path, "format", "a format line", "nothing (the line is missing)")
    for el in elements:
        if not el.props and el.rows:
            raise _bad(path, el.field, "at least one property", "none")
    return fmt, elements, m.end()


def _ply_plan(path: Path, elements: list[_PlyElement]) -> tuple[_PlyElement, _PlyElement | None]:
    """The vertex element (with x, y, z) and the face element (with its index list), if any,
    both within the limits."""
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise _bad(path, "element vertex", "a vertex element", "nothing (the element is missing)")
    for axis in "xyz":
        prop = next((p for p in vertex.props if p.name == axis), None)
        if prop is None or prop.count is not None:
            raise _bad(path, "element vertex", f"a property {axis} (a number)", "none")
    lists = [p.name for p in vertex.props if p.count is not None]
    if lists:
        raise _bad(path, "element vertex", "properties that are numbers", f"a list {lists[0]}")
    if vertex.rows > MAX_POINTS:
        raise _too_many(path, "element vertex", "vertices (MAX_POINTS)", MAX_POINTS, vertex.rows)
    face = next((e for e in elements if e.name == "face"), None)
    if face is not None:
        lst = next((p for p in face.props if p.name in _FACE_LISTS), None)
        if lst is None or lst.count is None or lst.type[0] == "f":
            raise _bad(path, "element face", "a property list of vertex_indices (integers)", "none")
        if face.rows > MAX_FACES:
            raise _too_many(path, "element face", "faces (MAX_FACES)", MAX_FACES, face.rows)
    return vertex, face


def _read_ply(path: Path, data: bytes, count: int, seed: int) -> np.ndarray:
    fmt, elements, body = _ply_header(path, data)
    vertex, face = _ply_plan(path, elements)
    if fmt == "ascii":
        xyz, polygons = _ply_ascii(path, data, body, elements, vertex, face)
    else:
        xyz, polygons = _ply_binary(
            path, data, body, "<" if "little" in fmt else ">", elements, vertex, face
        )
    if face is None or face.rows == 0:
        return xyz
    for p in polygons:
        if p.shape[1] < 3:
            raise _bad(
                path, "element face", "faces of at least 3 vertices", f"a face of {p.shape[1]}"
            )
        _check_faces(path, "element face", p, xyz.shape[0])
    return _sample_mesh(path, xyz, _fan(polygons), count, seed)


def read_ply_vertices(path: str | Path) -> np.ndarray:
    """The ``(N, 3)`` float32 ``x, y, z`` of a PLY file's ``vertex`` element (faces are
    checked, not sampled), read as :func:`read_cloud` reads a PLY: a regular file of at most
    :data:`MAX_CLOUD_BYTES`, every count bounded by the file's size."""
    path = Path(path)
    data = _read_file(path, MAX_CLOUD_BYTES)
    fmt, elements, body = _ply_header(path, data)
    vertex, face = _ply_plan(path, elements)
    if fmt == "ascii":
        xyz, _ = _ply_ascii(path, data, body, elements, vertex, face)
    else:
        order = "<" if "little" in fmt else ">"
        xyz, _ = _ply_binary(path, data, body, order, elements, vertex, face)
    return np.ascontiguousarray(xyz, dtype=np.float32)


def _ply_ascii(
    path: Path,
    data: bytes,
    body: int,
    elements: list[_PlyElement],
    vertex: _PlyElement,
    face: _PlyElement | None,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """ASCII PLY: each row of each element on a line of its own (as every writer does)."""
    xyz: list[np.ndarray] = []
    polygons: list[np.ndarray] = []
    xyz_at = [next(i for i, p in enumerate(vertex.props) if p.name == a) for a in "xyz"]

    def taker(el: _PlyElement) -> Callable[[_Lines], None]:
        lists = [i for i, p in enumerate(el.props) if p.count is not None]
        want = f"a row of element {el.name} ({' '.join(p.name for p in el.props)})"

        def take(lines: _Lines) -> None:
            if not lists:  # scalars only: exactly one number each
                bad = lines.count != len(el.props)
                if bad.any():
                    i = int(np.argmax(bad))
                    raise _bad(path, f"line {int(lines.lineno[i])}", want, lines.text(i))
                if el is vertex:
                    xyz.append(np.array(lines.columns(xyz_at)))
                return
            if len(lists) == 1:  # one list: its length is what the line has beyond the rest
                at = lists[0]
                k = lines.count - len(el.props)  # items of the list on each line
                at_n = np.minimum(lines.start + at, len(lines.values) - 1)
                n = np.where(k >= 0, lines.values[at_n], -1.0)
                bad = (k < 0) | (n != k)
                if bad.any():
                    i = int(np.argmax(bad))
                    raise _bad(path, f"line {int(lines.lineno[i])}", want, lines.text(i))
                if el is face:
                    for size in np.unique(k):
                        rows = k == size
                        sub = lines.sub(0, len(lines))
                        sub.count, sub.start = lines.count[rows], lines.start[rows]
                        sub.lineno = lines.lineno[rows]
                        idx = sub.values[sub.start[:, None] + at + 1 + np.arange(size)]
                        polygons.append(_indices(path, sub, idx))
                return
            for i in range(len(lines)):  # several lists: walk each row
                pos, end = int(lines.start[i]), int(lines.start[i] + lines.count[i])
                for p in el.props:
                    if p.count is None:
                        pos += 1
                        continue
                    m = float(lines.values[pos]) if pos < end else -1.0
                    if not (0 <= m <= end - pos - 1 and m == int(m)):
                        raise _bad(path, f"line {int(lines.lineno[i])}", want, lines.text(i))
                    if el is face and p.name in _FACE_LISTS:
                        idx = lines.values[pos + 1 : pos + 1 + int(m)][None, :]
                        polygons.append(_indices(path, lines.sub(i, i + 1), idx))
                    pos += 1 + int(m)
                if pos != end:
                    raise _bad(path, f"line {int(lines.lineno[i])}", want, lines.text(i))

        return take

    sections = [_Section(el.field, el.rows, taker(el)) for el in elements]
    first = data[:body].count(b"\n") + 1
    _read_sections(
        path,
        _line_blocks(path, _split_blocks(data, body), first),
        sections,
        "numbers",
        comments=False,
    )
    out = np.concatenate(xyz) if xyz else np.zeros((0, 3))
    return out, polygons


def _indices(path: Path, lines: _Lines, idx: np.ndarray) -> np.ndarray:
    """Face indices read as floats: integers, or the line is refused."""
    ok = (idx == np.floor(idx)).all(axis=1) & (np.abs(idx) < 2**53).all(axis=1)
    if not ok.all():
        i = int(np.argmax(~ok))
        raise _bad(path, f"line {int(lines.lineno[i])}", "integer vertex indices", lines.text(i))
    return idx.astype(np.int64)


def _ply_binary(
    path: Path,
    data: bytes,
    pos: int,
    order: str,
    elements: list[_PlyElement],
    vertex: _PlyElement,
    face: _PlyElement | None,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Binary PLY: each element's rows, their size checked against the bytes left before
    anything is read; the file must end with the last row."""
    xyz = np.zeros((0, 3))
    polygons: list[np.ndarray] = []
    buf = memoryview(data)
    for el in elements:
        left = len(data) - pos
        if el.rows == 0:
            continue
        scalars = [(f"p{i}", order + p.type) for i, p in enumerate(el.props) if p.count is None]
        lists = [i for i, p in enumerate(el.props) if p.count is not None]
        short = _bad(
            path, el.field, f"{el.rows:,} rows (the header's count)", f"{left:,} bytes, too few"
        )
        if not lists:
            rec = np.dtype(scalars)
            if el.rows * rec.itemsize > left:
                raise short
            arr = np.frombuffer(buf, dtype=rec, count=el.rows, offset=pos)
            pos += el.rows * rec.itemsize
            if el is vertex:
                names = [
                    f"p{next(i for i, p in enumerate(el.props) if p.name == a)}" for a in "xyz"
                ]
                xyz = _stack_xyz([arr[n] for n in names])
            continue
        # the smallest row (every list empty) must fit, for every row
        least = sum(np.dtype(p.count if p.count else p.type).itemsize for p in el.props)
        if el.rows * least > left:
            raise short
        rows = _ply_uniform(path, buf, pos, order, el, left)
        if rows is None:
            rows = _ply_walk(path, buf, pos, order, el, left)
        arr_list, pos = rows
        if el is face:
            polygons.extend(arr_list)
    if data[pos:].strip(b" \t\r\n\x00"):
        raise _bad(
            path,
            elements[-1].field if elements else "header",
            "the end of the file after the rows the header counts",
            f"{len(data) - pos:,} more bytes",
        )
    return xyz, polygons


def _ply_row_dtype(el: _PlyElement, order: str, k: int) -> np.dtype:
    fields: list[Any] = []
    for i, p in enumerate(el.props):
        if p.count is None:
            fields.append((f"p{i}", order + p.type))
        else:
            fields.append((f"n{i}", order + p.count))
            if k:
                fields.append((f"p{i}", order + p.type, (k,)))
    return np.dtype(fields)


def _ply_uniform(
    path: Path, buf: memoryview, pos: int, order: str, el: _PlyElement, left: int
) -> tuple[list[np.ndarray], int] | None:
    """The rows of an element with lists that all have the first row's length (the common
    case, read at once), or None when they do not."""
    lists = [i for i, p in enumerate(el.props) if p.count is not None]
    head = _ply_row_dtype(el, order, 0)
    first = np.frombuffer(buf, dtype=head, count=1, offset=pos)  # fits: checked by the caller
    ks = {int(first[f"n{i}"][0]) for i in lists}
    if len(ks) != 1:
        return None
    k = ks.pop()
    if k < 0 or k * sum(np.dtype(el.props[i].type).itemsize for i in lists) > left:
        return None
    rec = _ply_row_dtype(el, order, k)
    if el.rows * rec.itemsize > left:
        return None
    arr = np.frombuffer(buf, dtype=rec, count=el.rows, offset=pos)
    if not all((arr[f"n{i}"] == k).all() for i in lists):
        return None
    out: list[np.ndarray] = []
    if el.name == "face":
        at = next(i for i in lists if el.props[i].name in _FACE_LISTS)
        out.append(
            arr[f"p{at}"].astype(np.int64).reshape(el.rows, k)
            if k
            else np.zeros((el.rows, 0), np.int64)
        )
    return out, pos + el.rows * rec.itemsize


def _ply_walk(
    path: Path, buf: memoryview, pos: int, order: str, el: _PlyElement, left: int
) -> tuple[list[np.ndarray], int]:
    """The rows of an element whose lists differ in length, one row at a time (the offset
    of each row depends on the lengths before it); face indices are gathered at the end."""
    end = pos + left
    sizes = {t: np.dtype(t).itemsize for t in set(_PLY_TYPES.values())}
    unpack = {t: struct.Struct(order + np.dtype(t).char).unpack_from for t in sizes}
    at = [i for i, p in enumerate(el.props) if p.name in _FACE_LISTS and p.count is not None]
    want = at[0] if el.name == "face" and at else -1
    starts: list[int] = []
    lengths: list[int] = []
    for r in range(el.rows):
        for i, p in enumerate(el.props):
            if p.count is None:
                pos += sizes[p.type]
                continue
            if pos + sizes[p.count] > end:
                raise _bad(
                    path,
                    el.field,
                    f"{el.rows:,} rows (the header's count)",
                    f"the file ends in row {r}",
                )
            n = buf[pos] if p.count == "u1" else unpack[p.count](buf, pos)[0]
            pos += sizes[p.count]
            if i == want:
                starts.append(pos)
                lengths.append(n)
            pos += n * sizes[p.type]
            if n < 0 or pos > end:
                raise _bad(
                    path, f"{el.field}[{r}].{p.name}", "a list within the file", f"{n} items"
                )
        if pos > end:
            raise _bad(
                path,
                el.field,
                f"{el.rows:,} rows (the header's count)",
                f"the file ends in row {r}",
            )
    if want < 0:
        return [], pos
    item = np.dtype(order + el.props[want].type)
    raw = np.frombuffer(buf, dtype=np.uint8)
    s, k = np.array(starts, dtype=np.int64), np.array(lengths, dtype=np.int64)
    out = []
    for size in np.unique(k):
        rows = s[k == size]
        for c in range(0, len(rows), 1 << 18):  # gathered a bounded number of rows at a time
            part = rows[c : c + (1 << 18)]
            idx = part[:, None] + np.arange(int(size) * item.itemsize)
            out.append(raw[idx].view(item).reshape(len(part), int(size)).astype(np.int64))
    return out, pos


# --- OFF ----------------------------------------------------------------------------------------


def _read_off(path: Path, data: bytes, count: int, seed: int) -> np.ndarray:
    """An OFF mesh (text): ``OFF`` (or ``COFF``, ``NOFF``, ``CNOFF``...), then ``nv nf ne``,
    then nv vertex lines (x y z first) and nf face lines (``k i1 .. ik``, extra numbers such as
    a colour ignored); ``#`` starts a comment."""
    head = data[:_HEADER_BYTES]
    pos = lineno = 0
    keyword: str | None = None
    words: list[bytes] | None = None
    while words is None and pos < len(head):  # the keyword, then the counts
        nl = head.find(b"\n", pos)
        if nl < 0 and len(data) > len(head):
            raise _bad(path, "header", f"an OFF header within {_HEADER_BYTES:,} bytes", "more")
        line = head[pos:] if nl < 0 else head[pos:nl]
        lineno += 1
        pos = len(head) if nl < 0 else nl + 1
        got = line.split(b"#", 1)[0].split()
        if not got:
            continue
        if keyword is None:
            keyword = got[0].decode("ascii", errors="replace")
            if not re.fullmatch(r"(ST)?C?N?OFF", keyword):
                text = _show(line.decode("ascii", errors="replace").strip(), 60)
                raise _bad(path, "header", "an OFF header (a first line OFF)", text)
            words = got[1:] or None
        else:
            words = got
    if keyword is None:
        raise _bad(path, "header", "an OFF header (a first line OFF)", "none")
    shown = _show(b" ".join(words or []).decode("ascii", errors="replace"), 60)
    counts = [int(w) if re.fullmatch(rb"[0-9]{1,12}", w) else -1 for w in (words or [])]
    if len(counts) not in (2, 3) or min(counts) < 0:
        want = "the numbers of vertices, faces (and edges): 2 or 3 integers ≥ 0"
        raise _bad(path, "counts", want, shown or "nothing")
    nv, nf = counts[0], counts[1]
    if nv > MAX_POINTS:
        raise _too_many(path, "counts", "vertices (MAX_POINTS)", MAX_POINTS, nv)
    if nf > MAX_FACES:
        raise _too_many(path, "counts", "faces (MAX_FACES)", MAX_FACES, nf)
    xyz: list[np.ndarray] = []
    polygons: list[np.ndarray] = []

    def take_vertices(lines: _Lines) -> None:
        short = lines.count < 3
        if short.any():
            i = int(np.argmax(short))
            raise _bad(path, f"line {int(lines.lineno[i])}", "a vertex: x y z", lines.text(i))
        xyz.append(np.array(lines.columns([0, 1, 2])))

    def take_faces(lines: _Lines) -> None:
        k = lines.values[lines.start]
        bad = (k != np.floor(k)) | (k < 3) | (k > lines.count - 1)
        if bad.any():
            i = int(np.argmax(bad))
            raise _bad(
                path,
                f"line {int(lines.lineno[i])}",
                "a face: k ≥ 3, then k vertex indices",
                lines.text(i),
            )
        for size in np.unique(k).astype(np.int64):
            rows = k == size
            sub = lines.sub(0, len(lines))
            sub.count, sub.start, sub.lineno = (
                lines.count[rows],
                lines.start[rows],
                lines.lineno[rows],
            )
            idx = sub.values[sub.start[:, None] + 1 + np.arange(size)]
            polygons.append(_indices(path, sub, idx))

    sections = [_Section("vertices", nv, take_vertices), _Section("faces", nf, take_faces)]
    _read_sections(
        path,
        _line_blocks(path, _split_blocks(data, pos), lineno + 1),
        sections,
        "numbers",
        comments=True,
    )
    vertices = np.concatenate(xyz) if xyz else np.zeros((0, 3))
    if not polygons:
        return vertices
    for p in polygons:
        _check_faces(path, "faces", p, nv)
    return _sample_mesh(path, vertices, _fan(polygons), count, seed)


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
    """The top-level mapping of a JSON or YAML file, and whether it was YAML.

    Read by :mod:`mace._files`: a regular file of at most 64 MiB, nesting at most 64 deep,
    integer literals of at most 400 digits, each key once, no YAML aliases or merge keys.
    """
    suffix = _suffix(path, _DOC_SUFFIXES, "JSON or YAML")
    is_yaml = suffix != ".json"
    try:
        text = _files.read_text(path)
        doc = _files.parse_yaml(text) if is_yaml else _files.parse_json(text)
    except _files.FileProblem as e:
        raise _problem(path, e) from None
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
    try:
        v = float(value)
    except OverflowError:  # an integer beyond float's range
        return None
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
        d = finger_layout(fingers)
        if not isinstance(fingers, str):
            # directions already of unit length are kept bit for bit (finger_layout would
            # renormalise them, off by an ulp), so that a written observation reads back
            # with the very directions it was written with
            raw, _ = float_array(fingers, "fingers", dtype=np.dtype(np.float64))
            with np.errstate(over="ignore", under="ignore"):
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

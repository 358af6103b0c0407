"""Mesh and cloud files read without trimesh: PLY (``ascii`` and binary, a cloud or a mesh)
and OFF, with the surface sampling of a mesh (trimesh's sampler)."""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mace._documents import _bad, _show
from mace.data._text import (
    _HEADER_BYTES,
    Limits,
    _line_blocks,
    _Lines,
    _read_sections,
    _Section,
    _split_blocks,
    _stack_xyz,
    _too_many,
)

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


def _ply_plan(
    path: Path, elements: list[_PlyElement], limits: Limits
) -> tuple[_PlyElement, _PlyElement | None]:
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
    if vertex.rows > limits.points:
        raise _too_many(path, "element vertex", "vertices (MAX_POINTS)", limits.points, vertex.rows)
    face = next((e for e in elements if e.name == "face"), None)
    if face is not None:
        lst = next((p for p in face.props if p.name in _FACE_LISTS), None)
        if lst is None or lst.count is None or lst.type[0] == "f":
            raise _bad(path, "element face", "a property list of vertex_indices (integers)", "none")
        if face.rows > limits.faces:
            raise _too_many(path, "element face", "faces (MAX_FACES)", limits.faces, face.rows)
    return vertex, face


def _read_ply(path: Path, data: bytes, count: int, seed: int, limits: Limits) -> np.ndarray:
    fmt, elements, body = _ply_header(path, data)
    vertex, face = _ply_plan(path, elements, limits)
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


def _ply_vertices(path: Path, data: bytes, limits: Limits) -> np.ndarray:
    """The ``x, y, z`` of a PLY file's ``vertex`` element (faces checked, not sampled)."""
    fmt, elements, body = _ply_header(path, data)
    vertex, face = _ply_plan(path, elements, limits)
    if fmt == "ascii":
        xyz, _ = _ply_ascii(path, data, body, elements, vertex, face)
    else:
        order = "<" if "little" in fmt else ">"
        xyz, _ = _ply_binary(path, data, body, order, elements, vertex, face)
    return xyz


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


def _read_off(path: Path, data: bytes, count: int, seed: int, limits: Limits) -> np.ndarray:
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
    if nv > limits.points:
        raise _too_many(path, "counts", "vertices (MAX_POINTS)", limits.points, nv)
    if nf > limits.faces:
        raise _too_many(path, "counts", "faces (MAX_FACES)", limits.faces, nf)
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

"""The Point Cloud Library's ``.pcd`` files: ``DATA ascii``, ``binary`` and
``binary_compressed`` (LZF, decoded by the Rust core; a pure-Python decoder is kept for an
extension built without it)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from mace._documents import _bad, _show
from mace.data._text import (
    _HEADER_BYTES,
    Limits,
    _line_blocks,
    _parse_lines,
    _split_blocks,
    _stack_xyz,
    _too_many,
)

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


def _read_pcd(path: Path, data: bytes, limits: Limits) -> np.ndarray:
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
    if n > limits.points:
        raise _too_many(path, "POINTS", "points (MAX_POINTS)", limits.points, n)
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

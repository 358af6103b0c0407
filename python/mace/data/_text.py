"""Text clouds and the line parser of the text formats (``.xyz`` / ``.txt`` / ``.csv``, PCD
``ascii``, PLY ``ascii``, OFF): lines of numbers read a block at a time, by the Rust core.

The limits a header or a file is held to come in as a :class:`Limits` from
:mod:`mace.data.io` (whose ``MAX_*`` constants are read at each call, so they can be patched).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mace import _files
from mace._documents import _bad, _problem, _show
from mace.errors import ObservationError

_HEADER_BYTES = 1 << 20  # PCD / PLY / OFF headers: at most 1 MiB
_BLOCK = 1 << 22  # text is parsed 4 MiB at a time; a longer line is refused


class Limits(NamedTuple):
    """What a cloud or mesh file may hold (:data:`mace.data.io.MAX_POINTS`, ...)."""

    points: int
    faces: int
    cloud_bytes: int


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


def _read_text_cloud(path: Path, suffix: str, limits: Limits) -> np.ndarray:
    header = suffix == ".csv"
    want = "3 numbers x y z first"
    parts: list[np.ndarray] = []
    total = 0
    for block, first in _line_blocks(path, _file_blocks(path, limits.cloud_bytes), 1):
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
        if total > limits.points:
            raise _too_many(
                path,
                "points",
                "points (MAX_POINTS)",
                limits.points,
                f"more (line {lines.lineno[-1]})",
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

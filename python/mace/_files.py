"""Reading files a user hands to mace, which are hostile until checked.

Shared by the observation readers (:mod:`mace.data.io`), the saves (:mod:`mace._saves`),
the campaign checkpoints and the prior loaders. Nothing here imports, evaluates or
unpickles anything named by a file; every size is bounded before it is allocated.

- :func:`read_regular` reads a *regular* file with a size bound: a FIFO, a device
  (``/dev/zero``), a socket or a directory is refused before it is opened, so nothing
  blocks or reads without end; :func:`read_chunks` reads one block by block, for parsers
  that need not hold the whole file.
- :func:`parse_json` / :func:`parse_yaml` parse a document with bounded nesting, bounded
  integer literals, no duplicate keys and (YAML) no aliases, so a "billion laughs" document
  cannot expand.

Problems are raised as :class:`FileProblem` (``expected`` / ``got``); each caller turns it
into its own error class (``ObservationError``, ``FormatError``) naming the file.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
from collections.abc import Generator
from pathlib import Path
from typing import Any

__all__ = [
    "MAX_DEPTH",
    "MAX_DOCUMENT_BYTES",
    "MAX_INT_DIGITS",
    "FileProblem",
    "check_regular",
    "parse_json",
    "parse_yaml",
    "read_chunks",
    "read_regular",
    "read_text",
]

#: The deepest nesting of lists / mappings a document may have.
MAX_DEPTH = 64
#: The longest integer literal (in digits) a document may hold.
MAX_INT_DIGITS = 400
#: The largest JSON / YAML document read (bytes).
MAX_DOCUMENT_BYTES = 64 * 1024 * 1024


class FileProblem(Exception):
    """What is wrong with a file: ``expected`` something, ``got`` something else.

    ``field`` names the place in a document where it applies (None for the whole file).
    """

    def __init__(self, expected: str, got: str, field: str | None = None) -> None:
        super().__init__(f"expected {expected}, got {got}")
        self.expected = expected
        self.got = got
        self.field = field


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def check_regular(path: str | os.PathLike[str], limit: int | None = None) -> int:
    """The size of ``path`` if it is a regular file (symlinks followed) of at most ``limit``
    bytes; a :class:`FileProblem` otherwise. Never opens the file."""
    try:
        st = os.stat(path)
    except OSError as e:
        raise FileProblem("a readable file", f"{type(e).__name__}: {e.strerror or e}") from e
    if not stat.S_ISREG(st.st_mode):
        raise FileProblem("a regular file", _kind(st.st_mode))
    if limit is not None and st.st_size > limit:
        raise FileProblem(f"a file of at most {limit:,} bytes", f"{st.st_size:,} bytes")
    return st.st_size


def read_regular(path: str | os.PathLike[str], limit: int) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes.

    The file is checked before it is opened (a FIFO would block ``open``), opened
    non-blocking, checked again on its descriptor (it may have been swapped in between) and
    read up to ``limit + 1`` bytes, so a file that grows while it is read is refused too.
    """
    with contextlib.closing(read_chunks(path, limit, 1 << 24)) as chunks:
        return b"".join(chunks)


def read_chunks(
    path: str | os.PathLike[str], limit: int, size: int = 1 << 22
) -> Generator[bytes, None, None]:
    """The bytes of a regular file of at most ``limit`` bytes, in blocks of at most ``size``
    bytes, for readers that parse as they read (memory bounded by a block, not the file).

    Checked as :func:`read_regular` checks, before the first block is yielded; a file that
    grows past ``limit`` while it is read raises :class:`FileProblem` at that block. Use it
    in a ``with contextlib.closing(...)`` (or exhaust it) so the file is closed promptly.
    """
    check_regular(path, limit)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as e:
        raise FileProblem("a readable file", f"{type(e).__name__}: {e.strerror or e}") from e
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileProblem("a regular file", _kind(st.st_mode))
        total = 0
        while True:
            try:
                chunk = os.read(fd, size)
            except OSError as e:
                raise FileProblem(
                    "a readable file", f"{type(e).__name__}: {e.strerror or e}"
                ) from e
            if not chunk:
                return
            total += len(chunk)
            if total > limit:
                raise FileProblem(f"a file of at most {limit:,} bytes", "a larger file")
            yield chunk
    finally:
        os.close(fd)


def read_text(path: str | os.PathLike[str], limit: int = MAX_DOCUMENT_BYTES) -> str:
    """A regular UTF-8 text file of at most ``limit`` bytes."""
    data = read_regular(path, limit)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise FileProblem("a UTF-8 text file", f"undecodable bytes ({e.reason})") from e


# --- JSON ---------------------------------------------------------------------------------


def _json_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise FileProblem(f"integers of at most {MAX_INT_DIGITS} digits", f"{digits} digits")
    return int(text)


def _json_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise FileProblem("each key once per object", f"the key {key[:60]!r} twice")
        out[key] = value
    return out


def _depth(doc: Any) -> int:
    """The deepest nesting of lists / mappings in a parsed document (iterative)."""
    deepest = 0
    stack = [(doc, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, (list, tuple, dict)):
            if depth > deepest:
                deepest = depth
                if deepest > MAX_DEPTH:
                    return deepest
            children = node.values() if isinstance(node, dict) else node
            stack.extend((child, depth + 1) for child in children)
    return deepest


def parse_json(text: str) -> Any:
    """A JSON document with at most :data:`MAX_DEPTH` levels, integer literals of at most
    :data:`MAX_INT_DIGITS` digits and no duplicate keys; NaN / Infinity literals are kept
    (the schema checks finiteness where it matters)."""
    if len(text) > MAX_DOCUMENT_BYTES:
        raise FileProblem(f"a document of at most {MAX_DOCUMENT_BYTES:,} characters", "more")
    try:
        doc = json.loads(text, parse_int=_json_int, object_pairs_hook=_json_pairs)
    except json.JSONDecodeError as e:
        raise FileProblem(
            "a JSON document", f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}"
        ) from None
    except RecursionError:
        raise FileProblem(f"at most {MAX_DEPTH} levels of nesting", "deeper nesting") from None
    except ValueError as e:  # float literals too long for the float parser and the like
        raise FileProblem("a JSON document", f"an unreadable value ({e})") from None
    if _depth(doc) > MAX_DEPTH:
        raise FileProblem(f"at most {MAX_DEPTH} levels of nesting", "deeper nesting")
    return doc


# --- YAML ---------------------------------------------------------------------------------


def _safe_loader() -> type:
    import yaml

    class Loader(yaml.SafeLoader):
        """SafeLoader without aliases, duplicate keys, deep nesting or huge integers."""

        def compose_node(self, parent: Any, index: Any) -> Any:  # type: ignore[override]
            if self.check_event(yaml.AliasEvent):
                event = self.peek_event()
                raise FileProblem(
                    "a YAML document without aliases (*name)",
                    f"an alias at line {event.start_mark.line + 1}",
                )
            depth = getattr(self, "_mace_depth", 0) + 1
            if depth > MAX_DEPTH:
                raise FileProblem(f"at most {MAX_DEPTH} levels of nesting", "deeper nesting")
            self._mace_depth = depth
            try:
                return super().compose_node(parent, index)
            finally:
                self._mace_depth = depth - 1

        def construct_mapping(self, node: Any, deep: bool = False) -> Any:  # type: ignore[override]
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = key_node.value
                if key_node.tag == "tag:yaml.org,2002:merge":
                    raise FileProblem("a YAML document without merge keys (<<)", "a merge key")
                if key in seen:
                    raise FileProblem(
                        "each key once per mapping",
                        f"the key {str(key)[:60]!r} twice (line {key_node.start_mark.line + 1})",
                    )
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

        def construct_yaml_int(self, node: Any) -> Any:
            value = str(node.value)
            digits = len(value.lstrip("+-").replace("_", ""))
            if digits > MAX_INT_DIGITS:
                raise FileProblem(
                    f"integers of at most {MAX_INT_DIGITS} digits", f"{digits} digits"
                )
            return super().construct_yaml_int(node)

    Loader.add_constructor("tag:yaml.org,2002:int", Loader.construct_yaml_int)
    return Loader


_LOADER: type | None = None


def parse_yaml(text: str) -> Any:
    """A YAML document (the safe subset) with bounded nesting and integers, no aliases, no
    merge keys and no duplicate keys."""
    global _LOADER
    import yaml

    if len(text) > MAX_DOCUMENT_BYTES:
        raise FileProblem(f"a document of at most {MAX_DOCUMENT_BYTES:,} characters", "more")
    if _LOADER is None:
        _LOADER = _safe_loader()
    loader = None
    try:
        loader = _LOADER(text)  # the reader refuses control characters here already
        return loader.get_single_data()
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1} column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or type(e).__name__
        if isinstance(e, yaml.reader.ReaderError):  # a control character, bad encoding
            where = f" at character {e.position + 1}"
            problem = (
                f"{e.reason} (#x{e.character:04x})" if isinstance(e.character, int) else e.reason
            )
        raise FileProblem("a YAML document", f"invalid YAML{where}: {problem}") from None
    except RecursionError:
        raise FileProblem(f"at most {MAX_DEPTH} levels of nesting", "deeper nesting") from None
    except (ValueError, OverflowError) as e:
        raise FileProblem("a YAML document", f"an unreadable value ({e})") from None
    finally:
        if loader is not None:
            loader.dispose()


def is_plain_name(name: Any) -> bool:
    """Whether ``name`` is a plain file name: one path component, no separators, not
    ``.``/``..``, no NUL, printable — safe to join under a folder."""
    if not isinstance(name, str) or not name or len(name) > 255:
        return False
    if name in (".", "..") or "/" in name or "\\" in name or "\x00" in name:
        return False
    return name.isprintable() and Path(name).name == name

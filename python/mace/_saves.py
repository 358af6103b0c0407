"""The file layer under every save of mace: folders written atomically, files read as
hostile until checked (size bounds, plain names, SHA-256), torch files read with
``weights_only=True`` from bytes already read, and torch files that carry a content digest.

:mod:`mace.inference.saves` (the format of :meth:`mace.TuneResult.save`), the campaign
checkpoints, the training checkpoints (:mod:`mace.training.loop`) and the weights files
(:mod:`mace._weights`) are written and read through it. It imports nothing of mace's above
:mod:`mace._files` and :mod:`mace.errors`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import os
import re
import shutil
import stat
import tempfile
import uuid
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mace import _files
from mace.errors import FormatError, InputError

#: The three files of a saved :class:`~mace.TuneResult` (:mod:`mace.inference.saves`).
STATE_FILE = "state.pt"
HISTORY_FILE = "history.npz"
META_FILE = "result.json"

#: The largest ``state.pt`` / ``history.npz`` / training checkpoint / weights file read, and
#: the most bytes any file listed in a save's ``files`` may have (checked before hashing).
MAX_FILE_BYTES = 2 * 1024**3
#: The largest ``result.json`` read.
MAX_META_BYTES = 16 * 1024**2
#: The most entries of a save's ``files`` mapping.
MAX_LISTED_FILES = 16
#: The most entries of a torch zip archive or of a ``history.npz``.
MAX_ARCHIVE_ENTRIES = 1_000_000


# --------------------------------------------------------------------------------------------
# Directories written atomically
# --------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``folder`` itself (no lock file is left behind) for the
    moment of a swap; a no-op where ``fcntl`` or directory locks are not available."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:
            pass  # a file system without flock: the swap still happens, unserialised
        yield
    finally:
        os.close(fd)  # closing releases the lock


def write_dir(root: Path, marker: str, write: Callable[[Path], None]) -> Path:
    """Write a directory with ``write(tmp)`` into a temporary sibling, then rename it to
    ``root``. An existing ``root`` is replaced only when it is empty or holds ``marker``
    (a previous save): never a folder of the user's other files."""

    def check() -> None:
        if root.exists():
            if not root.is_dir():
                raise InputError(f"path: {str(root)!r} exists and is not a directory")
            if any(root.iterdir()) and not (root / marker).is_file():
                raise InputError(
                    f"path: {str(root)!r} is a non-empty directory that holds no save "
                    f"({marker}); give a new or empty directory"
                )

    root.parent.mkdir(parents=True, exist_ok=True)
    with _folder_lock(root.parent):  # another saver of this path may be mid-swap
        check()
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.tmp-", dir=root.parent))
    try:
        os.chmod(tmp, 0o755)
        write(tmp)
        with _folder_lock(root.parent):  # two savers of one path swap one after the other
            check()
            if root.exists():
                old = root.with_name(f".{root.name}.old-{uuid.uuid4().hex[:8]}")
                root.rename(old)
                tmp.rename(root)
                shutil.rmtree(old, ignore_errors=True)
            else:
                tmp.rename(root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root


def sha256(path: Path) -> str:
    """The SHA-256 of a file mace just wrote (files read from a save: :func:`hash_listed`)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# Reading files that are hostile until checked
# --------------------------------------------------------------------------------------------


def short(x: Any, limit: int = 80) -> str:
    """``repr(x)`` cut to about ``limit`` characters (a message never quotes a whole file)."""
    if isinstance(x, (dict, list, tuple)) and len(x) > limit:
        return f"a {type(x).__name__} of {len(x)} entries"
    text = repr(x)
    return text if len(text) <= limit else text[: limit - 4] + " ..."


def file_error(path: Path, problem: _files.FileProblem, field: str | None = None) -> FormatError:
    """A :class:`FormatError` naming ``path`` (and ``field``) for a
    :class:`~mace._files.FileProblem`; a path that does not exist is "missing"."""
    where = f"{path}: {field}" if field else f"{path}"
    if not field and not os.path.lexists(path):
        return FormatError(f"{path}: missing", path=str(path))
    return FormatError(f"{where}: expected {problem.expected}, got {problem.got}", path=str(path))


def read_bytes(path: Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of the regular file ``path`` (at most ``limit``); :class:`FormatError` for a
    missing file, a directory, a FIFO, a device or a larger file (never blocks)."""
    try:
        return _files.read_regular(path, limit)
    except _files.FileProblem as p:
        raise file_error(path, p) from None


def hash_listed(path: Path, limit: int = MAX_FILE_BYTES) -> str:
    """The SHA-256 of a file a save lists: a regular file of at most ``limit`` bytes (checked
    on the open descriptor before anything is read), read in blocks."""
    try:
        _files.check_regular(path, limit)
    except _files.FileProblem as p:
        raise file_error(path, p) from None
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as e:
        raise FormatError(f"{path}: cannot be read ({e.strerror or e})", path=str(path)) from None
    h = hashlib.sha256()
    try:
        st = os.fstat(fd)
        if not (stat.S_ISREG(st.st_mode) and st.st_size <= limit):
            raise FormatError(f"{path}: expected a regular file of at most {limit:,} bytes",
                              path=str(path))  # fmt: skip
        left = limit + 1
        while left > 0:
            block = os.read(fd, min(left, 1 << 20))
            if not block:
                break
            h.update(block)
            left -= len(block)
        if left <= 0:
            raise FormatError(f"{path}: grew past {limit:,} bytes while it was read",
                              path=str(path))  # fmt: skip
    except OSError as e:
        raise FormatError(f"{path}: cannot be read ({e.strerror or e})", path=str(path)) from None
    finally:
        os.close(fd)
    return h.hexdigest()


_HEX64 = re.compile(r"[0-9a-f]{64}")


def check_listed(files: Any, meta_file: Path) -> dict[str, str]:
    """The ``files`` mapping of ``result.json``: at most :data:`MAX_LISTED_FILES` plain
    file names (inside the save folder: no separators, no ``..``) → SHA-256 hex digests."""
    if not isinstance(files, dict):
        raise FormatError(f"{meta_file}: files: expected an object, got {short(files)}",
                          path=str(meta_file))  # fmt: skip
    if len(files) > MAX_LISTED_FILES:
        raise FormatError(
            f"{meta_file}: files: expected at most {MAX_LISTED_FILES} entries, got {len(files)}",
            path=str(meta_file),
        )
    for name, digest in files.items():
        if not _files.is_plain_name(name) or name == META_FILE:
            raise FormatError(
                f"{meta_file}: files: expected plain names of files inside the save folder, "
                f"got {short(name)}",
                path=str(meta_file),
            )
        if not isinstance(digest, str) or not _HEX64.fullmatch(digest):
            raise FormatError(
                f"{meta_file}: files[{name!r}]: expected a SHA-256 (64 hex digits), "
                f"got {short(digest)}",
                path=str(meta_file),
            )
    return dict(files)


def verify_files(root: Path, files: dict[str, str], read: dict[str, bytes] | None = None) -> None:
    """Raise :class:`FormatError` when a file listed in ``files`` (checked by
    :func:`check_listed`) is missing, not a regular file, larger than
    :data:`MAX_FILE_BYTES`, or its SHA-256 differs (a damaged file, or files of different
    saves). ``read`` holds the bytes of files already read (hashed, not read again)."""
    read = read or {}
    for name, digest in files.items():
        f = root / name
        data = read.get(name)
        actual = hashlib.sha256(data).hexdigest() if data is not None else hash_listed(f)
        if actual != digest:
            raise FormatError(
                f"{f}: checksum mismatch: the file is damaged or comes from another save",
                path=str(f),
            )


def _unpickler_reason(e: BaseException) -> str:
    """Why torch's safe unpickler refused a file, without its advice to load it unsafely."""
    text = str(e)
    if "not in the zipfile format" in text:
        return "a legacy (pre-zip) torch file, which mace does not read"
    m = re.search(r"(?:GLOBAL|global:?)\s+([\w.]+)", text)
    if m:
        return f"it names the Python object {m.group(1)[:100]}, which is never loaded"
    return "it holds objects other than tensors and plain containers"


def _reason(e: BaseException) -> str:
    import pickle

    text = str(e)
    if isinstance(e, pickle.UnpicklingError) or "weights_only" in text:
        return _unpickler_reason(e)
    first = text.strip().splitlines()[0][:200] if text.strip() else ""
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


def torch_from_bytes(data: bytes, path: Path, map_location: Any = "cpu") -> Any:
    """What ``torch.load(weights_only=True)`` reads from ``data`` (the bytes of ``path``):
    only a torch zip archive of stored (uncompressed) entries, so the tensors take no more
    memory than the file; legacy and raw pickles are refused before torch sees them."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError):
        raise FormatError(
            f"{path}: not a readable torch file (not a torch zip archive: legacy and pickled "
            "files are not read)",
            path=str(path),
        ) from None
    if len(infos) > MAX_ARCHIVE_ENTRIES or any(
        i.compress_type != zipfile.ZIP_STORED or i.file_size > len(data) for i in infos
    ):
        raise FormatError(
            f"{path}: not a readable torch file (compressed or oversized archive entries)",
            path=str(path),
        )
    try:
        return torch.load(io.BytesIO(data), map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure to read means a damaged file
        reason = _reason(e)
    raise FormatError(f"{path}: not a readable torch file ({reason})", path=str(path))


def load_torch(path: str | os.PathLike[str], map_location: Any = "cpu",
               limit: int = MAX_FILE_BYTES) -> Any:  # fmt: skip
    """``torch.load(path, weights_only=True)`` of a regular file of at most ``limit`` bytes;
    :class:`FormatError` naming the file for anything else (see :func:`torch_from_bytes`)."""
    path = Path(path)
    return torch_from_bytes(read_bytes(path, limit), path, map_location)


def _npy_header(f: Any) -> tuple[tuple[int, ...], np.dtype]:
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
    else:
        raise ValueError(f"npy format version {version}")
    return tuple(shape), dtype


def history_from_bytes(data: bytes, path: Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The arrays of a ``history.npz`` (the bytes of ``path``): only ``columns``, stored
    (uncompressed, as ``np.savez`` writes them), each a 1-D array of booleans or numbers whose
    size fits its entry (checked on the header before anything is allocated); no pickles."""
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            infos = z.infolist()
            if len(infos) > len(columns):
                raise ValueError(f"{len(infos)} entries")
            for info in infos:
                name = info.filename.removesuffix(".npy")
                if name not in columns or info.filename != f"{name}.npy" or name in out:
                    raise ValueError(f"an unexpected entry {info.filename[:60]!r}")
                if info.compress_type != zipfile.ZIP_STORED or info.file_size > len(data):
                    raise ValueError(f"a compressed or oversized entry {name}")
                with z.open(info) as f:
                    shape, dtype = _npy_header(f)
                    if dtype.kind not in "biuf" or dtype.hasobject or len(shape) != 1:
                        raise ValueError(f"{name}: a {dtype} array of shape {shape}")
                    if shape[0] * dtype.itemsize > info.file_size:
                        raise ValueError(f"{name}: more data than the entry holds")
                with z.open(info) as f:
                    arr = np.lib.format.read_array(f, allow_pickle=False)
                out[name] = arr
    except FormatError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError,
            TypeError, KeyError, RuntimeError, NotImplementedError) as e:  # fmt: skip
        raise FormatError(
            f"{path}: not a readable history ({str(e)[:200] or type(e).__name__})", path=str(path)
        ) from None
    return out


# --------------------------------------------------------------------------------------------
# Content digests, and torch files that carry one
# --------------------------------------------------------------------------------------------


def content_digest(obj: Any) -> str:
    """A SHA-256 of an object's content: tensors and arrays by their bytes, containers,
    dataclasses and plain objects by their fields (cycles cut), everything else by repr."""
    h = hashlib.sha256()
    seen: set[int] = set()

    def walk(x: Any, depth: int) -> None:
        if x is None or isinstance(x, (bool, int, float, complex, str, bytes)):
            h.update(repr((type(x).__name__, x)).encode())
            return
        if isinstance(x, Tensor):
            t = x.detach().cpu()
            if t.layout != torch.strided:
                t = t.to_dense()
            t = t.contiguous()
            h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
            return
        if isinstance(x, np.ndarray):
            h.update(f"A{x.dtype.str}{x.shape}".encode())
            h.update(np.ascontiguousarray(x).tobytes() if x.dtype != object else repr(x).encode())
            return
        if id(x) in seen or depth > 32:
            h.update(b"<seen>")
            return
        seen.add(id(x))
        h.update(f"{type(x).__module__}.{type(x).__qualname__}".encode())
        if isinstance(x, dict):
            for k in sorted(x, key=repr):
                h.update(repr(k).encode())
                walk(x[k], depth + 1)
        elif isinstance(x, (list, tuple)):
            h.update(str(len(x)).encode())
            for e in x:
                walk(e, depth + 1)
        elif isinstance(x, (set, frozenset)):
            for r in sorted(repr(e) for e in x):
                h.update(r.encode())
        elif isinstance(x, torch.nn.Module):
            walk(dict(x.state_dict()), depth + 1)
            walk({k: e for k, e in vars(x).items() if not k.startswith("_")}, depth + 1)
        elif dataclasses.is_dataclass(x) and not isinstance(x, type):
            walk({f.name: getattr(x, f.name) for f in dataclasses.fields(x)}, depth + 1)
        elif hasattr(x, "__dict__") and not callable(x):
            walk(dict(vars(x)), depth + 1)
        else:
            h.update(repr(x).encode())

    walk(obj, 0)
    return h.hexdigest()


def save_checked(path: Path, state: dict[str, Any]) -> None:
    """``torch.save`` of ``state`` plus the :func:`content_digest` of it as ``"checksum"``,
    to a temporary file renamed into place (a crash never leaves half a file)."""
    payload = {**state, "checksum": content_digest(state)}
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:  # a failed write is an OSError with its errno
            torch.save(payload, f)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_checked(path: Path, map_location: Any = "cpu") -> dict[str, Any]:
    """A dict written by :func:`save_checked` (or by ``torch.save`` without a checksum, as
    older files are), verified; :class:`FormatError` naming ``path`` when it is missing,
    not a regular file, larger than :data:`MAX_FILE_BYTES`, not a torch zip archive of
    tensors and plain containers, not a dict, or its content differs from its checksum."""
    payload = load_torch(path, map_location)
    if not isinstance(payload, dict):
        raise FormatError(f"{path}: expected a dict, got {type(payload).__name__}", path=str(path))
    checksum = payload.pop("checksum", None)
    if checksum is not None and checksum != content_digest(payload):
        raise FormatError(
            f"{path}: checksum mismatch: the file is damaged or comes from elsewhere",
            path=str(path),
        )
    return payload

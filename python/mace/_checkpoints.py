"""The checkpoints of :func:`mace.tune_many` (``checkpoint_dir``): ``campaign.json`` (the
arguments and the digests of the tasks and the prior), a lock held by the driver, and one
:meth:`~mace.TuneResult.save` folder per finished observation with its ``checkpoint.json``.
A damaged, unfinished or foreign save is tuned again, with a warning (logged by
``mace.campaign``, the logger of the campaign it belongs to).
"""

from __future__ import annotations

import contextlib
import copy
import errno
import fcntl
import hashlib
import json
import logging
import os
import shutil
import stat
import time
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mace import _digest, _files
from mace.errors import FormatError, InputError
from mace.inference import saves as _saves
from mace.inference.result import TuneResult

if TYPE_CHECKING:
    from mace.campaign import Campaign

__all__ = ["CHECKPOINT_FORMAT", "CheckpointError", "Checkpoint"]

log = logging.getLogger("mace.campaign")

#: The layout of ``checkpoint_dir`` (see :func:`mace.tune_many`). 2: content digests of the
#: tasks and the prior, a ``checkpoint.json`` in every observation's save, a lock file.
CHECKPOINT_FORMAT = 2
_CAMPAIGN_FILE = "campaign.json"
_LOCK_FILE = ".lock"
_ENTRY_FILE = "checkpoint.json"


class CheckpointError(FormatError):
    """A problem with ``checkpoint_dir``: it holds another campaign (other arguments,
    another prior), no campaign at all, is in use by another driver, holds a task that
    cannot be recorded, or cannot be written (a full disk: the message names the folder and
    the errno).

    Attributes:
        path: the file or folder concerned.
        campaign: when a save failed during the campaign, the :class:`Campaign` of what was
            tuned until then (the observation whose save failed included, marked
            ``interrupted``); None otherwise.
    """

    def __init__(self, message: str, path: str | None = None) -> None:
        super().__init__(message, path=path)
        self.campaign: Campaign | None = None


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(e) for k, e in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(e) for e in x]
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return repr(x)


def _os_problem(e: OSError) -> str:
    """``[Errno 28] No space left on device (ENOSPC)``."""
    name = errno.errorcode.get(e.errno or 0)
    text = f"[Errno {e.errno}] {e.strerror or e}" if e.errno else str(e)
    return f"{text} ({name})" if name else text


def _is_ours(name: str) -> bool:
    """Names a checkpoint's own bookkeeping uses (the lock, files and folders being
    written): ignored by the "is this a campaign" check, cleaned when stale."""
    return name == _LOCK_FILE or _is_stale(name)


def _is_stale(name: str) -> bool:
    """What an interrupted driver leaves behind: a temporary campaign.json, a save being
    staged, a replaced save not yet removed (also those of earlier mace versions)."""
    if name.startswith(f".{_CAMPAIGN_FILE}.tmp"):
        return True
    if name.startswith((".staging-obs-", "..staging-obs-", ".old-obs-")):
        return True
    return name.startswith(".obs-") and (".tmp-" in name or ".old-" in name)


def _lock_holder(fd: int) -> list[str]:
    """The pid written in a lock file another driver holds. A driver that has just taken the
    lock writes its pid a moment later: wait for it briefly rather than name no one."""
    for _ in range(40):
        holder = os.pread(fd, 64, 0).decode("ascii", "replace").split()
        if holder:
            return holder
        time.sleep(0.005)
    return []


def _remove(path: Path) -> None:
    """Remove ``path`` itself: a link or a file is unlinked (never its target), a folder
    removed with what it holds (shutil.rmtree follows no links)."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISDIR(st.st_mode):
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _write_new(path: Path, data: bytes) -> None:
    """Write a new file (never through a link: O_EXCL | O_NOFOLLOW), synced."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0), 0o644)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    finally:
        os.close(fd)


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_str(x: Any) -> bool:
    return isinstance(x, str)


#: The fields of ``campaign.json`` (format 2) with what each must be: read from a file that
#: may have been edited, each is type-checked before it is compared.
_CAMPAIGN_FIELDS: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "format": ("a string", _is_str),
    "tasks": ("an integer ≥ 1", lambda x: _is_int(x) and x >= 1),
    "seeds": ("a list of integer seeds", lambda x: isinstance(x, list) and all(map(_is_int, x))),
    "restarts": ("an integer ≥ 1", lambda x: _is_int(x) and x >= 1),
    "arguments": ("an object", lambda x: isinstance(x, dict)),
    "digests": ("an object", lambda x: isinstance(x, dict)),
}
#: The fields of ``campaign.json``'s ``digests``.
_DIGEST_FIELDS: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "tune arguments": ("a string", _is_str),
    "prior": ("a string", _is_str),
    "tasks": ("a list of strings", lambda x: isinstance(x, list) and all(map(_is_str, x))),
}
#: The fields of an observation's ``checkpoint.json``.
_ENTRY_FIELDS: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "format": ("a string", _is_str),
    "observation": ("an integer", _is_int),
    "seed": ("an integer", _is_int),
    "restarts": ("an integer", _is_int),
    "task": ("a string", _is_str),
    "prior": ("a string", _is_str),
    "tune arguments": ("a string", _is_str),
    _saves.META_FILE: (
        "a SHA-256 hex digest",
        lambda x: isinstance(x, str) and len(x) == 64 and all(c in "0123456789abcdef" for c in x),
    ),
}


def _field_problem(
    doc: dict[str, Any], fields: dict[str, tuple[str, Callable[[Any], bool]]], under: str = ""
) -> str | None:
    """The first field of ``doc`` that is missing or not what ``fields`` says, as
    ``"key: expected …, got …"``; None when all are."""
    for key, (what, ok) in fields.items():
        if key not in doc:
            return f"{under}{key}: missing"
        if not ok(doc[key]):
            return f"{under}{key}: expected {what}, got {_saves.short(doc[key])}"
    return None


class Checkpoint:
    """``checkpoint_dir``: ``campaign.json`` (the arguments and their digests), ``.lock``
    (held by the driver using it) and one :meth:`~mace.TuneResult.save` folder per finished
    observation, ``obs-00000``, …, each with a ``checkpoint.json`` naming its observation,
    seed, task, prior and arguments.

    Nothing is ever written through a link: a link in the folder is replaced by what mace
    writes (the link itself, never its target); saves are staged under new names and renamed
    into place.
    """

    def __init__(
        self,
        root: Path,
        model: Any,
        tasks: Sequence[Any],
        seeds: Sequence[int],
        restarts: int,
        kwargs: dict[str, Any],
    ) -> None:
        self.root = root
        self._lock_fd: int | None = None
        public = {k: x for k, x in kwargs.items() if k not in ("progress", "callback")}
        try:
            args_digest = _digest.digest(public, "arguments")
        except _digest.Undigestable as e:
            raise CheckpointError(
                f"checkpoint_dir: the tune arguments cannot be recorded ({e})"
            ) from None
        try:
            prior = _digest.prior_digest(model)
        except _digest.Undigestable as e:
            raise CheckpointError(
                f"checkpoint_dir: the model cannot be recorded ({e}); give it a state_dict "
                "of tensors"
            ) from None
        task_digests = []
        for i, t in enumerate(tasks):
            try:
                task_digests.append(_digest.task_digest(t, f"tasks[{i}]"))
            except _digest.Undigestable as e:
                raise CheckpointError(
                    f"checkpoint_dir: tasks[{i}] ({type(t).__qualname__}) cannot be recorded: "
                    f"{e}. A checkpoint must know each task by its content, the same in every "
                    "process; give the task a digest() method (or __mace_digest__) that "
                    "returns a string identifying what it scores against, or run without "
                    "checkpoint_dir"
                ) from None
        self.seeds = list(seeds)
        self.manifest = {
            "format": f"mace-campaign/{CHECKPOINT_FORMAT}",
            "tasks": len(tasks),
            "seeds": self.seeds,
            "restarts": restarts,
            "arguments": _jsonable(public),
            "digests": {"tune arguments": args_digest, "prior": prior, "tasks": task_digests},
        }
        self._open()

    # ---------------------------------------------------------------- opening and locking

    def _fail(self, what: str, e: OSError, path: Path | None = None) -> CheckpointError:
        where = path if path is not None else self.root
        hint = ""
        if e.errno in (errno.ENOSPC, errno.EFBIG, getattr(errno, "EDQUOT", errno.ENOSPC)):
            with contextlib.suppress(OSError):
                hint = f"; {shutil.disk_usage(self.root).free:,} bytes free"
            hint += " (a full disk, a quota or a file size limit)"
        return CheckpointError(
            f"checkpoint_dir: {str(self.root)!r}: cannot {what}: {_os_problem(e)}{hint}",
            path=str(where),
        )

    def _foreign(self) -> list[str]:
        """The entries of the folder that are not the checkpoint's bookkeeping."""
        try:
            return sorted(n for n in os.listdir(self.root) if not _is_ours(n))
        except OSError as e:
            raise self._fail("list it", e) from None

    def _open(self) -> None:
        root, file = self.root, self.root / _CAMPAIGN_FILE
        if os.path.lexists(root) and not root.is_dir():
            raise CheckpointError(f"checkpoint_dir: {str(root)!r} exists and is not a directory")
        # List first, then look for campaign.json: a driver racing us writes campaign.json
        # before anything else, so what we listed is foreign only if it is still missing.
        if root.is_dir() and self._foreign() and not os.path.lexists(file):
            raise CheckpointError(
                f"checkpoint_dir: {str(root)!r} is a non-empty directory without "
                f"{_CAMPAIGN_FILE}: not a campaign checkpoint",
                path=str(root),
            )
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise self._fail("create it", e) from None
        self._lock()
        try:
            self._clean()
            if os.path.lexists(file):
                self._check(file)
            else:
                foreign = self._foreign()
                if foreign:  # appeared while we were taking the lock
                    raise CheckpointError(
                        f"checkpoint_dir: {str(root)!r} is a non-empty directory without "
                        f"{_CAMPAIGN_FILE}: not a campaign checkpoint ({foreign[:3]})",
                        path=str(root),
                    )
                self._write_manifest(file)
        except BaseException:
            self.close()
            raise

    def _lock(self) -> None:
        """Hold ``.lock`` (flock, not blocking) while this campaign runs; a second driver on
        the folder is refused, naming the pid that holds it."""
        path = self.root / _LOCK_FILE
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        for _ in range(8):
            try:
                fd = os.open(path, flags, 0o644)
            except OSError as e:
                if e.errno == errno.ELOOP:  # a link in place of the lock: replace the link
                    _remove(path)
                    continue
                raise self._fail("open its lock file", e, path) from None
            try:
                st = os.fstat(fd)
                if not stat.S_ISREG(st.st_mode):
                    raise CheckpointError(
                        f"checkpoint_dir: {str(path)!r} is not a regular file", path=str(path)
                    )
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError as e:
                    if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                        raise self._fail("lock it", e, path) from None
                    holder = _lock_holder(fd)
                    who = f"pid {holder[0]}" if holder else "another process"
                    raise CheckpointError(
                        f"checkpoint_dir: {str(self.root)!r} is in use by another campaign "
                        f"({who} holds {_LOCK_FILE}); wait for it to finish, or use another "
                        "directory",
                        path=str(path),
                    ) from None
                try:
                    now = os.lstat(path)
                except FileNotFoundError:
                    now = None
                if now is None or (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
                    os.close(fd)  # replaced between open and flock: lock the new one
                    continue
                pid = f"{os.getpid()}\n".encode()
                os.pwrite(fd, pid, 0)  # over the old holder's pid, then cut: never empty
                os.ftruncate(fd, len(pid))
            except BaseException:
                with contextlib.suppress(OSError):
                    os.close(fd)
                raise
            self._lock_fd = fd
            return
        raise CheckpointError(f"checkpoint_dir: {str(path)!r} keeps changing; cannot lock it")

    def close(self) -> None:
        """Release the folder (the lock file stays, unlocked)."""
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def _clean(self) -> None:
        """Remove what an interrupted driver left (only while holding the lock)."""
        try:
            names = os.listdir(self.root)
        except OSError as e:
            raise self._fail("list it", e) from None
        for name in names:
            if _is_stale(name):
                _remove(self.root / name)

    def _check(self, file: Path) -> None:
        if file.is_symlink():
            raise CheckpointError(
                f"{file}: is a symbolic link; a checkpoint's {_CAMPAIGN_FILE} must be a file "
                "of its own",
                path=str(file),
            )
        try:
            old = _files.parse_json(_files.read_text(file))
        except _files.FileProblem as e:
            raise CheckpointError(
                f"{file}: expected {e.expected}, got {e.got}", path=str(file)
            ) from None
        if not isinstance(old, dict):
            raise CheckpointError(
                f"{file}: expected a JSON object, got {_saves.short(old)}", path=str(file)
            )
        problem = _field_problem(old, {"format": _CAMPAIGN_FIELDS["format"]})
        if problem is None and old["format"] == self.manifest["format"]:
            problem = _field_problem(old, _CAMPAIGN_FIELDS) or _field_problem(
                old["digests"], _DIGEST_FIELDS, "digests."
            )
        if problem:
            raise CheckpointError(
                f"{file}: {problem}: the file is damaged or was edited; delete "
                f"{str(self.root)!r} to start over",
                path=str(file),
            )
        differ = self._differences(old)
        if differ:
            raise CheckpointError(
                f"checkpoint_dir: {str(self.root)!r} holds a campaign with other "
                f"arguments ({'; '.join(differ)}); use another directory, or delete it "
                "to start over",
                path=str(file),
            )

    def _write_manifest(self, file: Path) -> None:
        tmp = self.root / f".{_CAMPAIGN_FILE}.tmp"
        try:
            _remove(tmp)
            _write_new(tmp, (json.dumps(self.manifest, indent=1) + "\n").encode())
            os.replace(tmp, file)
        except OSError as e:
            _remove(tmp)
            raise self._fail(f"write {_CAMPAIGN_FILE}", e, file) from None

    def _differences(self, old: dict[str, Any]) -> list[str]:
        """How ``old`` (a ``campaign.json`` whose fields :data:`_CAMPAIGN_FIELDS` checked,
        when its format is this one) differs from this campaign."""
        if old.get("format") != self.manifest["format"]:
            fmt = old.get("format")
            if isinstance(fmt, str) and fmt.startswith("mace-campaign/"):
                return [
                    f"format {_saves.short(fmt)}, now {self.manifest['format']!r}: its digests "
                    "cannot be compared with this mace's"
                ]
            return [f"format {_saves.short(fmt)}"]
        new = self.manifest
        out = []
        if old["tasks"] != new["tasks"]:
            out.append(f"{old['tasks']} tasks, now {new['tasks']}")
        if old["seeds"] != new["seeds"]:
            out.append("the seeds differ")
        if old["restarts"] != new["restarts"]:
            out.append(f"restarts {old['restarts']}, now {new['restarts']}")
        od, nd = old["digests"], new["digests"]
        for key in ("tune arguments", "prior"):
            if od[key] != nd[key]:
                out.append(f"the {key} differ")
        if old["tasks"] == new["tasks"]:
            old_tasks = od["tasks"]
            bad = [i for i, b in enumerate(nd["tasks"]) if i >= len(old_tasks) or old_tasks[i] != b]
            if bad:
                out.append(f"tasks {bad[:8]} differ")
        return out

    # ---------------------------------------------------------------- one observation

    def folder(self, i: int) -> Path:
        return self.root / f"obs-{i:05d}"

    def _entry(self, i: int) -> dict[str, Any]:
        """What ``obs-i/checkpoint.json`` says: whose save this is."""
        d = self.manifest["digests"]
        return {
            "format": f"mace-campaign-entry/{CHECKPOINT_FORMAT}",
            "observation": i,
            "seed": self.seeds[i],
            "restarts": self.manifest["restarts"],
            "task": d["tasks"][i],
            "prior": d["prior"],
            "tune arguments": d["tune arguments"],
        }

    def _retune(self, i: int, why: str) -> None:
        log.warning("observation %d: %s; tuning it again", i, why)

    def load(self, i: int, model: Any) -> Any:
        """The saved result of task ``i``, or None when there is none; a save that is
        damaged, unfinished, not a folder, a link, or of another observation, task, prior or
        arguments is tuned again, with a warning."""
        folder = self.folder(i)
        try:
            st = os.lstat(folder)
        except FileNotFoundError:
            return None
        except OSError as e:
            self._retune(i, f"{folder.name} cannot be read ({_os_problem(e)})")
            return None
        if stat.S_ISLNK(st.st_mode):
            self._retune(i, f"{folder.name} is a symbolic link, not a save of this campaign")
            return None
        if not stat.S_ISDIR(st.st_mode):
            self._retune(i, f"{folder.name} is not a folder")
            return None
        meta = folder / _saves.META_FILE
        if not os.path.lexists(meta):
            self._retune(i, f"{folder.name} holds no {_saves.META_FILE} (an unfinished save)")
            return None
        try:
            entry = _files.parse_json(_files.read_text(folder / _ENTRY_FILE, 1 << 20))
            meta_sha = _sha256(_files.read_regular(meta, _files.MAX_DOCUMENT_BYTES))
        except _files.FileProblem as e:
            self._retune(i, f"its {_ENTRY_FILE} cannot be read ({e})")
            return None
        expected = self._entry(i)
        if not isinstance(entry, dict):
            self._retune(i, f"its {_ENTRY_FILE} is not a JSON object")
            return None
        problem = _field_problem(entry, _ENTRY_FIELDS)
        if problem:
            self._retune(i, f"its {_ENTRY_FILE} is damaged or was edited ({problem})")
            return None
        differ = [k for k, x in expected.items() if entry.get(k) != x]
        if entry.get(_saves.META_FILE) != meta_sha:
            differ.append(f"{_saves.META_FILE} checksum")
        if differ:
            other = entry["observation"]
            whose = (
                f"the save of observation {other}"
                if other != i
                else "a save of another task, prior or arguments"
            )
            self._retune(i, f"{folder.name} holds {whose} ({', '.join(differ)} differ)")
            return None
        try:
            return TuneResult.load(folder, copy.deepcopy(model))
        except InputError as e:
            self._retune(i, f"its checkpoint cannot be read ({e})")
        except OSError as e:
            self._retune(i, f"its checkpoint cannot be read ({_os_problem(e)})")
        return None

    def save(self, i: int, result: Any, prior: Any) -> None:
        """Save task ``i``'s result; a ``state_dict`` model as its difference from the prior
        (whose digest ``campaign.json`` and the save's ``checkpoint.json`` hold).

        The save is written to a new staging folder, then renamed into place (whatever was
        at ``obs-i`` — an older save, a link, a file — is moved aside and removed).

        Raises:
            CheckpointError: the save could not be written (a full disk, a file size limit,
                no permission), naming the folder and the errno.
        """
        dest = self.folder(i)
        tag = uuid.uuid4().hex[:12]
        staging = self.root / f".staging-{dest.name}-{tag}"
        old = self.root / f".old-{dest.name}-{tag}"
        try:
            _saves.save_result(result, staging, base=prior)
            entry = self._entry(i)
            entry[_saves.META_FILE] = _sha256((staging / _saves.META_FILE).read_bytes())
            _write_new(staging / _ENTRY_FILE, (json.dumps(entry, indent=1) + "\n").encode())
            try:
                st = os.lstat(dest)
            except FileNotFoundError:
                st = None
            if st is not None and stat.S_ISDIR(st.st_mode):
                os.rename(dest, old)
            elif st is not None:
                os.unlink(dest)  # a link or a file: the link itself, never its target
            os.rename(staging, dest)
        except OSError as e:
            _remove(staging)
            raise self._fail(f"save observation {i}", e, dest) from e
        except BaseException:
            _remove(staging)
            raise
        _remove(old)

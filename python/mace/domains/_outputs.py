"""Output folders and files of the domains' commands: claiming an output folder (the
:data:`OUTPUT_MARKER` file), checking an evaluation's JSON path before any work, and a safe
file-name part. Re-exported by :mod:`mace.domains._base`.
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path
from typing import Any

from mace import _validate as v
from mace.errors import InputError

__all__ = ["OUTPUT_MARKER", "claimed_output", "file_part", "prepare_json", "prepare_output"]

#: The file mace writes into every output folder it makes or writes into (demo, infer). A
#: non-empty folder without it holds someone else's files and is refused
#: (:func:`prepare_output`); a folder with it may be written over.
OUTPUT_MARKER = ".mace-output"


def prepare_output(folder: str | Path, name: str = "out") -> Path:
    """Check and claim an output folder before any work: refuse a path that is a file, and a
    non-empty folder that mace did not write (no :data:`OUTPUT_MARKER` in it: its files would
    be written over); make the folder (and its parents) and write the marker into it, which
    also tests that files can be written there. Every failure is an
    :class:`~mace.InputError` naming ``name``."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise v.fail(name, "a folder (or a path to make one)", str(folder))
    try:
        if folder.is_dir():
            entries = {p.name for p in folder.iterdir()}
            if entries and OUTPUT_MARKER not in entries:
                raise InputError(
                    f"{name}: {str(folder)!r} is not empty and mace did not write it (no "
                    f"{OUTPUT_MARKER} file in it): its files would be overwritten; choose a new "
                    "or empty folder"
                )
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f"{OUTPUT_MARKER}.{os.getpid()}.tmp"
        tmp.write_text(
            "This folder was written by mace (mace demo / mace infer), which may overwrite "
            "the files in it.\n"
        )
        os.replace(tmp, folder / OUTPUT_MARKER)
    except OSError as e:
        raise InputError(f"{name}: cannot write into {str(folder)!r}: {e.strerror or e}") from None
    return folder


@contextlib.contextmanager
def claimed_output(folder: str | Path, name: str = "out") -> Any:
    """:func:`prepare_output` for the length of a ``with`` block: the folder (and parents)
    that it made are removed again when the block fails before writing anything but the
    marker into it."""
    folder = Path(folder)
    made = [p for p in (folder, *folder.parents) if not p.exists()]  # what mkdir will make
    path = prepare_output(folder, name)
    try:
        yield path
    except BaseException:
        if made:
            with contextlib.suppress(OSError):
                if [p.name for p in path.iterdir()] == [OUTPUT_MARKER]:
                    (path / OUTPUT_MARKER).unlink()
                    for p in made:  # the folder, then the parents it needed (if empty)
                        p.rmdir()
        raise


#: The keys of an :meth:`Evaluation.to_dict` document (how :func:`prepare_json` knows
#: a JSON file that ``mace eval --json`` wrote).
_EVALUATION_KEYS = ("domain", "observations", "seeds", "summary", "per_observation")


def prepare_json(path: str | Path, name: str = "json_path") -> Path:
    """Check an evaluation's JSON path before any work: not a folder; an existing file only
    when it is an evaluation mace wrote (its keys are :meth:`Evaluation.to_dict`'s), since it
    is written over; its folder is made and tested with a file written and removed there.
    Every failure is an :class:`~mace.InputError` naming ``name``."""
    from mace import _files

    path = Path(path)
    if path.is_dir():
        raise v.fail(name, "a file path, not a folder", str(path))
    if path.exists():
        try:
            doc = _files.parse_json(_files.read_text(path))
            ours = isinstance(doc, dict) and all(k in doc for k in _EVALUATION_KEYS)
        except Exception:  # unreadable, not JSON, too big or too deep: not an evaluation
            ours = False
        if not ours:
            raise InputError(
                f"{name}: {str(path)!r} exists and is not an evaluation mace wrote: it would be "
                "overwritten; choose another path"
            )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = path.parent / f".{path.name}.{os.getpid()}.tmp"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise InputError(f"{name}: cannot write {str(path)!r}: {e.strerror or e}") from None
    return path


_UNSAFE = re.compile(r"[^A-Za-z0-9_+-]+")


def file_part(text: str) -> str:
    """``text`` as a piece of a file name: runs of anything but letters, digits, ``_``, ``+``
    and ``-`` become one ``_`` (so no separator, ``..`` or dot file), at most 64 characters.
    Method keys go through it before they name a figure; names read from files never name
    one (the figures use fixed names)."""
    return _UNSAFE.sub("_", str(text))[:64] or "_"

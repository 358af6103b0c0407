"""Errors that name a file and its field, and the JSON / YAML documents of the observation
readers (:mod:`mace.data.io`, the contacts files of :mod:`mace.tasks.contacts_file`, the
scene files of :mod:`mace.tasks.scenes`, the depth files of :mod:`mace.data.depth`).

Every problem is an :class:`mace.errors.ObservationError` whose message names the file and
the field (``scene.yaml: boxes[1].size: expected 3 finite numbers, got [0.1, 0.2]``).
"""

from __future__ import annotations

import math
import numbers
import reprlib
from pathlib import Path
from typing import Any

from mace import _files
from mace.errors import InputError, ObservationError

_DOC_SUFFIXES = (".json", ".yaml", ".yml")
_MISSING: Any = object()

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

"""The on-disk format of :meth:`mace.TuneResult.save` / :meth:`~mace.TuneResult.load`.

A saved run is a directory of three files (format_version 1)::

    result.json   format_version, mace_version, method, config, flags, timings, the
                  model_state kind, what kind of samples were saved, the subset outcome,
                  the restarts, and the SHA-256 of the two other files ("files")
    history.npz   one array per History column (np.load(allow_pickle=False))
    state.pt      torch.save of {"model": {name: tensor}, "best_scores": tensor,
                  "best_samples": a tensor or {field: tensor}, and for subset simulation
                  "population" / "population_scores"}; torch.load(weights_only=True)

The directory is written under a temporary sibling name and renamed into place, so a save
that is interrupted leaves the previous save (or nothing) behind, never a mix; ``load``
checks the checksums before it touches the model. Keys added since the first release are
optional, so older saves still load.

A save is read as hostile until checked: nothing named by a file is imported, evaluated or
unpickled. ``result.json`` is read with a size bound (:data:`MAX_META_BYTES`), bounded
nesting and integers (:mod:`mace._files`) and every field it has is type-checked; the names
in its ``files`` mapping must be plain names inside the save folder, of regular files of at
most :data:`MAX_FILE_BYTES` bytes each (checked before they are hashed); ``state.pt`` must be
a torch zip archive (never a legacy pickle) and is read with ``weights_only=True``; sample
types are rebuilt only from :data:`SAMPLE_TYPES`: mace's own, and the dataclasses the
loading process registered in code with :func:`register_sample_type`. Every problem is a
:class:`~mace.errors.FormatError` that names the file and the field.

The files themselves are written and read through :mod:`mace._saves`, the file layer that
the campaign checkpoints and the weights files share.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mace import _files
from mace._core import __version__ as mace_version

# the file layer; MAX_FILE_BYTES and load_checked are re-exported for a save's callers
from mace._saves import (  # noqa: F401
    HISTORY_FILE,
    MAX_FILE_BYTES,
    MAX_META_BYTES,
    META_FILE,
    STATE_FILE,
    check_listed,
    file_error,
    history_from_bytes,
    load_checked,
    read_bytes,
    sha256,
    short,
    torch_from_bytes,
    verify_files,
    write_dir,
)
from mace.errors import FormatError, InputError
from mace.inference.best import BestBuffer
from mace.inference.history import History
from mace.inference.model_state import check_model, model_delta, model_state, restore_model

#: Version of the layout written by :meth:`mace.TuneResult.save`.
FORMAT_VERSION = 1


# --------------------------------------------------------------------------------------------
# Samples: tensors, mace.models.LatentSamples, or registered dataclasses of tensors
# --------------------------------------------------------------------------------------------


def _latent_samples(fields: dict[str, Tensor], path: str, field: str) -> Any:
    from mace.models.vae import LatentSamples

    points, z = fields.get("points"), fields.get("z")
    extra = sorted(set(fields) - {"points", "z"})
    if extra or points is None or z is None:
        raise FormatError(
            f"{path}: {field}: expected the fields points and z of LatentSamples, got "
            f"{sorted(fields)[:8]}",
            path=path,
        )
    if points.ndim != 3 or points.shape[-1] != 3 or not points.is_floating_point():
        raise FormatError(
            f"{path}: {field}.points: expected a float tensor of shape (n, N, 3), got "
            f"{points.dtype} {tuple(points.shape)}",
            path=path,
        )
    if z.ndim != 2 or z.shape[0] != points.shape[0] or not z.is_floating_point():
        raise FormatError(
            f"{path}: {field}.z: expected a float tensor of shape ({points.shape[0]}, D), got "
            f"{z.dtype} {tuple(z.shape)}",
            path=path,
        )
    return LatentSamples(points, z)


#: The dataclass sample types a save may hold, by the kind string written for them (the
#: format_version 1 spelling ``dataclass:<module>:<qualname>``) → the function that rebuilds
#: one from its tensor fields. Nothing outside this table is rebuilt: the module a save names
#: is never imported. It holds mace's own types and those the running process added with
#: :func:`register_sample_type` (in code: a file never adds to it). Other batch objects are
#: saved as their scores only.
SAMPLE_TYPES: dict[str, Callable[[dict[str, Tensor], str, str], Any]] = {
    "dataclass:mace.models.vae:LatentSamples": _latent_samples,
}
#: The kinds of :data:`SAMPLE_TYPES` that are mace's own (never replaced by a registration).
_OWN_SAMPLE_TYPES = frozenset(SAMPLE_TYPES)
#: The classes :func:`register_sample_type` added, by kind.
_REGISTERED: dict[str, type] = {}


def sample_kind(cls: type) -> str:
    """The kind string a save records for samples of the dataclass ``cls``."""
    return f"dataclass:{cls.__module__}:{cls.__qualname__}"


def register_sample_type(cls: type) -> type:
    """Let :meth:`mace.TuneResult.save` keep best samples of your own dataclass ``cls``,
    whose fields are all tensors with one row per sample, and :meth:`~mace.TuneResult.load`
    rebuild them (as ``cls(**fields)``). Returns ``cls``, so it works as a decorator.

    The registry lives in the running process: the process that loads a save must register
    the class too (a save never adds to the registry, and nothing a save names is imported).
    The save records the kind ``dataclass:<module>:<qualname>``; loading checks that the
    saved fields are exactly ``cls``'s and that each is a tensor with one row per sample.
    Registering the same class again does nothing; a new class of the same module and
    qualname (a redefinition) replaces the old one.

    Raises:
        InputError: ``cls`` is not a dataclass type, has a field that ``__init__`` does not
            take, has no fields, or has the name of one of mace's own sample types.
    """
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise InputError(f"cls: expected a dataclass type, got {short(cls)}")
    kind = sample_kind(cls)
    if kind in _OWN_SAMPLE_TYPES:
        raise InputError(f"cls: {cls.__qualname__} is one of mace's own sample types ({kind})")
    fields = dataclasses.fields(cls)
    if not fields:
        raise InputError(f"cls: {cls.__qualname__} has no fields (expected tensor fields)")
    no_init = [f.name for f in fields if not f.init]
    if no_init:
        raise InputError(
            f"cls: {cls.__qualname__}: field {no_init[0]!r} is not an __init__ argument, so "
            "a loaded sample could not be rebuilt (expected tensor fields only)"
        )
    _REGISTERED[kind] = cls
    SAMPLE_TYPES[kind] = lambda tensors, path, field: _registered_samples(cls, tensors, path, field)
    return cls


def _row_count(name: str, tensors: dict[str, Tensor]) -> int | str:
    """The common number of rows of ``tensors``, or a message saying which field differs."""
    rows = None
    for key, t in tensors.items():
        if not _plain_tensor(t):
            return f"{name}.{key}: expected a tensor with one row per sample, got " + (
                f"{t.dtype} {tuple(t.shape)}" if isinstance(t, Tensor) else type(t).__name__
            )
        if rows is None:
            rows = int(t.shape[0])
        elif t.shape[0] != rows:
            return f"{name}.{key}: expected {rows} rows, one per sample, got {t.shape[0]}"
    return 0 if rows is None else rows


def _registered_samples(cls: type, fields: dict[str, Tensor], path: str, field: str) -> Any:
    names = [f.name for f in dataclasses.fields(cls)]
    if sorted(fields) != sorted(names):
        raise FormatError(
            f"{path}: {field}: expected the fields {', '.join(names)} of {cls.__qualname__}, "
            f"got {', '.join(sorted(fields)[:8])}",
            path=path,
        )
    rows = _row_count(field, fields)
    if isinstance(rows, str):
        raise FormatError(f"{path}: {rows}", path=path)
    try:
        return cls(**fields)
    except Exception as e:  # noqa: BLE001 - the user's __post_init__ refusing saved tensors
        raise FormatError(
            f"{path}: {field}: {cls.__qualname__} refused the saved fields "
            f"({type(e).__name__}: {str(e)[:200]})",
            path=path,
        ) from None


def _plain_tensor(t: Any) -> bool:
    return isinstance(t, Tensor) and t.layout == torch.strided and t.ndim >= 1


def pack_samples(x: Any) -> tuple[str | None, Any]:
    """``(kind, tensors)`` of a batch of samples, or ``(None, None)`` when it cannot be
    saved without pickling code: a tensor, or a dataclass of :data:`SAMPLE_TYPES`, saved as
    its tensor fields (mace's own after their ``detach()``, which drops caches; their other
    fields get their defaults on load). A registered dataclass must hold only tensors with
    one row per sample (:class:`InputError` otherwise)."""
    if x is None:
        return None, None
    if isinstance(x, Tensor):
        return "tensor", x.detach().cpu().clone()
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        cls = type(x)
        kind = sample_kind(cls)
        if kind not in SAMPLE_TYPES or _REGISTERED.get(kind, cls) is not cls:
            return None, None
        if kind in _REGISTERED:
            fields = {f.name: getattr(x, f.name) for f in dataclasses.fields(x)}
            rows = _row_count("samples", fields)
            if isinstance(rows, str):
                raise InputError(
                    f"{rows} (a {cls.__qualname__}, registered with mace.register_sample_type, "
                    "must hold only tensors with one row per sample)"
                )
            return kind, {k: t.detach().cpu().clone() for k, t in fields.items()}
        detach = getattr(x, "detach", None)
        if callable(detach):
            x = detach()
        fields = {
            f.name: getattr(x, f.name).detach().cpu().clone()
            for f in dataclasses.fields(x)
            if f.init and isinstance(getattr(x, f.name), Tensor)
        }
        return kind, fields
    return None, None


_QUALNAME = re.compile(r"[A-Za-z_][\w.<>]{0,99}", re.ASCII)


def unpack_samples(
    kind: Any, tensors: Any, state_file: str, meta_file: str = META_FILE, field: str = "samples"
) -> Any:
    """The samples packed by :func:`pack_samples` (None for the kind None): ``kind`` comes
    from ``meta_file``'s ``field``, ``tensors`` from ``state_file``. Only ``"tensor"`` and
    the kinds of :data:`SAMPLE_TYPES`; anything else is a :class:`FormatError`, and nothing
    is imported."""
    if kind is None:
        return None
    if kind == "tensor":
        if not _plain_tensor(tensors):
            raise FormatError(
                f"{state_file}: {field}: expected a tensor of samples (at least 1-D), got "
                f"{type(tensors).__name__}",
                path=state_file,
            )
        return tensors
    rebuild = SAMPLE_TYPES.get(kind) if isinstance(kind, str) else None
    if rebuild is None:
        known = ", ".join(repr(k) for k in ("tensor", *SAMPLE_TYPES))
        parts = kind.split(":") if isinstance(kind, str) else []
        if len(parts) == 3 and parts[0] == "dataclass" and _QUALNAME.fullmatch(parts[2]):
            advice = (
                f"call mace.register_sample_type({parts[2]}) before loading; mace "
                "rebuilds only its own and registered sample types and never imports a module "
                "a save names"
            )
        else:
            advice = "mace rebuilds only its own and registered sample types and never imports "
            advice += "a module a save names"
        raise FormatError(
            f"{meta_file}: {field}: expected one of {known}, got {short(kind)} ({advice})",
            path=meta_file,
        )
    if (
        not isinstance(tensors, dict)
        or not tensors
        or not all(isinstance(k, str) and _plain_tensor(t) for k, t in tensors.items())
    ):
        raise FormatError(
            f"{state_file}: {field}: expected {{field: tensor}}, got {type(tensors).__name__}",
            path=state_file,
        )
    return rebuild(tensors, state_file, field)


# --------------------------------------------------------------------------------------------
# TuneResult
# --------------------------------------------------------------------------------------------


def save_result(result: Any, path: str | os.PathLike[str], base: Any = None) -> Path:
    """:meth:`mace.TuneResult.save`. With ``base`` (the prior of a campaign checkpoint), a
    ``state_dict`` model is saved as the entries that differ from ``base``'s: loading it
    then needs a copy of that very prior (the campaign checks its digest)."""
    if base is None:
        kind, tensors = model_state(result.model)
        partial = False
    else:
        kind, tensors, partial = model_delta(result.model, base)
    best = result._best
    try:
        samples, scores = best.merged()
    except TypeError:  # batches that cannot be concatenated: the scores only
        samples, scores = None, torch.cat([c[1] for c in best.chunks])
    sample_type = type(best.chunks[0][0]).__qualname__ if best.chunks else None
    sample_kind, packed = pack_samples(samples)
    state: dict[str, Any] = {"model": tensors, "best_scores": scores.clone()}
    if sample_kind is not None:
        state["best_samples"] = packed
    subset = None
    if result.method == "subset":
        pop_kind = None
        if result.population is not None:
            pop_kind, pop = pack_samples(result.population[0])
            if pop_kind is not None:
                state["population"] = pop
                state["population_scores"] = result.population[1].detach().cpu().clone()
        subset = {
            "levels": [float(x) for x in result.levels],
            "reached": result.reached,
            "message": result.message,
            "simulations": result.simulations,
            "probability": result.probability,
            "population_kind": pop_kind,
            "model_check": result.model_check,
        }

    def write(tmp: Path) -> None:
        # through an open file: a failed write (a full disk) is an OSError with its errno,
        # where torch.save given a name raises "RuntimeError: basic_ios::clear"
        with open(tmp / STATE_FILE, "wb") as f:
            torch.save(state, f)
        np.savez(tmp / HISTORY_FILE, **result.history.to_dict())
        meta = {
            "format_version": FORMAT_VERSION,
            "mace_version": mace_version,
            "method": result.method,
            "config": result.config,
            "interrupted": result.interrupted,
            "stopped_early": result.stopped_early,
            "timings": result.timings,
            "model_state": kind,
            "model_state_partial": partial,
            "model_class": f"{type(result.model).__module__}.{type(result.model).__qualname__}",
            "best_samples_saved": sample_kind is not None,
            "best_samples_kind": sample_kind,
            "best_samples_type": sample_type,
            "best_keep": result._best.keep,
            "subset": subset,
            "restarts": result.restarts,
            "files": {name: sha256(tmp / name) for name in (STATE_FILE, HISTORY_FILE)},
        }
        meta["checksum"] = meta_checksum(meta)
        (tmp / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")

    return write_dir(Path(path), META_FILE, write)


def meta_checksum(meta: dict[str, Any]) -> str:
    """The SHA-256 of ``meta``'s content (without its own ``checksum``), canonical JSON: a
    flipped byte in ``result.json`` that still parses changes it; whitespace does not."""
    body = {k: x for k, x in meta.items() if k != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


#: The keys of ``result.json`` that :func:`load_result` reads, with their JSON types
#: (required, then optional: saves of older versions lack some).
_META_TYPES: dict[str, tuple[type, ...]] = {
    "method": (str,),
    "config": (dict,),
    "interrupted": (bool,),
    "stopped_early": (bool,),
    "timings": (dict,),
    "model_state": (str,),
}
_OPTIONAL_META_TYPES: dict[str, tuple[type, ...]] = {
    "mace_version": (str,),
    "model_state_partial": (bool,),
    "model_class": (str,),
    "best_keep": (int,),
    "best_samples_saved": (bool,),
    "best_samples_kind": (str, type(None)),
    "best_samples_type": (str, type(None)),
    "subset": (dict, type(None)),
    "restarts": (list, type(None)),
    "files": (dict,),
    "checksum": (str,),
}
#: The fields of ``result.json``'s ``subset`` object, with their JSON types.
_SUBSET_TYPES: dict[str, tuple[type, ...]] = {
    "levels": (list,),
    "reached": (bool, type(None)),
    "message": (str,),
    "simulations": (int, type(None)),
    "probability": (int, float, type(None)),
    "population_kind": (str, type(None)),
    "model_check": (dict, type(None)),
}
#: The methods a saved run may name (:data:`mace.inference.protocols.Method`).
_METHODS = ("mace", "is", "best", "subset")


def _fits(x: Any, types: tuple[type, ...]) -> bool:
    """``isinstance`` where a bool is not an int (JSON true is no number)."""
    return isinstance(x, types) and (bool in types or not isinstance(x, bool))


def _names(types: tuple[type, ...]) -> str:
    words = {"str": "a string", "dict": "an object", "list": "a list", "bool": "true/false",
             "int": "an integer", "float": "a number", "NoneType": "null"}  # fmt: skip
    return " or ".join(words.get(t.__name__, t.__name__) for t in types)


def _check_meta(meta: dict[str, Any], file: Path) -> None:
    def bad(key: str, what: str, got: Any = None) -> FormatError:
        got = meta.get(key) if got is None else got
        return FormatError(f"{file}: {key}: expected {what}, got {short(got)}", path=str(file))

    if "checksum" in meta and meta["checksum"] != meta_checksum(meta):
        raise FormatError(
            f"{file}: checksum mismatch: the file is damaged or was edited", path=str(file)
        )
    for key in _META_TYPES:
        if key not in meta:
            raise FormatError(f"{file}: {key}: missing", path=str(file))
    for key, types in (_META_TYPES | _OPTIONAL_META_TYPES).items():
        if key in meta and not _fits(meta[key], types):
            raise bad(key, _names(types))
    if meta["method"] not in _METHODS:
        raise bad("method", " or ".join(repr(m) for m in _METHODS))
    if not all(_fits(x, (int, float)) for x in meta["timings"].values()):
        raise bad("timings", "numbers")
    if meta["model_state"] not in ("state_dict", "tunable_parameters"):
        raise bad("model_state", "'state_dict' or 'tunable_parameters'")
    if "best_keep" in meta and meta["best_keep"] < 1:
        raise bad("best_keep", "an integer ≥ 1")
    for i, run in enumerate(meta.get("restarts") or []):
        if not isinstance(run, dict):
            raise bad(f"restarts[{i}]", "an object", run)
    sub = meta.get("subset")
    if sub is not None:
        for key, types in _SUBSET_TYPES.items():
            if key in sub and not _fits(sub[key], types):
                raise bad(f"subset.{key}", _names(types), sub[key])
        if not all(_fits(x, (int, float)) for x in sub.get("levels", [])):
            raise bad("subset.levels", "a list of numbers", sub["levels"])
        check = sub.get("model_check")
        if check is not None:
            for key, x in check.items():
                if key == "rounds":
                    ok = isinstance(x, list) and all(
                        isinstance(r, list)
                        and len(r) == 2
                        and all(_fits(y, (int, float)) for y in r)
                        for r in x
                    )
                else:
                    ok = _fits(x, (int, float, bool))
                if not ok:
                    raise bad(
                        f"subset.model_check.{key}", "numbers ([spread, acceptance] rounds)", x
                    )


def _read_meta(root: Path) -> dict[str, Any]:
    meta_file = root / META_FILE
    if not os.path.lexists(meta_file):
        raise FormatError(f"path: {str(root)!r} holds no saved TuneResult ({META_FILE})",
                          path=str(meta_file))  # fmt: skip
    try:
        text = _files.read_text(meta_file, MAX_META_BYTES)
    except _files.FileProblem as p:
        raise file_error(meta_file, p) from None
    try:
        meta = _files.parse_json(text)
    except _files.FileProblem as p:
        raise FormatError(
            f"{meta_file}: not valid JSON: expected {p.expected}, got {p.got}", path=str(meta_file)
        ) from None
    if not isinstance(meta, dict):
        raise FormatError(f"{meta_file}: expected a JSON object, got {type(meta).__name__}",
                          path=str(meta_file))  # fmt: skip
    version = meta.get("format_version")
    if not _fits(version, (int,)) or version != FORMAT_VERSION:
        raise FormatError(
            f"path: {str(root)!r} has format_version {short(version)}; this mace reads "
            f"{FORMAT_VERSION}",
            path=str(meta_file),
        )
    _check_meta(meta, meta_file)
    return meta


def _scores(state: dict[str, Any], key: str, file: Path, n: int | None) -> Tensor:
    t = state.get(key)
    if not (_plain_tensor(t) and t.ndim == 1 and (t.is_floating_point() or len(t) == 0)):
        got = f"{t.dtype} {tuple(t.shape)}" if isinstance(t, Tensor) else type(t).__name__
        raise FormatError(f"{file}: {key}: expected a 1-D float tensor, got {got}", path=str(file))
    if n is not None and len(t) != n:
        raise FormatError(
            f"{file}: {key}: expected {n} scores, one per saved sample, got {len(t)}",
            path=str(file),
        )
    return t


def _samples_kind(
    kind: Any, saved: Any, key: str, state: dict[str, Any], state_file: Path, meta_file: Path,
    field: str,
) -> Any:  # fmt: skip
    """The kind of the samples under ``state[key]``, consistent with what the state holds."""
    if kind is None and saved is True:
        kind = "tensor"  # saves before the kinds were recorded
    if kind is None and key in state:
        raise FormatError(
            f"{meta_file}: {field}: expected the kind of the samples {state_file.name} holds "
            f"({key}), got null",
            path=str(meta_file),
        )
    if kind is not None and key not in state:
        raise FormatError(
            f"{state_file}: {key}: missing ({meta_file.name} says {field} {short(kind)})",
            path=str(state_file),
        )
    return kind


def _read_state(data: bytes, state_file: Path) -> dict[str, Any]:
    state = torch_from_bytes(data, state_file)
    if not isinstance(state, dict):
        raise FormatError(f"{state_file}: expected a dict, got {type(state).__name__}",
                          path=str(state_file))  # fmt: skip
    tensors = state.get("model")
    if not isinstance(tensors, dict):
        raise FormatError(
            f"{state_file}: model: expected a dict of name → tensor, got {type(tensors).__name__}",
            path=str(state_file),
        )
    for k, t in tensors.items():
        if not isinstance(k, str) or not isinstance(t, Tensor) or t.layout != torch.strided:
            raise FormatError(
                f"{state_file}: model[{short(k, 60)}]: expected a tensor, got {type(t).__name__}",
                path=str(state_file),
            )
    return state


def load_result(cls: type, path: str | os.PathLike[str], model: Any) -> Any:
    """:meth:`mace.TuneResult.load`: every file is read and checked before ``model`` is
    touched."""
    root = Path(path)
    meta = _read_meta(root)
    meta_file, state_file, history_file = root / META_FILE, root / STATE_FILE, root / HISTORY_FILE
    files = check_listed(meta["files"], meta_file) if "files" in meta else {}
    read = {STATE_FILE: read_bytes(state_file), HISTORY_FILE: read_bytes(history_file)}
    verify_files(root, files, read)
    kind = meta["model_state"]
    state = _read_state(read[STATE_FILE], state_file)
    columns = history_from_bytes(read[HISTORY_FILE], history_file, History.COLUMNS)
    try:
        history = History(**columns)
    except (InputError, TypeError, ValueError) as e:
        raise FormatError(f"{history_file}: not a readable history ({e})",
                          path=str(history_file)) from None  # fmt: skip
    method = meta["method"]
    config = dict(meta["config"])
    timings = {k: float(v) for k, v in meta["timings"].items()}
    flags = meta["interrupted"], meta["stopped_early"]
    keep = meta.get("best_keep", 1)
    tensors = state["model"]

    sample_kind = _samples_kind(
        meta.get("best_samples_kind"), meta.get("best_samples_saved"), "best_samples", state,
        state_file, meta_file, "best_samples_kind",
    )  # fmt: skip
    samples = unpack_samples(
        sample_kind, state.get("best_samples"), str(state_file), str(meta_file), "best_samples"
    )
    n = None if samples is None else len(samples)
    best_scores = _scores(state, "best_scores", state_file, n)
    subset: dict[str, Any] | None = None
    sub = meta.get("subset")
    if method == "subset" and isinstance(sub, dict):
        subset = {k: sub.get(k) for k in ("levels", "reached", "message", "simulations",
                                          "probability")}  # fmt: skip
        subset["model_check"] = sub.get("model_check")  # checked by _check_meta
        pop_kind = _samples_kind(
            sub.get("population_kind"), None, "population", state, state_file, meta_file,
            "subset.population_kind",
        )  # fmt: skip
        pop = unpack_samples(
            pop_kind, state.get("population"), str(state_file), str(meta_file), "population"
        )
        if pop is not None:
            subset["population"] = (pop, _scores(state, "population_scores", state_file, len(pop)))
    partial = meta.get("model_state_partial", False)
    check_model(model, kind, tensors, partial)
    restore_model(model, kind, tensors, partial)
    buffer = BestBuffer(keep)
    if samples is not None and len(best_scores):
        buffer.update(samples, best_scores, torch.device("cpu"))
    elif len(best_scores):
        buffer.unsaved = str(meta.get("best_samples_type"))
    result = cls(
        model=model,
        history=history,
        interrupted=flags[0],
        stopped_early=flags[1],
        method=method,
        config=config,
        timings=timings,
        best_buffer=buffer,
        subset=subset,
    )
    result.restarts = list(meta.get("restarts") or [])
    return result

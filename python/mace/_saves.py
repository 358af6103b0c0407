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
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import os
import shutil
import tempfile
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mace._core import __version__ as mace_version
from mace.errors import FormatError, InputError

#: Version of the layout written by :meth:`TuneResult.save`.
FORMAT_VERSION = 1
STATE_FILE = "state.pt"
HISTORY_FILE = "history.npz"
META_FILE = "result.json"


# --------------------------------------------------------------------------------------------
# Directories written atomically
# --------------------------------------------------------------------------------------------


def write_dir(root: Path, marker: str, write: Callable[[Path], None]) -> Path:
    """Write a directory with ``write(tmp)`` into a temporary sibling, then rename it to
    ``root``. An existing ``root`` is replaced only when it is empty or holds ``marker``
    (a previous save): never a folder of the user's other files."""
    if root.exists():
        if not root.is_dir():
            raise InputError(f"path: {str(root)!r} exists and is not a directory")
        if any(root.iterdir()) and not (root / marker).is_file():
            raise InputError(
                f"path: {str(root)!r} is a non-empty directory that holds no save "
                f"({marker}); give a new or empty directory"
            )
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.tmp-", dir=root.parent))
    try:
        os.chmod(tmp, 0o755)
        write(tmp)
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
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def verify_files(root: Path, files: dict[str, str]) -> None:
    """Raise :class:`FormatError` when a file listed in ``files`` is missing or its
    SHA-256 differs (a damaged file, or files of different saves)."""
    for name, digest in files.items():
        f = root / name
        if not f.is_file():
            raise FormatError(f"{f}: missing (the save lists it)", path=str(f))
        if sha256(f) != digest:
            raise FormatError(
                f"{f}: checksum mismatch: the file is damaged or comes from another save",
                path=str(f),
            )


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
        torch.save(payload, tmp)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_checked(path: Path, map_location: Any = "cpu") -> dict[str, Any]:
    """A dict written by :func:`save_checked` (or by ``torch.save`` without a checksum, as
    older files are), verified; :class:`FormatError` naming ``path`` when it is missing,
    not a torch file, not a dict, or its content differs from its checksum."""
    if not path.is_file():
        raise FormatError(f"{path}: missing", path=str(path))
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure to read means a damaged file
        raise FormatError(f"{path}: not a readable torch file ({type(e).__name__}: {e})",
                          path=str(path)) from e  # fmt: skip
    if not isinstance(payload, dict):
        raise FormatError(f"{path}: expected a dict, got {type(payload).__name__}", path=str(path))
    checksum = payload.pop("checksum", None)
    if checksum is not None and checksum != content_digest(payload):
        raise FormatError(
            f"{path}: checksum mismatch: the file is damaged or comes from elsewhere",
            path=str(path),
        )
    return payload


# --------------------------------------------------------------------------------------------
# Samples: tensors or dataclasses of tensors (mace.models.LatentSamples)
# --------------------------------------------------------------------------------------------


def pack_samples(x: Any) -> tuple[str | None, Any]:
    """``(kind, tensors)`` of a batch of samples, or ``(None, None)`` when it cannot be
    saved without pickling code. A dataclass is saved as its tensor fields (after its own
    ``detach()`` when it has one, which drops caches); its other fields get their defaults
    on load."""
    if x is None:
        return None, None
    if isinstance(x, Tensor):
        return "tensor", x.detach().cpu().clone()
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        detach = getattr(x, "detach", None)
        if callable(detach):
            x = detach()
        fields = {
            f.name: getattr(x, f.name).detach().cpu().clone()
            for f in dataclasses.fields(x)
            if f.init and isinstance(getattr(x, f.name), Tensor)
        }
        cls = type(x)
        return f"dataclass:{cls.__module__}:{cls.__qualname__}", fields
    return None, None


def unpack_samples(kind: str | None, tensors: Any, where: str) -> Any:
    if kind is None:
        return None
    if kind == "tensor":
        if not isinstance(tensors, Tensor):
            raise FormatError(f"{where}: expected a tensor of samples")
        return tensors
    if not kind.startswith("dataclass:") or kind.count(":") != 2:
        raise FormatError(f"{where}: unknown kind of samples {kind!r}")
    _, module, qualname = kind.split(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise FormatError(f"{where}: the sample type {module}.{qualname} cannot be imported") from e
    if not (isinstance(obj, type) and dataclasses.is_dataclass(obj)):
        raise FormatError(f"{where}: {module}.{qualname} is not a dataclass")
    if not isinstance(tensors, dict) or not all(isinstance(t, Tensor) for t in tensors.values()):
        raise FormatError(f"{where}: expected {{field: tensor}} for {qualname}")
    try:
        return obj(**tensors)
    except (TypeError, ValueError) as e:
        raise FormatError(f"{where}: cannot rebuild {qualname}: {e}") from e


# --------------------------------------------------------------------------------------------
# Model tensors
# --------------------------------------------------------------------------------------------


def model_state(model: Any) -> tuple[str, dict[str, Tensor]]:
    if callable(getattr(model, "state_dict", None)) and callable(
        getattr(model, "load_state_dict", None)
    ):
        state = model.state_dict()
        return "state_dict", {
            k: (v.detach().cpu().clone() if isinstance(v, Tensor) else v) for k, v in state.items()
        }
    params = list(model.tunable_parameters())
    return "tunable_parameters", {str(i): p.detach().cpu().clone() for i, p in enumerate(params)}


def model_delta(model: Any, base: Any) -> tuple[str, dict[str, Tensor], bool]:
    """``model``'s tensors as :func:`model_state` gives them, but for a ``state_dict`` only
    the entries that differ from ``base``'s (a tuned latent prior differs from its prior in
    a few small tensors, not in its frozen decoder); the flag says whether it is partial."""
    kind, tensors = model_state(model)
    if kind != "state_dict" or type(base) is not type(model):
        return kind, tensors, False
    own = base.state_dict()
    changed = {
        k: t
        for k, t in tensors.items()
        if not (
            isinstance(t, Tensor)
            and isinstance(own.get(k), Tensor)
            and own[k].shape == t.shape
            and own[k].dtype == t.dtype
            and torch.equal(own[k].detach().cpu(), t)
        )
    }
    return kind, changed, True


def check_model(model: Any, kind: str, tensors: dict[str, Tensor], partial: bool = False) -> None:
    """Raise :class:`InputError` unless ``restore_model`` would succeed (touches nothing).
    ``partial``: ``tensors`` holds only the entries that differ from the model's."""
    if kind == "state_dict":
        if not callable(getattr(model, "load_state_dict", None)):
            raise InputError(
                f"model: a {type(model).__name__} has no load_state_dict, but the run was saved "
                "from a state_dict"
            )
        own = model.state_dict()
        missing = [] if partial else sorted(set(own) - set(tensors))
        extra = sorted(set(tensors) - set(own))
        if missing or extra:
            raise InputError(
                f"model: does not match the saved state (missing {missing[:5]}, "
                f"unexpected {extra[:5]})"
            )
        for k, v in own.items():
            if k not in tensors:
                continue
            saved = tensors[k]
            if isinstance(v, Tensor) and (
                not isinstance(saved, Tensor) or tuple(v.shape) != tuple(saved.shape)
            ):
                got = tuple(saved.shape) if isinstance(saved, Tensor) else type(saved).__name__
                raise InputError(
                    f"model: does not match the saved state: {k} has shape "
                    f"{tuple(v.shape)}, the saved run has {got}"
                )
        return
    if kind != "tunable_parameters":
        raise FormatError(f"unknown model_state {kind!r} in the saved result")
    if not callable(getattr(model, "tunable_parameters", None)):
        raise InputError(f"model: a {type(model).__name__} has no tunable_parameters()")
    params = list(model.tunable_parameters())
    if len(params) != len(tensors):
        raise InputError(
            f"model: has {len(params)} tunable parameters, the saved run has {len(tensors)}"
        )
    for i, p in enumerate(params):
        saved = tensors.get(str(i))
        if not isinstance(saved, Tensor) or p.shape != saved.shape:
            got = tuple(saved.shape) if isinstance(saved, Tensor) else None
            raise InputError(
                f"model: tunable parameter {i} has shape {tuple(p.shape)}, saved {got}"
            )


def restore_model(model: Any, kind: str, tensors: dict[str, Tensor], partial: bool = False) -> None:
    check_model(model, kind, tensors, partial)
    if kind == "state_dict":
        try:
            model.load_state_dict(tensors, strict=not partial)
        except (RuntimeError, KeyError, ValueError) as e:
            raise InputError(f"model: does not match the saved state: {e}") from e
        return
    with torch.no_grad():
        for i, p in enumerate(model.tunable_parameters()):
            p.copy_(tensors[str(i)])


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
        }

    def write(tmp: Path) -> None:
        torch.save(state, tmp / STATE_FILE)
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
    "model_state_partial": (bool,),
    "best_keep": (int,),
    "best_samples_saved": (bool,),
    "best_samples_kind": (str, type(None)),
    "best_samples_type": (str, type(None)),
    "subset": (dict, type(None)),
    "restarts": (list, type(None)),
    "files": (dict,),
    "checksum": (str,),
}


def _check_meta(meta: dict[str, Any], file: Path) -> None:
    def bad(key: str, what: str) -> FormatError:
        return FormatError(f"{file}: {key}: expected {what}, got {meta.get(key)!r}", path=str(file))

    def fits(x: Any, types: tuple[type, ...]) -> bool:
        return isinstance(x, types) and (bool in types or not isinstance(x, bool))

    if "checksum" in meta and meta["checksum"] != meta_checksum(meta):
        raise FormatError(
            f"{file}: checksum mismatch: the file is damaged or was edited", path=str(file)
        )
    for key in _META_TYPES:
        if key not in meta:
            raise FormatError(f"{file}: {key}: missing", path=str(file))
    for key, types in (_META_TYPES | _OPTIONAL_META_TYPES).items():
        if key in meta and not fits(meta[key], types):
            raise bad(key, " or ".join(t.__name__ for t in types))
    if not all(fits(x, (int, float)) for x in meta["timings"].values()):
        raise bad("timings", "numbers")
    if meta["model_state"] not in ("state_dict", "tunable_parameters"):
        raise bad("model_state", "'state_dict' or 'tunable_parameters'")


def _read_meta(root: Path) -> dict[str, Any]:
    meta_file = root / META_FILE
    if not meta_file.is_file():
        raise FormatError(f"path: {str(root)!r} holds no saved TuneResult ({META_FILE})")
    try:
        meta = json.loads(meta_file.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise FormatError(f"{meta_file}: not valid JSON ({e})", path=str(meta_file)) from e
    if not isinstance(meta, dict):
        raise FormatError(f"{meta_file}: expected a JSON object", path=str(meta_file))
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise FormatError(
            f"path: {str(root)!r} has format_version {version!r}; this mace reads {FORMAT_VERSION}",
            path=str(meta_file),
        )
    _check_meta(meta, meta_file)
    return meta


def load_result(cls: type, path: str | os.PathLike[str], model: Any) -> Any:
    """:meth:`mace.TuneResult.load`: every file is read and checked before ``model`` is
    touched."""
    from mace.tuning import History, _BestBuffer

    root = Path(path)
    meta = _read_meta(root)
    meta_file = root / META_FILE
    files = meta.get("files")
    if files is not None:
        if not isinstance(files, dict):
            raise FormatError(f"{meta_file}: files: expected an object", path=str(meta_file))
        verify_files(root, files)
    try:
        state = torch.load(root / STATE_FILE, map_location="cpu", weights_only=True)
        with np.load(root / HISTORY_FILE, allow_pickle=False) as npz:
            history = History(**{name: npz[name] for name in History.COLUMNS if name in npz})
        method = str(meta["method"])
        config = dict(meta["config"])
        timings = {k: float(v) for k, v in meta["timings"].items()}
        flags = bool(meta["interrupted"]), bool(meta["stopped_early"])
        kind = meta["model_state"]
        keep = int(meta.get("best_keep", 1))
        tensors = state["model"]
        best_scores = state["best_scores"]
    except FormatError:
        raise
    except (OSError, RuntimeError, EOFError, KeyError, TypeError, ValueError) as e:
        raise FormatError(f"path: {str(root)!r}: damaged save ({type(e).__name__}: {e})") from e
    sample_kind = meta.get("best_samples_kind")
    if sample_kind is None and meta.get("best_samples_saved"):
        sample_kind = "tensor"  # saves before the kinds were recorded
    samples = unpack_samples(sample_kind, state.get("best_samples"), str(root / STATE_FILE))
    subset: dict[str, Any] | None = None
    sub = meta.get("subset")
    if method == "subset" and isinstance(sub, dict):
        subset = {k: sub.get(k) for k in ("levels", "reached", "message", "simulations",
                                          "probability")}  # fmt: skip
        pop = unpack_samples(
            sub.get("population_kind"), state.get("population"), str(root / STATE_FILE)
        )
        if pop is not None:
            subset["population"] = (pop, state["population_scores"])
    partial = bool(meta.get("model_state_partial", False))
    check_model(model, kind, tensors, partial)
    restore_model(model, kind, tensors, partial)
    buffer = _BestBuffer(keep)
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

"""What ``mace view`` shows, on disk: ``view.json`` and ``view.npz`` in a demo's or an
inference's folder, and the reader of those and of a :meth:`mace.TuneResult.save` folder.

``mace demo|infer`` write (next to the figures)::

    view.json   format "mace-view" 1: the domain, the observation's name, the methods (in
                order) and their labels, the table (method label -> metric -> value), the
                tuning's timing split, the schedule and its level, subset messages, the
                machine line, and which arrays view.npz holds
    view.npz    float32 arrays (np.savez, no pickles): the observation's (``observation``
                cloud, ``truth``, finger ``contacts`` / ``directions`` / ``touched``,
                ``plane``, ``camera``, reach ``target``), and per method ``m``
                ``samples.m``, ``scores.m`` (at most :data:`MAX_VIEW_SAMPLES` of each),
                subset ``population.m`` / ``population_scores.m``, reach ``best.m``
    view-scene.json   the reach scene (:func:`mace.tasks.scenes.write`)

Every file is read as hostile (:mod:`mace._files`): sizes bounded before reading, JSON with
bounded nesting, npz entries checked on their headers (plain numeric arrays of a known name,
of at most :data:`MAX_ARRAY_ELEMENTS` elements, no pickles) before anything is allocated.
Problems are :class:`~mace.errors.FormatError` naming the file and the entry.
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mace import _files
from mace.errors import FormatError

__all__ = ["MAX_VIEW_SAMPLES", "ViewData", "load", "write_view"]

VIEW_JSON = "view.json"
VIEW_NPZ = "view.npz"
VIEW_SCENE = "view-scene.json"
FORMAT = "mace-view"
VERSION = 1
#: The most samples of one method a demo's folder keeps for the view (64 clouds of 2048
#: points: 1.5 MB per method).
MAX_VIEW_SAMPLES = 64
#: The most reach configurations of one method kept (the first batch's, in draw order).
MAX_VIEW_CONFIGURATIONS = 1024
#: The largest ``view.json`` and ``view.npz`` read.
MAX_JSON_BYTES = 4 * 1024**2
MAX_NPZ_BYTES = 1024**3
#: The most entries of a ``view.npz`` and elements of one of its arrays.
MAX_ENTRIES = 256
MAX_ARRAY_ELEMENTS = 64 * 1024**2
#: The largest ``state.pt`` of a TuneResult folder read.
MAX_STATE_BYTES = 2 * 1024**3

_KEY = re.compile(
    r"(observation|truth|contacts|directions|touched|plane|camera|target)"
    r"|(samples|scores|population|population_scores|best)\.[a-z0-9_+\-]{1,40}"
)
_DOMAINS = ("completion", "grasp", "reach", "result")


@dataclass
class ViewData:
    """A folder's content, checked: what the viewer draws.

    Attributes:
        folder: the folder read.
        domain: ``"completion"``, ``"grasp"``, ``"reach"``, or ``"result"`` (a
            :meth:`~mace.TuneResult.save` folder, whose observation is not known).
        meta: ``view.json``'s document (or what ``result.json`` gives).
        arrays: name -> float32 array (see the module doc).
        scene: the reach :class:`~mace.tasks.Scene` (None elsewhere).
        notes: what the folder lacks, said in the panel.
    """

    folder: Path
    domain: str
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    scene: Any = None
    notes: list[str] = field(default_factory=list)

    @property
    def methods(self) -> list[str]:
        """The methods with samples, in the folder's order."""
        listed = [m for m in self.meta.get("methods", []) if f"samples.{m}" in self.arrays]
        extra = sorted(
            k.split(".", 1)[1]
            for k in self.arrays
            if k.startswith("samples.") and k.split(".", 1)[1] not in listed
        )
        return listed + extra

    def label(self, method: str) -> str:
        """The method's name in tables (``view.json``'s labels)."""
        labels = self.meta.get("labels", {})
        return str(labels.get(method, method)) if isinstance(labels, dict) else method


# --------------------------------------------------------------------------------------------
# writing (mace demo|infer)
# --------------------------------------------------------------------------------------------


def _finite_or_none(x: Any) -> Any:
    if isinstance(x, tuple):
        return [_finite_or_none(y) for y in x]
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _f32(x: Any) -> np.ndarray:
    import torch

    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.ascontiguousarray(np.asarray(x, dtype=np.float32))


def write_view(
    domain: Any,
    observation: Any,
    runs: Mapping[str, Any],
    out: Path,
    *,
    table: Mapping[str, Mapping[str, Any]],
    timing: Mapping[str, float],
    schedule: Any,
    seed: int,
) -> list[str]:
    """Write ``view.json`` and ``view.npz`` (and the reach scene) of one demo or inference
    into ``out``; returns their paths. ``domain`` gives the observation's arrays
    (:meth:`~mace.domains._base.Domain.view_arrays`) and each run's samples and scores
    (:meth:`~mace.domains._base.Domain.view_samples`)."""
    from mace._machine import machine_line

    out.mkdir(parents=True, exist_ok=True)
    arrays = {k: _f32(x) for k, x in domain.view_arrays(observation, out).items()}
    methods = []
    messages = {}
    for m, r in runs.items():
        if r.samples is None:
            continue
        got = domain.view_samples(r.samples, observation)
        if got is None:
            continue
        methods.append(m)
        for k, x in got.items():
            arrays[f"{k}.{m}"] = _f32(x)
        pop = getattr(r.result, "population", None) if r.result is not None else None
        if pop is not None and len(pop[1]):
            got = domain.view_samples(pop[0], observation, cap=False)
            if got is not None:
                x = _f32(got["samples"])
                keep = MAX_VIEW_SAMPLES if x.ndim == 3 else MAX_VIEW_CONFIGURATIONS
                arrays[f"population.{m}"] = x[:keep]
                arrays[f"population_scores.{m}"] = _f32(got["scores"])[:keep]
        if r.result is not None and r.result.method == "subset":
            messages[m] = str(r.result.message)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "domain": domain.name,
        "observation": str(observation.name),
        "group": str(getattr(observation, "group", "")),
        "seed": int(seed),
        "methods": methods,
        "labels": {m: domain.label(m) for m in runs},
        "table": {c: {k: _finite_or_none(x) for k, x in row.items()} for c, row in table.items()},
        "timing": {k: _finite_or_none(x) for k, x in timing.items()},
        "schedule": schedule.describe(),
        "level": _finite_or_none(schedule.level) if schedule.level is not None else None,
        "messages": messages,
        "machine": machine_line(),
        "arrays": sorted(arrays),
    }
    np.savez(out / VIEW_NPZ, **arrays)
    (out / VIEW_JSON).write_text(json.dumps(meta, indent=1) + "\n")
    files = [str(out / VIEW_JSON), str(out / VIEW_NPZ)]
    if (out / VIEW_SCENE).exists():
        files.append(str(out / VIEW_SCENE))
    return files


# --------------------------------------------------------------------------------------------
# reading (mace view)
# --------------------------------------------------------------------------------------------


def _bad(path: Path, what: str) -> FormatError:
    return FormatError(f"{path}: {what}", path=str(path))


def _read_json(path: Path, limit: int) -> dict[str, Any]:
    try:
        doc = _files.parse_json(_files.read_text(path, limit))
    except _files.FileProblem as e:
        raise _bad(path, f"expected {e.expected}, got {e.got}") from None
    if not isinstance(doc, dict):
        raise _bad(path, f"expected a JSON object, got {type(doc).__name__}")
    return doc


def _npy_header(f: Any) -> tuple[tuple[int, ...], np.dtype]:
    from mace._saves import _npy_header as header

    return header(f)


def read_npz(path: Path, limit: int = MAX_NPZ_BYTES) -> dict[str, np.ndarray]:
    """The arrays of a ``view.npz``: known names only, plain float / int / bool arrays of at
    most :data:`MAX_ARRAY_ELEMENTS` elements whose data fits their stored entry, as float32;
    every non-finite value is refused. No pickles."""
    try:
        data = _files.read_regular(path, limit)
    except _files.FileProblem as e:
        raise _bad(path, f"expected {e.expected}, got {e.got}") from None
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            infos = z.infolist()
            if len(infos) > MAX_ENTRIES:
                raise ValueError(f"{len(infos)} entries (at most {MAX_ENTRIES})")
            for info in infos:
                name = info.filename.removesuffix(".npy")
                if info.filename != f"{name}.npy" or not _KEY.fullmatch(name) or name in out:
                    raise ValueError(f"an unexpected entry {info.filename[:60]!r}")
                if info.compress_type != zipfile.ZIP_STORED or info.file_size > len(data):
                    raise ValueError(f"a compressed or oversized entry {name}")
                with z.open(info) as f:
                    shape, dtype = _npy_header(f)
                    n = math.prod(shape)
                    if dtype.kind not in "biuf" or dtype.hasobject or len(shape) > 3:
                        raise ValueError(f"{name}: a {dtype} array of shape {shape}")
                    if n > MAX_ARRAY_ELEMENTS or n * dtype.itemsize > info.file_size:
                        raise ValueError(f"{name}: shape {shape} larger than the entry")
                with z.open(info) as f:
                    arr = np.lib.format.read_array(f, allow_pickle=False)
                arr = np.asarray(arr, dtype=np.float32)
                if name.startswith("best."):  # batches without an answer are NaN rows
                    ok = np.all(np.isfinite(arr) | np.isnan(arr))
                else:
                    ok = np.all(np.isfinite(arr))
                if not ok:
                    raise ValueError(f"{name}: non-finite values")
                out[name] = arr
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError,
            TypeError, KeyError, RuntimeError, NotImplementedError) as e:  # fmt: skip
        raise _bad(path, f"not a readable view.npz ({str(e)[:200] or type(e).__name__})") from None
    return out


def _check_shapes(path: Path, domain: str, arrays: dict[str, np.ndarray]) -> None:
    """Each array's shape as the viewer uses it (a named element on failure)."""

    def need(name: str, ok: bool, what: str) -> None:
        if not ok:
            raise _bad(path, f"{name}: expected {what}, got shape {arrays[name].shape}")

    for name, a in arrays.items():
        kind = name.split(".", 1)[0]
        if kind in ("observation", "truth", "contacts", "directions"):
            need(name, a.ndim == 2 and a.shape[1] == 3, "(n, 3)")
        elif kind in ("plane",):
            need(name, a.shape == (4,), "(4,) normal and offset")
        elif kind in ("camera", "target"):
            need(name, a.shape in ((3,), (7,)), "(3,) or (7,)")
        elif kind in ("touched", "scores", "population_scores"):
            need(name, a.ndim == 1, "(n,)")
        elif kind in ("samples", "population"):
            want = a.ndim == 2 if domain == "reach" else (a.ndim == 3 and a.shape[2] == 3)
            if domain == "result":
                want = a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)
            need(name, want, "(n, dof)" if domain == "reach" else "(n, points, 3)")
        elif kind == "best":
            need(name, a.ndim == 2, "(batches, dof)")
    for name, a in arrays.items():
        kind, _, m = name.partition(".")
        if kind in ("scores", "population_scores"):
            of = ("samples." if kind == "scores" else "population.") + m
            if of not in arrays or len(arrays[of]) != len(a):
                raise _bad(path, f"{name}: expected one score per row of {of}")


def load(folder: str | Path) -> ViewData:
    """Read a folder for the viewer: one ``mace demo|infer`` wrote (``view.json``), or one
    :meth:`mace.TuneResult.save` wrote (``result.json``; the observation is then unknown:
    only the best samples and the subset population are shown). A folder of an older mace
    without ``view.json`` but with ``model/`` is read through its ``model/``.

    Raises:
        FormatError: a missing, unreadable or malformed file, named with its element.
    """
    root = Path(folder)
    if not root.is_dir():
        raise FormatError(f"{root}: expected a folder that mace demo|infer or TuneResult.save "
                          "wrote, got no such folder", path=str(root))  # fmt: skip
    if (root / VIEW_JSON).exists():
        return _load_view(root)
    if (root / "result.json").exists():
        return _load_result(root)
    if (root / "model" / "result.json").exists():
        data = _load_result(root / "model")
        data.notes.insert(0, f"{root} has no {VIEW_JSON} (an older mace?): showing model/")
        return data
    raise FormatError(
        f"{root}: neither {VIEW_JSON} (mace demo|infer) nor result.json (TuneResult.save) in "
        "it; rerun mace demo|infer with this mace to write view.json",
        path=str(root),
    )


def _load_view(root: Path) -> ViewData:
    path = root / VIEW_JSON
    meta = _read_json(path, MAX_JSON_BYTES)
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise _bad(path, f"expected format {FORMAT!r} version {VERSION}")
    domain = meta.get("domain")
    if domain not in _DOMAINS[:3]:
        raise _bad(path, f"domain: expected one of {', '.join(_DOMAINS[:3])}, got {domain!r}")
    for key, kind in (("methods", list), ("labels", dict), ("table", dict), ("timing", dict)):
        if not isinstance(meta.get(key), kind):
            raise _bad(path, f"{key}: expected a JSON {kind.__name__}")
    if not all(isinstance(m, str) and len(m) <= 40 for m in meta["methods"]):
        raise _bad(path, "methods: expected method names")
    npz = root / VIEW_NPZ
    arrays = read_npz(npz)
    _check_shapes(npz, domain, arrays)
    data = ViewData(root, domain, meta, arrays)
    if domain == "reach":
        data.scene = _read_scene(root / VIEW_SCENE)
    missing = [m for m in meta["methods"] if f"samples.{m}" not in arrays]
    if missing:
        data.notes.append(f"no samples saved for {', '.join(missing)}")
    if domain != "reach" and "truth" not in arrays:
        data.notes.append("the truth is not known (an observation from a file)")
    return data


def _read_scene(path: Path) -> Any:
    from mace.errors import InputError
    from mace.tasks import scenes

    if not path.exists():
        raise _bad(path, "missing: the reach scene (rerun mace demo|infer reach)")
    try:
        return scenes.read(path)
    except InputError as e:
        raise FormatError(str(e), path=str(path)) from None


def _load_result(root: Path) -> ViewData:
    """A TuneResult.save folder: its checked ``result.json`` and the samples of its
    ``state.pt`` (read with ``weights_only=True``), no model rebuilt."""
    import torch

    from mace import _saves
    from mace.inference import saves as _result_saves

    meta = _result_saves._read_meta(root)
    state_file = root / _saves.STATE_FILE
    blob = _saves.read_bytes(state_file, MAX_STATE_BYTES)
    _saves.verify_files(root, meta["files"], {_saves.STATE_FILE: blob})
    state = _result_saves._read_state(blob, state_file)
    arrays: dict[str, np.ndarray] = {}
    notes = ["a TuneResult folder: the observation is unknown (no view.json)"]
    method = str(meta.get("method", "mace"))
    key = re.sub(r"[^a-z0-9_+\-]", "_", method.lower())[:40] or "mace"

    def plain(x: Any) -> np.ndarray | None:
        if isinstance(x, dict):
            x = x.get("points")
        if not isinstance(x, torch.Tensor) or not x.is_floating_point():
            return None
        a = x.detach().cpu().float().numpy()
        if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
            return None
        if a.size > MAX_ARRAY_ELEMENTS or not np.all(np.isfinite(a)):
            return None
        return np.ascontiguousarray(a)

    best = plain(state.get("best_samples"))
    scores = state.get("best_scores")
    if best is not None and isinstance(scores, torch.Tensor) and len(scores) == len(best):
        arrays[f"samples.{key}"] = best[:MAX_VIEW_SAMPLES]
        arrays[f"scores.{key}"] = scores.detach().cpu().float().numpy()[:MAX_VIEW_SAMPLES]
    else:
        notes.append("its best samples were not saved as clouds or vectors")
    pop = plain(state.get("population"))
    pscores = state.get("population_scores")
    if pop is not None and isinstance(pscores, torch.Tensor) and len(pscores) == len(pop):
        arrays[f"population.{key}"] = pop
        arrays[f"population_scores.{key}"] = pscores.detach().cpu().float().numpy()
    for k in list(arrays):
        if not np.all(np.isfinite(arrays[k])):
            del arrays[k]
    timings = meta.get("timings", {})
    view_meta = {
        "domain": "result",
        "methods": [key] if f"samples.{key}" in arrays else [],
        "labels": {key: method},
        "table": {},
        "timing": {k: x for k, x in timings.items() if isinstance(x, (int, float))},
        "schedule": "",
        "level": (meta.get("subset") or {}).get("levels", [None])[-1]
        if meta.get("subset")
        else None,
        "messages": {key: (meta.get("subset") or {}).get("message", "")}
        if meta.get("subset")
        else {},
    }
    return ViewData(root, "result", view_meta, arrays, notes=notes)

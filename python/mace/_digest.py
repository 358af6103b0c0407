"""Content digests of what a campaign checkpoint is tied to: its tasks, its prior, its
arguments.

A digest must be the same in every process that builds the same object, so nothing that
holds a memory address (``repr`` of a plain object, of a lambda, of an XML element, of a
Rust-backed handle) ever goes into it. What does:

- numbers, strings, bytes, ``None``: their type and value;
- tensors and arrays: dtype, shape and bytes (sparse tensors densified, GPU tensors copied to
  the CPU); object arrays element by element;
- lists, tuples, dicts (keys in the order of their digests), sets, dataclasses, named
  tuples, enums, and objects with a ``__dict__`` or ``__slots__``: their type's qualified
  name and their fields;
- ``torch.nn.Module``: its class and ``state_dict``, and the public attributes of each
  submodule;
- random generators (numpy's and torch's): their state;
- module-level functions and classes: their qualified name;
- mace's own tasks by what they score against (:func:`task_digest`): a
  :class:`~mace.tasks.ReachTask` by its target, its obstacles, its checker settings and its
  robot's :meth:`~mace.robots.UrdfRobot.content_digest` (the URDF and mesh bytes, the base
  pose, the held joints), never by the kinematic chain's handle.

An object may say what identifies it with a ``__mace_digest__()`` method (or, for a task, a
``digest()`` method) returning a string, bytes, or any digestable value. Anything else whose
only identity is a memory address (a lambda, a nested function, an object with the default
``repr`` and no fields) raises :class:`Undigestable`, with the path to it.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import math
import re
import types
from pathlib import PurePath
from typing import Any

import numpy as np
import torch
from torch import Tensor

__all__ = ["Undigestable", "digest", "prior_digest", "task_digest"]

#: The deepest nesting of containers / fields followed.
MAX_DEPTH = 64
_ADDRESS = re.compile(r"\bat 0x[0-9a-fA-F]+|\b0x[0-9a-fA-F]{6,}")


class Undigestable(TypeError):
    """An object whose content cannot be digested; ``where`` is the path to it
    (``task.checker.fn``) and ``what`` says what it is."""

    def __init__(self, where: str, what: str) -> None:
        super().__init__(f"{where}: {what}")
        self.where = where
        self.what = what


class _Walker:
    def __init__(self) -> None:
        self.memo: dict[int, bytes] = {}
        self.active: dict[int, int] = {}  # id → depth, for cycles
        self.keep: list[Any] = []  # keeps memoised objects alive (their ids stay unique)

    # one digest (32 bytes) per value
    def __call__(self, x: Any, where: str, depth: int = 0) -> bytes:
        if x is None or isinstance(x, (bool, int, float, complex, str, bytes)):
            return _leaf(x)
        key = id(x)
        if key in self.memo:
            return self.memo[key]
        if key in self.active:  # a cycle: named by how far up it closes
            return _h(b"cycle", str(depth - self.active[key]).encode())
        if depth > MAX_DEPTH:
            raise Undigestable(where, f"nested more than {MAX_DEPTH} levels deep")
        self.active[key] = depth
        try:
            out = _h(_type_name(x).encode(), self._content(x, where, depth + 1))
        finally:
            del self.active[key]
        self.memo[key] = out
        self.keep.append(x)
        return out

    def _fields(self, items: Any, where: str, depth: int) -> bytes:
        """Digest of ``(name, value)`` pairs in the given order."""
        parts = []
        for name, value in items:
            parts.append(_h(str(name).encode("utf-8", "surrogatepass")))
            parts.append(self(value, f"{where}.{name}", depth))
        return _h(*parts)

    def _content(self, x: Any, where: str, depth: int) -> bytes:  # noqa: C901, PLR0911, PLR0912
        own = _own_digest(x)
        if own is not None:
            try:
                value = own()
            except Exception as e:  # noqa: BLE001 - a user's method: say which one failed
                raise Undigestable(
                    where, f"its __mace_digest__() raised {type(e).__name__}: {e}"
                ) from e
            if isinstance(value, str):
                return _h(b"own", value.encode("utf-8", "surrogatepass"))
            if isinstance(value, bytes):
                return _h(b"own", value)
            return _h(b"own", self(value, f"{where}.__mace_digest__()", depth))
        if isinstance(x, Tensor):
            return _tensor(x, where)
        if isinstance(x, np.ndarray):
            if x.dtype.hasobject:
                return _h(
                    repr(x.shape).encode(),
                    *(self(e, f"{where}[{i}]", depth) for i, e in enumerate(x.reshape(-1))),
                )
            return _h(x.dtype.str.encode(), repr(x.shape).encode(), np.ascontiguousarray(x).data)
        if isinstance(x, np.generic):
            return _h(x.dtype.str.encode(), np.asarray(x).tobytes())
        if isinstance(x, enum.Enum):
            return _h(x.name.encode(), self(x.value, f"{where}.value", depth))
        if isinstance(x, dict):
            items = sorted(
                (self(k, f"{where} key", depth), self(v, f"{where}[{k!r}]", depth))
                for k, v in x.items()
            )
            return _h(*(a + b for a, b in items))
        if isinstance(x, (list, tuple)):
            fields = getattr(type(x), "_fields", None)
            if isinstance(x, tuple) and isinstance(fields, tuple):  # a named tuple
                return self._fields(zip(fields, x, strict=False), where, depth)
            return _h(
                str(len(x)).encode(), *(self(e, f"{where}[{i}]", depth) for i, e in enumerate(x))
            )
        if isinstance(x, (set, frozenset)):
            return _h(*sorted(self(e, f"{where} item", depth) for e in x))
        if isinstance(x, (bytearray, memoryview)):
            return _h(bytes(x))
        if isinstance(x, (range, slice, PurePath, torch.dtype, torch.device, np.dtype)):
            return _h(str(x).encode() if not isinstance(x, np.dtype) else x.str.encode())
        if isinstance(x, torch.nn.Module):
            return self._module(x, where, depth)
        if isinstance(x, np.random.Generator):
            return self(x.bit_generator.state, f"{where}.bit_generator.state", depth)
        if isinstance(x, np.random.RandomState):
            return self(x.get_state(legacy=False), f"{where}.get_state()", depth)
        if isinstance(x, torch.Generator):
            return _h(str(x.device).encode(), _tensor(x.get_state(), where))
        if isinstance(x, functools.partial):
            return _h(
                self(x.func, f"{where}.func", depth),
                self(x.args, f"{where}.args", depth),
                self(x.keywords, f"{where}.keywords", depth),
            )
        if isinstance(x, types.MethodType):
            return _h(
                self(x.__self__, f"{where}.__self__", depth), x.__func__.__qualname__.encode()
            )
        if isinstance(x, types.BuiltinFunctionType):
            owner = getattr(x, "__self__", None)
            if owner is not None and not isinstance(owner, (type, types.ModuleType)):
                # a method of a C object ([].append): its object and its name
                return _h(self(owner, f"{where}.__self__", depth), x.__qualname__.encode())
            if getattr(x, "__module__", None) is None and isinstance(owner, type):
                return _h(_named(owner, where), x.__qualname__.encode())
        if isinstance(x, (type, types.FunctionType, types.BuiltinFunctionType, types.ModuleType)):
            return _named(x, where)
        if dataclasses.is_dataclass(x):
            return self._fields(
                ((f.name, getattr(x, f.name)) for f in dataclasses.fields(x)), where, depth
            )
        state = _state(x)
        if state is not None:
            return self._fields(sorted(state.items()), where, depth)
        text = repr(x)
        if type(x).__repr__ is not object.__repr__ and not _ADDRESS.search(text):
            return _h(b"repr", text.encode("utf-8", "surrogatepass"))
        raise Undigestable(
            where,
            f"a {_type_name(x)} whose only identity is its memory address ({_short(text)})",
        )

    def _module(self, m: torch.nn.Module, where: str, depth: int) -> bytes:
        parts = [self(dict(m.state_dict()), f"{where}.state_dict()", depth)]
        for name, sub in m.named_modules():
            public = {k: e for k, e in vars(sub).items() if not k.startswith("_")}
            label = f"{where}.{name}" if name else where
            parts.append(_h(name.encode(), _type_name(sub).encode()))
            parts.append(self._fields(sorted(public.items()), label, depth))
        return _h(*parts)


def _h(*parts: Any) -> bytes:
    h = hashlib.sha256()
    for p in parts:
        b = bytes(p) if not isinstance(p, bytes) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.digest()


def _leaf(x: Any) -> bytes:
    if isinstance(x, str):
        return _h(b"str", x.encode("utf-8", "surrogatepass"))
    if isinstance(x, bytes):
        return _h(b"bytes", x)
    if isinstance(x, float) and math.isnan(x):
        return _h(b"float", b"nan")
    return _h(type(x).__name__.encode(), repr(x).encode())


def _tensor(t: Tensor, where: str) -> bytes:
    t = t.detach()
    if t.is_meta:
        raise Undigestable(where, "a meta tensor (it has no values)")
    if t.layout != torch.strided:
        t = t.to_dense()
    if t.is_conj():
        t = t.resolve_conj()
    if t.is_neg():
        t = t.resolve_neg()
    t = t.cpu().contiguous()
    raw = t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b""
    return _h(str(t.dtype).encode(), repr(tuple(t.shape)).encode(), raw)


def _type_name(x: Any) -> str:
    t = type(x)
    return f"{t.__module__}.{t.__qualname__}"


def _named(x: Any, where: str) -> bytes:
    """A function, class or module by its qualified name; refused when that name is not
    a path anyone can import (a lambda, a function defined inside another)."""
    module = getattr(x, "__module__", None) if not isinstance(x, types.ModuleType) else x.__name__
    qualname = getattr(x, "__qualname__", None) or getattr(x, "__name__", None) or ""
    if isinstance(x, types.ModuleType):
        return _h(b"module", x.__name__.encode())
    if "<lambda>" in qualname or "<locals>" in qualname or not qualname or module is None:
        kind = "a lambda" if "<lambda>" in qualname else f"the local {_short(repr(x))}"
        raise Undigestable(where, f"{kind}: its only identity is its memory address")
    return _h(b"named", str(module).encode(), qualname.encode())


def _state(x: Any) -> dict[str, Any] | None:
    """The fields of a plain object (``__dict__`` and ``__slots__``), or None."""
    out: dict[str, Any] = {}
    found = False
    d = getattr(x, "__dict__", None)
    if isinstance(d, dict):
        out.update(d)
        found = True
    for cls in type(x).__mro__:
        slots = cls.__dict__.get("__slots__", ())
        if isinstance(slots, str):
            slots = (slots,)
        for s in slots:
            if s in ("__dict__", "__weakref__"):
                continue
            found = True
            if hasattr(x, s):
                out[s] = getattr(x, s)
    if not found or (not out and type(x).__repr__ is not object.__repr__):
        return None
    return out


def _own_digest(x: Any) -> Any:
    if isinstance(x, type):
        return None
    fn = getattr(x, "__mace_digest__", None)
    return fn if callable(fn) else None


def _short(text: str, n: int = 80) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


def digest(obj: Any, where: str = "object") -> str:
    """The SHA-256 (hex) of ``obj``'s content (see the module doc); :class:`Undigestable`
    names the part that has none."""
    return _Walker()(obj, where).hex()


# --------------------------------------------------------------------------------------------
# Tasks and priors
# --------------------------------------------------------------------------------------------


def _task_fields(task: Any) -> dict[str, Any] | None:
    """The content of one of mace's own tasks, from its public state; None for others."""
    from mace.tasks.completion import CompletionTask
    from mace.tasks.grasp import GraspTask
    from mace.tasks.reach import ReachTask

    if isinstance(task, ReachTask):
        c = task.checker
        return {
            "target": task.target,
            "robot": task.robot,
            "obstacles": tuple(task.obstacles),
            "floor": c.floor,
            "self_collision": c.self_collision,
            "margin": c.margin,
            "geometry": c.geometry,
        }
    if isinstance(task, GraspTask):
        return {
            name: getattr(task, name)
            for name in (
                "directions",
                "radius",
                "form",
                "tau",
                "miss_cost",
                "contacts",
                "observation",
                "ground_truth_kind",
            )  # fmt: skip
        }
    if isinstance(task, CompletionTask):
        return {
            "partial": task.partial,
            "plane": task.plane,
            "k": task.k,
            "tau": task.tau,
            "one_sided": task.one_sided,
        }
    return None


class _TaskWalker(_Walker):
    """A walker that digests robots by their content digest and arm checkers by their
    settings (their Rust handles have no content of their own)."""

    def _content(self, x: Any, where: str, depth: int) -> bytes:
        from mace.collision import ArmChecker
        from mace.robots import UrdfRobot

        if isinstance(x, UrdfRobot):
            return _h(b"robot", x.content_digest().encode())
        if isinstance(x, ArmChecker):
            return self._fields(
                [
                    ("robot", x.robot),
                    ("obstacles", tuple(x.obstacles)),
                    ("floor", x.floor),
                    ("self_collision", x.self_collision),
                    ("margin", x.margin),
                    ("geometry", x.geometry),
                ],
                where,
                depth,
            )
        if _own_digest(x) is None:
            fields = _task_fields(x)
            if fields is not None:
                # a subclass's own attributes count too
                extra = {k: e for k, e in (_state(x) or {}).items() if k not in _KNOWN}
                return self._fields(sorted((fields | extra).items()), where, depth)
        return super()._content(x, where, depth)


#: The attributes of mace's tasks that :func:`_task_fields` covers (or that hold handles).
_KNOWN = frozenset(
    {
        "target", "robot", "checker", "directions", "radius", "form", "tau", "miss_cost",
        "contacts", "observation", "ground_truth_kind", "partial", "plane", "k", "one_sided",
    }
)  # fmt: skip


def task_digest(task: Any, where: str = "task") -> str:
    """The SHA-256 of a task's content: its ``__mace_digest__()`` or ``digest()`` when it
    has one, mace's own tasks by what they score against, any other task by its fields.

    Raises:
        Undigestable: a part of the task has no content of its own (a lambda, ...).
    """
    own = getattr(task, "__mace_digest__", None)
    if not callable(own):
        own = getattr(task, "digest", None)
    if callable(own) and not isinstance(task, type):
        try:
            value = own()
        except Exception as e:  # noqa: BLE001 - a user's method: say which one failed
            raise Undigestable(where, f"its digest() raised {type(e).__name__}: {e}") from e
        if isinstance(value, str):
            return _h(b"task", _type_name(task).encode(), value.encode()).hex()
        if isinstance(value, bytes):
            return _h(b"task", _type_name(task).encode(), value).hex()
        return _h(b"task", _TaskWalker()(value, f"{where}.digest()")).hex()
    return _TaskWalker()(task, where).hex()


def prior_digest(model: Any) -> str:
    """The SHA-256 of a prior: its class and its ``state_dict`` (or, for a model without
    one, its ``tunable_parameters()``)."""
    walker = _Walker()
    if callable(getattr(model, "state_dict", None)):
        state: Any = dict(model.state_dict())
        kind = b"state_dict"
    else:
        state = [p.detach() for p in model.tunable_parameters()]
        kind = b"tunable_parameters"
    return _h(_type_name(model).encode(), kind, walker(state, "model.state_dict()")).hex()

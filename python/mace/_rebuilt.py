"""Objects that pickle as the call that made them (robots, arm checkers: their Rust-core
handles do not pickle)."""

from __future__ import annotations

from typing import Any


def _rebuild(cls: type, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
    return cls(*args, **kwargs)


class Rebuilt:
    """Pickled as the call that made it: an object holding Rust-core handles (which do not
    pickle) travels — to a Ray worker, through ``copy.deepcopy`` — as its class and
    constructor arguments and is built again on the other side (a URDF is read again
    there: it must exist at the same path)."""

    _init_call: tuple[tuple[Any, ...], dict[str, Any]]

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        self = super().__new__(cls)
        self._init_call = (args, kwargs)
        return self

    def __reduce__(self) -> tuple[Any, ...]:
        args, kwargs = self._init_call
        return (_rebuild, (type(self), args, kwargs))


class Arm(Rebuilt):
    """The base of :class:`mace.robots.UrdfRobot` (its one subclass), for the modules below
    :mod:`mace.robots` that take a robot (:func:`mace.collision_matrix.collision_matrix`)
    without importing it."""

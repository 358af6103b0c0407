"""Exceptions raised by mace.

``InputError`` is defined by the Rust extension so that the scoring core and the Python
layer raise the very same class; it subclasses :class:`ValueError`, so ``except ValueError``
keeps working for callers that do not know about mace.
"""

from __future__ import annotations

from mace._core import InputError


class SimulationError(RuntimeError):
    """A simulator / task returned scores that cannot be used (NaN, inf, outside [0, 1])."""


__all__ = ["InputError", "SimulationError"]

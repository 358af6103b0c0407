"""Exceptions raised by mace.

``InputError`` is defined by the Rust extension so that the scoring core and the Python
layer raise the very same class; it subclasses :class:`ValueError`, so ``except ValueError``
keeps working for callers that do not know about mace.
"""

from __future__ import annotations

from mace._core import InputError


class SimulationError(RuntimeError):
    """A simulator / task returned scores that cannot be used (NaN, inf, outside [0, 1])."""


class TuningError(RuntimeError):
    """The tuning itself diverged: its loss or the tuned parameters became NaN or infinite.

    The message names the step and the part that failed: the model's ``log_prob`` (a
    non-finite loss while the parameters were finite) or the Adam step (parameters made
    non-finite, e.g. by a learning rate that is far too large).
    """


class ObservationError(InputError):
    """An observation file (a cloud, contacts, a scene) is missing, unreadable or malformed.

    Raised by the readers of :mod:`mace.data.io`. The message names the file, then the field,
    then what was expected and what was found::

        scene.yaml: boxes[1].size: expected 3 finite numbers, got [0.1, 0.2]

    (file-level problems — a missing file, a file that is not JSON — have no field). The file
    and the field are also kept as ``path`` and ``field`` (``field`` is None for file-level
    problems). A subclass of :class:`InputError`, so ``except mace.InputError`` (or
    ``ValueError``) catches it too.
    """

    def __init__(self, message: str, path: str | None = None, field: str | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.field = field


class FormatError(InputError):
    """A saved file (a :meth:`mace.TuneResult.save` directory, a campaign checkpoint) is
    missing, damaged, of another format version or mixed from different saves.

    The message names the file and what is wrong; the file is also kept as ``path``. A
    subclass of :class:`InputError` (a :class:`ValueError`).
    """

    def __init__(self, message: str, path: str | None = None) -> None:
        super().__init__(message)
        self.path = path


__all__ = ["FormatError", "InputError", "ObservationError", "SimulationError", "TuningError"]

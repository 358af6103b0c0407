"""Moved to :mod:`mace.training.loop` (the one training loop); this old name stays for old
imports and is the same module (``mace._trainloop is mace.training.loop``)."""

from __future__ import annotations

import sys

from mace.training import loop as _module
from mace.training.loop import (
    RunState,
    catch_sigterm,
    finish,
    prepare_run,
    run_loop,
    save_atomically,
)

__all__ = ["RunState", "catch_sigterm", "finish", "prepare_run", "run_loop", "save_atomically"]

sys.modules[__name__] = _module

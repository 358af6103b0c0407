"""Moved to :mod:`mace.training.loop` (the one training loop); this old name stays for old
imports and is the same module (``mace._trainloop is mace.training.loop``)."""

from __future__ import annotations

import sys

from mace.training import loop as _module
from mace.training.loop import *  # noqa: F403
from mace.training.loop import __all__  # noqa: F401

sys.modules[__name__] = _module

"""Moved to :mod:`mace.training.shapes` (``mace train shapes``); this old name stays for old
imports and is the same module (``mace.shape_training is mace.training.shapes``)."""

from __future__ import annotations

import sys

from mace.training import shapes as _module
from mace.training.shapes import *  # noqa: F403
from mace.training.shapes import __all__  # noqa: F401

sys.modules[__name__] = _module

"""Moved to :mod:`mace.training.ik` (the inverse-kinematics trainer); this old name stays for
old imports and is the same module (``mace.ik_training is mace.training.ik``)."""

from __future__ import annotations

import sys

from mace.training import ik as _module
from mace.training.ik import *  # noqa: F403
from mace.training.ik import __all__  # noqa: F401

sys.modules[__name__] = _module

"""Moved to :mod:`mace.training.shapes` (``mace train shapes``); this old name stays for old
imports and is the same module (``mace.shape_training is mace.training.shapes``)."""

from __future__ import annotations

import sys

from mace.training import shapes as _module
from mace.training.shapes import (
    DESCRIPTION,
    HELP,
    SHAPES,
    SHAPES_ITERATIONS,
    ShapesConfig,
    ShapesResult,
    shapes_summary,
    train_shapes,
)

__all__ = [
    "DESCRIPTION",
    "HELP",
    "SHAPES",
    "SHAPES_ITERATIONS",
    "ShapesConfig",
    "ShapesResult",
    "shapes_summary",
    "train_shapes",
]

sys.modules[__name__] = _module

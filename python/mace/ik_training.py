"""Moved to :mod:`mace.training.ik` (the inverse-kinematics trainer); this old name stays for
old imports and is the same module (``mace.ik_training is mace.training.ik``)."""

from __future__ import annotations

import sys

from mace.training import ik as _module
from mace.training.ik import (
    MATRIX_FILE,
    MIN_COLLISION_SAMPLES,
    IKTrainConfig,
    IKTrainResult,
    build_robot,
    data_geometry,
    heldout_log_likelihood,
    ik_summary,
    learning_rate,
    matrix_dict,
    prior_metadata,
    pybullet_data_dir,
    pybullet_data_relative,
    resolve_urdf,
    robot_metadata,
    train_ik,
    urdf_digest,
)

__all__ = [
    "MATRIX_FILE",
    "MIN_COLLISION_SAMPLES",
    "IKTrainConfig",
    "IKTrainResult",
    "build_robot",
    "data_geometry",
    "heldout_log_likelihood",
    "ik_summary",
    "learning_rate",
    "matrix_dict",
    "prior_metadata",
    "pybullet_data_dir",
    "pybullet_data_relative",
    "resolve_urdf",
    "robot_metadata",
    "train_ik",
    "urdf_digest",
]

sys.modules[__name__] = _module

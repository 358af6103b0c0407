"""Built-in tunable models (see :class:`mace.Model` for the protocol any model follows)."""

from mace.models.autoregressive import AutoregressiveIK, ik_training_data
from mace.models.gaussian import Gaussian

__all__ = ["AutoregressiveIK", "Gaussian", "ik_training_data"]

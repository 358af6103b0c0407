"""Built-in tunable models (see :class:`mace.Model` for the protocol any model follows)."""

from mace.models.gaussian import Gaussian

__all__ = ["Gaussian"]

"""Built-in tunable models (see :class:`mace.Model` for the protocol any model follows)."""

from mace.models.gaussian import Gaussian
from mace.models.vae import LatentPriorVAE, LatentSamples, PointCloudVAE

__all__ = ["Gaussian", "LatentPriorVAE", "LatentSamples", "PointCloudVAE"]

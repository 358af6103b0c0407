"""Built-in tunable models (see :class:`mace.Model` for the protocol any model follows)."""

from mace.models.autoregressive import AutoregressiveIK, ik_training_data
from mace.models.cvae import ContactCVAE
from mace.models.gaussian import Gaussian, GaussianMixture
from mace.models.latent_kernel import LatentKernelVAE
from mace.models.latent_mixture import LatentFlowVAE, LatentMixtureVAE
from mace.models.vae import LatentPriorVAE, LatentSamples, PointCloudVAE

__all__ = [
    "AutoregressiveIK",
    "ContactCVAE",
    "Gaussian",
    "GaussianMixture",
    "LatentFlowVAE",
    "LatentKernelVAE",
    "LatentMixtureVAE",
    "LatentPriorVAE",
    "LatentSamples",
    "PointCloudVAE",
    "ik_training_data",
]

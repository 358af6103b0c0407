"""``mace train airplanes`` and ``mace train airplanes-cvae``: the grasping domain's prior and
its CVAE baseline, on procedural airplanes.

The seed's settings (appendix A): latent 128, σ_z = 0.2, β_rec = 50, β_KL = 1, Adam 5e-4,
batch 64, z rotations in [−π/4, π/4], on 4000 procedural airplanes (ShapeNet has 4045), 2000
iterations; the VAE's encoder has BatchNorm and a KL warm-up of 300 steps (without them the
runs collapsed onto the prior: ``scripts/airplanes_training_notes.md``). The CVAE is "mostly
trained with the same hyperparameters": β_KL 1, Adam 2e-4, conditioned on the default finger
layout's contacts.
"""

from __future__ import annotations

import dataclasses
import math

from mace.training.registry import Trainer
from mace.training.vae import TrainConfig, train_vae, vae_summary

__all__ = ["AIRPLANES", "AIRPLANES_CVAE", "TRAINERS"]

#: The shipped airplanes prior's settings.
AIRPLANES = TrainConfig(
    dataset="airplanes",
    n_train=4000,
    sigma_z=0.2,
    beta_rec=50.0,
    beta_kl=1.0,
    lr=5e-4,
    batch_size=64,
    rotation=math.pi / 4,
    encoder_points=256,
    iterations=2000,
    kl_warmup=300,
    model={"encoder_norm": "batch"},
)
#: The shipped CVAE baseline's settings.
AIRPLANES_CVAE = dataclasses.replace(
    AIRPLANES, lr=2e-4, conditional=True, kl_warmup=0, model={}, fingers="default"
)

_DESCRIPTION = (
    "Train the point-cloud VAE prior on procedural airplanes (seed settings: latent 128, "
    "sigma_z 0.2, beta_rec 50, beta_KL 1, Adam 5e-4, batch 64, z rotation +-pi/4)."
)

TRAINERS = {
    "airplanes": Trainer(
        name="airplanes",
        help="train the grasping domain's point-cloud VAE on procedural airplanes",
        description=_DESCRIPTION,
        config=AIRPLANES,
        train=lambda config, out, **kw: train_vae(config, out, export_name="airplanes.pt", **kw),
        summary=vae_summary,
        zero_is_none=("encoder_points",),
    ),
    "airplanes-cvae": Trainer(
        name="airplanes-cvae",
        help="train the grasping domain's CVAE baseline on (airplane, contacts) pairs",
        description=(
            "Train the CVAE baseline conditioned on the finger contacts of the default layout "
            "(seed settings: as the airplanes VAE but beta_KL 1 and Adam 2e-4)."
        ),
        config=AIRPLANES_CVAE,
        train=lambda config, out, **kw: train_vae(
            config, out, export_name="airplanes-cvae.pt", **kw
        ),
        summary=vae_summary,
        zero_is_none=("encoder_points",),
    ),
}

"""``mace train boxes``: the completion domain's point-cloud VAE on procedural boxes.

The seed's settings (appendix C): 10K boxes of 2048 points, latent 128, σ_z = 1, β_rec = 1,
β_KL = 0.1, Adam 2e-4, batch 64, z rotations in [−π, π]; here 8368 iterations with 256
encoder points per cloud (see ``mace.training.vae`` and ``scripts/boxes_training.md``).
"""

from __future__ import annotations

import math

from mace.training.registry import Trainer
from mace.training.vae import BOXES_ITERATIONS, TrainConfig, train_vae, vae_summary

__all__ = ["BOXES", "TRAINERS"]

#: The shipped boxes prior's settings.
BOXES = TrainConfig(
    dataset="boxes",
    n_train=10_000,
    sigma_z=1.0,
    beta_rec=1.0,
    beta_kl=0.1,
    lr=2e-4,
    batch_size=64,
    rotation=math.pi,
    encoder_points=256,
    iterations=BOXES_ITERATIONS,
)

TRAINERS = {
    "boxes": Trainer(
        name="boxes",
        help="train the completion domain's point-cloud VAE on procedural boxes",
        description=(
            "Train the point-cloud VAE prior on procedural boxes (seed settings: latent 128, "
            "sigma_z 1, beta_rec 1, beta_KL 0.1, Adam 2e-4, batch 64, z rotation +-pi)."
        ),
        config=BOXES,
        train=lambda config, out, **kw: train_vae(config, out, export_name="boxes.pt", **kw),
        summary=vae_summary,
        zero_is_none=("encoder_points",),
    )
}

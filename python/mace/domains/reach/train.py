"""``mace train panda-ik``: the reach domain's autoregressive inverse-kinematics prior.

Per joint a 2-component Gaussian mixture from a 5 × 200 LeakyReLU MLP (appendix B), trained
by maximum likelihood on ``(q, ee(q))`` pairs with ``q`` uniform within the Panda's limits,
self- and floor-collision-free (see ``mace.ik_training`` and ``scripts/panda_ik_training.md``).
"""

from __future__ import annotations

from mace.domains._common import Trainer, ik_summary
from mace.ik_training import IKTrainConfig, train_ik

__all__ = ["PANDA_IK", "TRAINERS"]

#: The shipped panda-ik prior's settings.
PANDA_IK = IKTrainConfig()

TRAINERS = {
    "panda-ik": Trainer(
        name="panda-ik",
        help="train the autoregressive inverse-kinematics prior of the Panda",
        description=(
            "Train the autoregressive IK prior (per joint a 2-component Gaussian mixture from "
            "a 5x200 LeakyReLU MLP) by maximum likelihood on (q, ee(q)) pairs, q uniform "
            "within the limits, self- and floor-collision-free."
        ),
        config=PANDA_IK,
        train=lambda config, out, **kw: train_ik(config, out, export_name="panda-ik.pt", **kw),
        summary=ik_summary,
    )
}

"""``mace train panda-ik | panda-pose | ik``: the reach domain's autoregressive inverse-
kinematics priors.

Per joint a 2-component Gaussian mixture from a 5 × 200 LeakyReLU MLP (appendix B), trained
by maximum likelihood on ``(q, ee(q))`` pairs with ``q`` uniform within the arm's limits,
self- and floor-collision-free (see ``mace.training.ik``, ``scripts/panda_ik_training.md``,
``scripts/panda_pose_training.md`` and ``scripts/kuka_ik_training.md``).

* ``panda-ik``: the Panda, conditioned on the hand position (the paper's prior);
* ``panda-pose``: the Panda, conditioned on the hand pose (position + 6-D rotation);
* ``ik``: any serial arm from a URDF (``--urdf FILE``), its collision matrix made
  automatically (or read from ``--srdf``); position, or pose with ``--pose``.
"""

from __future__ import annotations

import dataclasses

from mace.training.ik import IKTrainConfig, ik_summary, train_ik
from mace.training.registry import Trainer

__all__ = ["ANY_ARM", "PANDA_IK", "PANDA_POSE", "TRAINERS"]

#: The shipped panda-ik prior's settings.
PANDA_IK = IKTrainConfig()

#: The shipped panda-pose prior's settings: the Panda (fingers open, ee panda_grasptarget)
#: conditioned on the hand pose; 2M pairs and 4000 steps (the shipped run: 2500 steps, then
#: resumed with ``--iterations 4000``; see ``scripts/panda_pose_training.md``).
PANDA_POSE = IKTrainConfig(n_train=2_000_000, iterations=4000, condition="pose")

#: ``mace train ik`` defaults (any arm): 2M pairs, 2000 steps of 2048 — within 30 minutes
#: on 2 cores for a 7-joint arm, the collision matrix included.
ANY_ARM = IKTrainConfig(n_train=2_000_000, iterations=2000)


def _train_any(config: IKTrainConfig, out: str, **kw: object) -> object:
    return train_ik(config, out, export_name="ik.pt", **kw)  # type: ignore[arg-type]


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
    ),
    "panda-pose": Trainer(
        name="panda-pose",
        help="train the Panda's pose-conditioned inverse-kinematics prior",
        description=(
            "Train the Panda's autoregressive IK prior conditioned on the hand pose (position "
            "and the 6-D rotation representation), by maximum likelihood on (q, pose(q)) "
            "pairs, q uniform within the limits, self- and floor-collision-free."
        ),
        config=PANDA_POSE,
        train=lambda config, out, **kw: train_ik(
            dataclasses.replace(config, condition="pose"),
            out,
            export_name="panda-pose.pt",
            **kw,
        ),
        summary=ik_summary,
    ),
    "ik": Trainer(
        name="ik",
        help="train an inverse-kinematics prior for any serial arm (--urdf FILE)",
        description=(
            "Train an autoregressive IK prior for the arm of a URDF: its self-collision matrix "
            "made as MoveIt's setup assistant does (random configurations; adjacent, always- "
            "and never-colliding link pairs disabled) or read from --srdf, then maximum "
            "likelihood on collision-free (q, ee(q)) pairs; --pose conditions on the hand "
            "pose. The weights file records the URDF's digest, links, joints, collision "
            "matrix and training summary."
        ),
        config=ANY_ARM,
        train=_train_any,
        summary=ik_summary,
    ),
}

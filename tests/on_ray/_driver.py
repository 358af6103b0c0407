"""A campaign driver run as its own process by the Ray tests (killed, interrupted, restarted).

    python _driver.py CHECKPOINT_DIR TASKS PAUSE [STEPS]

Joins the cluster in RAY_ADDRESS, tunes TASKS targets on Ray with checkpoints, and prints
one JSON line: interrupted, completed, resumed, and each result's digest.
"""

from __future__ import annotations

import json
import sys

import _tasks

import mace
from mace.campaign import CheckpointError


def main() -> int:
    ckpt, n, pause = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    kw = dict(_tasks.KW)
    if len(sys.argv) > 4:
        kw["steps"] = int(sys.argv[4])
    try:
        campaign = mace.tune_many(
            _tasks.prior(), _tasks.targets(n, pause), executor="ray", checkpoint_dir=ckpt,
            progress=False, **kw,
        )  # fmt: skip
    except CheckpointError as e:
        print(f"refused: {e}", file=sys.stderr)
        return 3
    print(
        json.dumps(
            {
                "interrupted": campaign.interrupted,
                "completed": campaign.completed,
                "resumed": campaign.resumed,
                "digests": {str(i): _tasks.digest(r) for i, r in enumerate(campaign) if r},
            }
        ),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``mace eval <domain> --executor ray`` against the fixture's cluster."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import _tasks

import mace


def test_mace_eval_grasp_on_ray(driver_env: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    args = ["eval", "grasp", "-n", "2", "--steps", "20", "--no-progress", "--json", str(out)]
    run = subprocess.run(
        [_tasks.PYTHON, "-m", "mace.cli", *args, "--executor", "ray"], env=driver_env,
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "grasp, default fingers: 2 observation(s)" in run.stdout
    wide = json.loads(out.read_text())
    _tasks.same_threads()
    serial = mace.domains.evaluate("grasp", 2, steps=20, progress=False, verbose=False)
    want = json.loads(json.dumps(serial.to_dict()))
    for g, table in want["per_observation"].items():
        for m, cols in table.items():
            for k, values in cols.items():
                if k != "time s":
                    assert wide["per_observation"][g][m][k] == values, (g, m, k)

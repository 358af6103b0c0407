"""The Ray tests (``tests/on_ray``), each file run by pytest inside a private network namespace.

Ray in the default namespace talks over the machine's interface address and probes an
outside resolver to find its IP. So every Ray test runs in a namespace made for it with
``unshare -n`` (``unshare -rn`` where user namespaces stand in for root) and only the
loopback interface up; there Ray uses 127.0.0.1. By hand::

    unshare -n sh -c 'ip link set lo up && MACE_RAY_NETNS=1 python -m pytest tests/on_ray'

Skipped, with the reason, where Ray is not installed (``pip install "mace[ray]"``) or no
network namespace can be made; the serial path has its own tests (``test_campaign.py``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import _netns
import pytest

HERE = Path(__file__).resolve().parent
FILES = sorted(p.name for p in (HERE / "on_ray").glob("test_*.py"))


def ray_installed() -> bool:
    """Whether the real Ray package is importable (not a namespace folder named ray)."""
    return _netns.installed("ray")


@pytest.fixture(scope="module")
def namespace() -> list[str]:
    if not ray_installed():
        pytest.skip("Ray is not installed: pip install 'mace[ray]'")
    prefix = _netns.namespace_command()
    if prefix is None:
        pytest.skip("cannot make a private network namespace here (unshare -n / ip)")
    return prefix


@pytest.mark.parametrize("name", FILES)
def test_ray_file_in_a_private_network_namespace(namespace: list[str], name: str) -> None:
    env = dict(os.environ, MACE_RAY_NETNS="1", RAY_USAGE_STATS_ENABLED="0")
    inner = (
        f"ip link set lo up && exec {sys.executable} -m pytest -q -p no:cacheprovider "
        f"-o addopts='' {HERE / 'on_ray' / name}"
    )
    run = subprocess.run(
        [*namespace, "sh", "-c", inner], env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, f"{name}: pytest exit {run.returncode}\n{run.stdout[-6000:]}"
    assert " passed" in run.stdout and "skipped" not in run.stdout, run.stdout[-3000:]

"""The Ray tests: real Ray, started locally by a fixture and stopped after, on loopback only.

Run them through ``tests/test_ray.py``, which starts ``pytest tests/on_ray/<file>`` inside a
private network namespace (``unshare -n``, loopback up) with ``MACE_RAY_NETNS=1``. Outside
one, Ray would talk over the machine's interface and probe an outside resolver, so these
tests refuse to start there (``tests/conftest.py`` does not even collect them).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed: pip install 'mace[ray]'")
if getattr(ray, "__file__", None) is None:  # a folder named ray on sys.path, not Ray
    pytest.skip("Ray is not installed: pip install 'mace[ray]'", allow_module_level=True)

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="session")
def ray_address() -> Iterator[str]:
    """A local Ray cluster with 2 CPUs on 127.0.0.1; its address (for driver subprocesses)."""
    if os.environ.get("MACE_RAY_NETNS") != "1":
        pytest.skip("Ray tests run only inside a private network namespace (tests/test_ray.py)")
    # the workers import the tests' tasks (_tasks.py) from here
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(HERE), *filter(None, [os.environ.get("PYTHONPATH")])]
    )
    ctx = ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        _temp_dir=f"/tmp/ray-mace-{os.getpid()}",
    )
    try:
        yield ctx.address_info["gcs_address"]
    finally:
        ray.shutdown()


@pytest.fixture
def driver_env(ray_address: str) -> dict[str, str]:
    """The environment of a driver subprocess that joins the fixture's cluster."""
    return dict(os.environ, RAY_ADDRESS=ray_address, PYTHONPATH=os.environ["PYTHONPATH"])

"""What the tests that start servers (Ray, ``mace view``) share: a private network namespace
to run them in, and whether an optional package is really installed."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess


def namespace_command() -> list[str] | None:
    """The command prefix that runs in a fresh network namespace with loopback up
    (``unshare -n``, or ``unshare -rn`` as a user), or None where neither works."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return None
    for prefix in (["unshare", "-n"], ["unshare", "-rn"]):
        probe = subprocess.run(
            [*prefix, "sh", "-c", "ip link set lo up"], capture_output=True, timeout=30
        )
        if probe.returncode == 0:
            return prefix
    return None


def installed(name: str) -> bool:
    """Whether ``name`` is importable as a real package: a module with a file of its own,
    not a folder of the same name on ``sys.path`` read as a namespace package."""
    spec = importlib.util.find_spec(name)
    return spec is not None and spec.origin is not None and spec.has_location

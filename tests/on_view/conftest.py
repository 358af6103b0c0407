"""The browser tests of ``mace view``: a real viser server on loopback, a real headless
Chromium (Debian's ``chromium``, driven by Playwright at that binary; no browser download).

Run them through ``tests/test_view.py``, which starts ``pytest tests/on_view`` inside a
private network namespace (``unshare -n``, loopback up) with ``MACE_VIEW_NETNS=1``;
``tests/conftest.py`` does not collect them elsewhere. By hand::

    unshare -n sh -c 'ip link set lo up && MACE_VIEW_NETNS=1 python -m pytest tests/on_view'

``MACE_VIEW_SHOTS=DIR`` saves one screenshot per domain there (``view-<domain>.png``);
``MACE_VIEW_REPORT=FILE`` writes the measured times (JSON); ``MACE_VIEW_GL=llvmpipe`` draws
with Mesa's software OpenGL instead of Chromium's SwiftShader.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests/_view_folders.py

pytest.importorskip("viser", reason='viser is not installed: pip install "mace[view]"')
pytest.importorskip("playwright", reason='Playwright is not installed: pip install "mace[view]"')

#: Chromium's flags by WebGL rasteriser (``MACE_VIEW_GL``; no GPU in CI, so both draw on
#: the CPU): Chromium's own SwiftShader (the default), or Mesa's llvmpipe through ANGLE's
#: OpenGL ES backend on EGL (Debian's ``libgl1-mesa-dri``), the software OpenGL of a Linux
#: desktop without a GPU driver. No sandbox: CI runs as root.
GL_ARGS = {
    "swiftshader": ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
    "llvmpipe": ["--use-angle=gl-egl", "--use-gl=angle", "--enable-gpu", "--ignore-gpu-blocklist"],
}
GL = os.environ.get("MACE_VIEW_GL", "swiftshader")
if GL not in GL_ARGS:
    raise pytest.UsageError(f"MACE_VIEW_GL={GL!r}: expected one of {', '.join(GL_ARGS)}")
CHROMIUM_ARGS = ["--no-sandbox", *GL_ARGS[GL]]


def chromium_path() -> str | None:
    """Debian's Chromium (``MACE_CHROMIUM`` overrides)."""
    given = os.environ.get("MACE_CHROMIUM")
    if given:
        return given
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return None


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    if os.environ.get("MACE_VIEW_NETNS") != "1":
        pytest.skip("the browser tests run only in a private network namespace (test_view.py)")
    exe = chromium_path()
    if exe is None:
        pytest.skip("Chromium is not installed: apt-get install chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="session")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    import _view_folders
    import torch

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("view")
    return {d: _view_folders.build(d, root / d) for d in _view_folders.SETTINGS}


@pytest.fixture(scope="session")
def measured() -> Iterator[dict[str, Any]]:
    """What the tests measure, written to ``MACE_VIEW_REPORT`` at the end."""
    out: dict[str, Any] = {}
    yield out
    path = os.environ.get("MACE_VIEW_REPORT")
    if path:
        from mace._machine import machine_line

        out["machine"] = machine_line()
        Path(path).write_text(json.dumps(out, indent=1) + "\n")

"""``mace view`` in headless Chromium: each domain's scene is served, drawn and not blank;
the CLI's start-up time, the frame time of 64 completion samples × 2048 points, the offline
HTML page, and the warning of a non-loopback host."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mace import view

#: Scene nodes each domain's page must have (the server-side scene tree).
EXPECTED = {
    "completion": ["/observation", "/truth", "/m_prior/sample", "/m_mace/sample", "/m_mace/best",
                   "/m_mace/all", "/m_subset/sample", "/m_subset/population"],
    "grasp": ["/fingers/contacts", "/fingers/rays", "/truth", "/m_prior/sample",
              "/m_mace/sample", "/m_mace/best", "/m_subset/population"],
    "reach": ["/robot", "/obstacles/o0", "/target", "/floor", "/m_mace/best",
              "/m_subset/clusters"],
}  # fmt: skip
#: GUI layers (checkboxes) each domain's panel must have, by prefix.
LAYERS = {
    "completion": ["observation", "truth", "prior", "MACE", "subset", "subset population"],
    "grasp": ["fingers", "truth", "prior", "MACE", "subset", "subset population"],
    "reach": ["obstacles", "target", "robot", "MACE:", "subset population:"],
}
VIEWPORT = {"width": 960, "height": 600}
#: The panel's side of the page, left out of the blank-page check.
PANEL_X = 600


def not_blank(png: bytes) -> float:
    """The fraction of the scene's side of a screenshot that differs from its background
    (the commonest colour)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)[:, :PANEL_X]
    flat = img.reshape(-1, 3)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    bg = colours[np.argmax(counts)]
    return float((np.abs(flat - bg).sum(axis=1) > 30).mean())


def wait_drawn(page: Any, timeout: float = 120.0, least: float = 0.003) -> tuple[bytes, float]:
    """Screenshots until the scene's side is not blank; the last one and the seconds."""
    t0 = time.perf_counter()
    page.wait_for_selector("canvas", timeout=timeout * 1000)
    while True:
        png = page.screenshot()
        frac = not_blank(png)
        if frac >= least or time.perf_counter() - t0 > timeout:
            return png, time.perf_counter() - t0
        time.sleep(0.25)


def save_shot(png: bytes, domain: str) -> None:
    """``MACE_VIEW_SHOTS/view-<domain>.png``, a palette PNG under 300 KB."""
    folder = os.environ.get("MACE_VIEW_SHOTS")
    if not folder:
        return
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=128)
    path = Path(folder) / f"view-{domain}.png"
    img.save(path, optimize=True)
    assert path.stat().st_size < 300_000


def open_page(page: Any, url: str) -> None:
    """``page.goto(url)``, then hide viser's toasts (Mantine notifications: "Software WebGL
    rendering detected" on these GPU-less machines), which would cover the scene in the
    screenshots and count as drawn in :func:`not_blank`."""
    page.goto(url)
    page.add_style_tag(content="[class*='mantine-Notification'] { display: none !important; }")


def new_page(browser: Any) -> Any:
    """A page of :data:`VIEWPORT`; software WebGL on a busy machine is slow: long timeouts."""
    page = browser.new_page(viewport=VIEWPORT)
    page.set_default_timeout(120_000)
    return page


def wait_client(viewer: view.Viewer, timeout: float = 180.0) -> None:
    t0 = time.perf_counter()
    while not viewer.server.get_clients():
        assert time.perf_counter() - t0 < timeout, "the page never connected"
        time.sleep(0.05)


@pytest.mark.parametrize("domain", ["completion", "grasp", "reach"])
def test_scene_is_served_and_drawn(browser, folders, measured, domain):
    t0 = time.perf_counter()
    viewer = view.open_view(folders[domain], port=0)
    ready = time.perf_counter() - t0
    try:
        nodes = set(viewer.node_names())
        missing = [n for n in EXPECTED[domain] if n not in nodes]
        assert not missing, f"{domain}: scene nodes missing: {missing} (have {sorted(nodes)})"
        if domain == "reach":
            assert any(n.startswith("/robot/visual/") and n.endswith(".obj") for n in nodes)
        layers = list(viewer.layers())
        for want in LAYERS[domain]:
            assert any(x.startswith(want) for x in layers), f"{domain}: no layer {want!r}"
        assert "mean score" in viewer.panel_text or "score" in viewer.panel_text
        page = new_page(browser)
        try:
            t1 = time.perf_counter()
            open_page(page, viewer.url)
            wait_client(viewer)
            png, drawn = wait_drawn(page)
            frac = not_blank(png)
            assert frac >= 0.003, f"{domain}: the page stayed blank ({frac:.4f} drawn)"
            save_shot(png, domain)
            measured[domain] = {
                "viewer ready s": ready,
                "viewer ready CPU s": viewer.ready_cpu_s,
                "page drawn s": time.perf_counter() - t1,
                "drawn fraction": frac,
            }
        finally:
            page.close()
    finally:
        viewer.stop()


def test_cli_opens_the_folder(browser, folders, measured):
    """``mace view DIR``: the time from starting the command to the scene ready, as it says
    and as measured from outside, then to the page drawn."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "mace.cli", "view", str(folders["completion"]), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        line = ""
        while "scene ready" not in line:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, f"mace view exited {proc.poll()}"
            assert time.perf_counter() - t0 < 60
        ready = time.perf_counter() - t0
        m = re.search(r"(http://\S+) \(scene ready in ([0-9.]+) s\)", line)
        assert m, line
        page = new_page(browser)
        try:
            open_page(page, m.group(1))
            png, _ = wait_drawn(page)
            assert not_blank(png) >= 0.003
        finally:
            page.close()
        measured["cli"] = {"command to scene ready s": ready, "as printed s": float(m.group(2)),
                           "command to page drawn s": time.perf_counter() - t0}  # fmt: skip
    finally:
        proc.terminate()
        proc.wait(timeout=20)


#: The WebGL renderer's name (which rasteriser drew the frames).
RENDERER_JS = """() => { const g = document.createElement('canvas').getContext('webgl2');
  if (!g) return 'no WebGL 2'; const e = g.getExtension('WEBGL_debug_renderer_info');
  return e ? g.getParameter(e.UNMASKED_RENDERER_WEBGL) : g.getParameter(g.RENDERER); }"""


def orbit(page: Any) -> np.ndarray:
    """Drag the camera around for about 2 s; the frame times (ms) while it moved."""
    page.mouse.move(300, 350)
    page.mouse.down()
    t0 = page.evaluate("() => performance.now()")
    for i in range(60):  # orbit the camera: every frame is redrawn
        page.mouse.move(300 + 4 * i, 350 + (i % 10))
        time.sleep(0.03)
    t1 = page.evaluate("() => performance.now()")
    page.mouse.up()
    t = np.array(page.evaluate("() => window.__frames"))
    t = t[(t > t0 + 300) & (t <= t1)]  # after the first 0.3 s of the drag
    return np.diff(t)


def frame_figures(ft: np.ndarray) -> dict[str, float]:
    return {
        "frames": int(len(ft)),
        "median ms": float(np.median(ft)),
        "p95 ms": float(np.percentile(ft, 95)),
        "fps (median)": float(1000 / np.median(ft)),
    }


def test_frame_time_of_64_samples_of_2048_points(browser, folders, measured):
    """Orbiting the camera over every MACE sample (64 x 2048 points): with the whole cloud
    drawn in every frame, and with its stand-in while the camera moves (mace.view._lod)."""
    viewer = view.open_view(folders["completion"], port=0)
    try:
        x = viewer.data.arrays["samples.mace"]
        assert x.shape == (64, 2048, 3)
        nodes = viewer.server.scene._handle_from_node_name
        viewer._gui["layer:MACE all 64, coloured by score"].value = True
        assert nodes["/m_mace/all"].visible and len(nodes["/m_mace/all"].points) == 64 * 2048
        assert len(nodes["/m_mace/all_moving"].points) == 8_192
        page = new_page(browser)
        try:
            open_page(page, viewer.url)
            wait_client(viewer)
            wait_drawn(page)
            measured["webgl renderer"] = page.evaluate(RENDERER_JS)
            page.evaluate(
                """() => { window.__frames = [];
                  const f = (now) => { window.__frames.push(now); requestAnimationFrame(f); };
                  requestAnimationFrame(f); }"""
            )
            viewer.lod.enabled = False
            whole = orbit(page)
            time.sleep(1.0)
            viewer.lod.enabled = True
            swaps = viewer.lod.swaps
            lod = orbit(page)
            swaps = viewer.lod.swaps - swaps
            assert swaps >= 1  # the camera updates reached the server
            time.sleep(2.0)
            assert not viewer.lod.moving and nodes["/m_mace/all"].visible  # whole at rest
            assert not nodes["/m_mace/all_moving"].visible
            t0 = page.evaluate("() => performance.now()")
            time.sleep(1.5)
            t = np.array(page.evaluate("() => window.__frames"))
            rest = np.diff(t[t > t0])  # the camera still, the whole cloud shown
        finally:
            page.close()
        assert len(whole) >= 5 and len(lod) >= 5, (len(whole), len(lod))
        measured["frame time 64x2048"] = frame_figures(whole)
        if len(rest) >= 2:
            measured["frame time 64x2048, at rest"] = frame_figures(rest)
        measured["frame time 64x2048, stand-in while moving"] = {
            **frame_figures(lod),
            "swaps": swaps,
        }
    finally:
        viewer.stop()


def test_html_page_replays_offline(browser, folders, tmp_path, measured):
    viewer = view.open_view(folders["grasp"], port=0)
    try:
        html = viewer.write_html(tmp_path / "grasp.html")
    finally:
        viewer.stop()  # no server while the page is open
    text = html.read_text()
    assert "__VISER_EMBED_DATA__" in text and "<script" in text
    page = new_page(browser)
    try:
        open_page(page, html.as_uri())
        png, took = wait_drawn(page)
        assert not_blank(png) >= 0.003
    finally:
        page.close()
    measured["html"] = {"bytes": html.stat().st_size, "page drawn s": took}


def test_non_loopback_host_warns(folders, capsys):
    viewer = view.open_view(folders["reach"], host="0.0.0.0", port=0)
    viewer.stop()
    assert "warning: listening on 0.0.0.0, not the loopback" in capsys.readouterr().err

"""Level of detail while the camera moves: a big point cloud is drawn from a subsample while a
client's camera moves, and whole again once the camera has been still for :data:`REST_S`.

A browser without a GPU rasterises every point on the CPU: Chromium's SwiftShader took a
median of 183 ms per frame for 64 × 2048 points on a 2-core EPYC, 16.7 ms for one sample per
method. So a cloud of more than :data:`LOD_ABOVE` points gets a stand-in of :data:`LOD_POINTS`
of them (a seeded random subset, the same colours), sent once and hidden. While any client's
camera moves, the stand-in is shown in place of every such cloud its layer shows; at rest the
whole cloud is back. Point-cloud viewers do the same (Potree, CloudCompare's decimation while
moving). Only visibility flags travel at a swap, never the points again.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

#: Clouds with more points than this get a stand-in while the camera moves.
LOD_ABOVE = 32_768
#: The stand-in's points.
LOD_POINTS = 8_192
#: Seconds without a camera update after which the whole clouds are shown again.
REST_S = 1.0


class MotionLod:
    """The stand-ins of a viewer's big clouds and the swaps (see the module doc)."""

    def __init__(self, server: Any) -> None:
        self.server = server
        #: full node name -> [stand-in node name, whether its layer shows it]
        self.clouds: dict[str, list[Any]] = {}
        self.moving = False
        #: False: never swap (the whole clouds always, as without a level of detail)
        self.enabled = True
        #: how many times the stand-ins came in
        self.swaps = 0
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        server.on_client_connect(self._connect)

    def add(self, name: str, points: np.ndarray, colours: Any, point_size: float) -> bool:
        """Give the cloud ``name`` (already in the scene, ``points`` (n, 3) and ``colours``
        (n, 3) or one colour) a stand-in when it has more than :data:`LOD_ABOVE` points.
        Returns whether it got one."""
        n = len(points)
        if n <= LOD_ABOVE:
            return False
        pick = np.sort(np.random.default_rng(0).choice(n, LOD_POINTS, replace=False))
        cols = np.asarray(colours)
        cols = cols[pick] if cols.ndim == 2 and len(cols) == n else cols
        stand_in = f"{name}_moving"
        h = self.server.scene.add_point_cloud(
            stand_in, points[pick], cols, point_size=point_size * 1.5
        )
        h.visible = False
        self.clouds[name] = [stand_in, False]
        return True

    def show(self, name: str, visible: bool) -> None:
        """What the layer of ``name`` (a cloud with a stand-in) wants."""
        with self._lock:
            self.clouds[name][1] = bool(visible)
            self._apply(name)

    def stop(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()

    # ------------------------------------------------------------------ internals

    def _apply(self, name: str) -> None:
        stand_in, wanted = self.clouds[name]
        nodes = self.server.scene._handle_from_node_name
        full, small = nodes.get(name), nodes.get(stand_in)
        if full is not None:
            full.visible = wanted and not self.moving
        if small is not None:
            small.visible = wanted and self.moving

    def _connect(self, client: Any) -> None:
        client.camera.on_update(lambda _: self._moved())

    def _moved(self) -> None:
        if not self.enabled:
            return
        with self._lock:
            if not self.moving:
                self.moving = True
                self.swaps += 1
                for name in self.clouds:
                    self._apply(name)
            if self._timer is not None:
                self._timer.cancel()
            self._timer = threading.Timer(REST_S, self._rest)
            self._timer.daemon = True
            self._timer.start()

    def _rest(self) -> None:
        with self._lock:
            self.moving = False
            for name in self.clouds:
                self._apply(name)

"""The stand-ins of big clouds while the camera moves (``mace.view._lod``), on a real viser
server on loopback, without a browser: the camera updates are played by calling the
handler a client's camera update calls."""

from __future__ import annotations

import time

from mace import view
from mace.view import _lod


def test_big_clouds_get_a_stand_in_while_the_camera_moves(folders, monkeypatch):
    monkeypatch.setattr(_lod, "REST_S", 0.2)
    viewer = view.open_view(folders["completion"], port=0)
    try:
        nodes = viewer.server.scene._handle_from_node_name
        lod = viewer.lod
        assert "/m_mace/all" in lod.clouds and "/m_mace/sample" not in lod.clouds
        full, small = nodes["/m_mace/all"], nodes["/m_mace/all_moving"]
        assert len(full.points) == 64 * 2048 and len(small.points) == _lod.LOD_POINTS
        assert not full.visible and not small.visible  # the layer starts hidden
        box = viewer._gui["layer:MACE all 64, coloured by score"]
        lod._moved()  # moving, the layer hidden: nothing shows
        assert not full.visible and not small.visible
        time.sleep(0.5)
        box.value = True
        assert full.visible and not small.visible  # at rest: the whole cloud
        lod._moved()
        assert lod.moving and small.visible and not full.visible
        lod._moved()  # a second update restarts the wait
        assert lod.swaps == 2
        time.sleep(0.5)
        assert not lod.moving and full.visible and not small.visible
        viewer._gui["lod"].value = False  # the panel's switch: always the whole cloud
        lod._moved()
        assert full.visible and not small.visible and not lod.moving
        box.value = False
        assert not full.visible and not small.visible
    finally:
        viewer.stop()

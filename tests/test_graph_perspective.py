"""Camera mode at head-camera resolution on analytic frames (tests/slab_scene.py): a 1280 x 720
top-down perspective view must put every node within 1 px and 2 mm of the true slab's, a tilted
ZED-like view within 3 mm, whatever the board's colour."""

from __future__ import annotations

import numpy as np
import pytest

from dgform.core.camera import Camera, intrinsics, look_at
from dgform.graph.abstraction import extract_object_graph
from tests.slab_scene import Look, Slab, render

K720 = intrinsics(1280, 720, 44.0)
TOP = Camera(K720, look_at(np.array([0.0, 0.0, 1.0]), np.zeros(3)), 1280, 720)
ZED = Camera(K720, look_at(np.array([0.05, -0.7, 0.6]), np.array([0.0, 0.05, 0.0])), 1280, 720)
LOOKS = {
    "sim-colours": Look(),
    "wooden-board": Look(dough=(236, 230, 214), board=(186, 142, 92), table=(120, 120, 118), grain=12,
                         noise=3, depth_noise_m=0.001, blur_px=0.7),
    "blue-board": Look(dough=(236, 230, 214), board=(60, 95, 165), table=(120, 120, 118), noise=3,
                       depth_noise_m=0.001, blur_px=0.7),
}


@pytest.mark.parametrize("look", list(LOOKS))
@pytest.mark.parametrize("view, max_px, max_mm", [("top", 1.0, 2.0), ("zed", None, 3.0)])
def test_nodes_on_720p_perspective_frames(look, view, max_px, max_mm):
    cam = TOP if view == "top" else ZED
    slab = Slab()
    f = render(slab, cam, LOOKS[look])
    g = extract_object_graph(f.rgb, f.depth, cam)
    assert g.ok and g.segmentation == "height", g.reason
    truth = slab.nodes()
    assert np.linalg.norm(g.nodes[:, :2] - truth[:, :2], axis=1).max() * 1e3 <= max_mm
    assert np.abs(g.nodes[:, 2] - slab.height).max() < 0.002
    if max_px is not None:
        assert np.linalg.norm(g.pixels - cam.project(truth)[0], axis=1).max() <= max_px

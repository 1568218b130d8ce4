"""Graph abstraction on synthetic images with analytically known crossings (orthographic mode).

Images are anti-aliased (4x4 supersampled coverage) dough-on-board renders with pixel noise; the
truth is the exact shape: its centroid and the outermost crossing of each half-line, found on the
exact indicator function at 1e-3 px steps.
"""

from __future__ import annotations

import numpy as np
import pytest

from dgform.core.errors import InputError
from dgform.graph.abstraction import EDGES_OO, GraphConfig, extract_object_graph, extract_object_graphs

DOUGH = np.array([225.0, 190.0, 120.0])
BOARD = np.array([165.0, 180.0, 200.0])
PIN = np.array([120.0, 45.0, 35.0])
ANGLES = np.radians(np.arange(8) * 45.0)


def ellipse(cx, cy, a, b, phi):
    def inside(x, y):
        c, s = np.cos(phi), np.sin(phi)
        dx, dy = x - cx, y - cy
        return ((c * dx + s * dy) / a) ** 2 + ((-s * dx + c * dy) / b) ** 2 <= 1.0
    return inside, (cx, cy)


def rectangle(cx, cy, w, h, phi):
    def inside(x, y):
        c, s = np.cos(phi), np.sin(phi)
        dx, dy = x - cx, y - cy
        return (np.abs(c * dx + s * dy) <= w / 2) & (np.abs(-s * dx + c * dy) <= h / 2)
    return inside, (cx, cy)


def trefoil(cx, cy, r, phase):
    """r(phi) = r (1 + 0.3 cos 3(phi - phase)): non-convex, centroid at (cx, cy) by symmetry."""
    def inside(x, y):
        dx, dy = x - cx, y - cy
        return np.hypot(dx, dy) <= r * (1 + 0.3 * np.cos(3 * (np.arctan2(dy, dx) - phase)))
    return inside, (cx, cy)


def slotted(cx, cy, w, h, slot_x, slot_w, slot_depth):
    """A rectangle with a vertical slot cut down from its top edge past the centre line: the 0 deg
    half-line leaves the dough at the slot, crosses it and re-enters (the outer edge must win)."""
    big = w * h
    cut = slot_w * slot_depth
    top = cy - h / 2
    cy_cut = top + slot_depth / 2
    centroid = ((big * cx - cut * slot_x) / (big - cut), (big * cy - cut * cy_cut) / (big - cut))

    def inside(x, y):
        in_rect = (np.abs(x - cx) <= w / 2) & (np.abs(y - cy) <= h / 2)
        in_slot = (np.abs(x - slot_x) <= slot_w / 2) & (y <= top + slot_depth)
        return in_rect & ~in_slot
    return inside, centroid


def render(inside, W, H, noise=4.0, seed=0, ss=4):
    o = (np.arange(ss) + 0.5) / ss - 0.5
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    cov = np.zeros((H, W))
    for a in o:
        for b in o:
            cov += inside(u + a, v + b)
    cov /= ss * ss
    img = BOARD * (1 - cov[..., None]) + DOUGH * cov[..., None]
    img += np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), cov


def truth(inside, centre, reach=1500.0):
    """Outermost crossing of each image half-line (board angle a -> image direction (cos a, -sin a))."""
    s = np.arange(0.0, reach, 1e-3)
    out = []
    for a in ANGLES:
        x, y = centre[0] + np.cos(a) * s, centre[1] - np.sin(a) * s
        ins = inside(x, y)
        k = np.flatnonzero(ins[:-1] & ~ins[1:])[-1]
        out.append((x[k], y[k]))
    return np.vstack([centre, out])


def depth_for(H, W, cov, board=1.0, dough_height=0.03):
    return (board - dough_height * (cov > 0.5)).astype(np.float32)


SHAPES_128 = [
    ellipse(63.3, 64.8, 30, 18, 0.4),
    ellipse(60.1, 66.7, 22, 35, -1.1),
    rectangle(64.4, 62.2, 50, 30, 0.3),
    rectangle(62.0, 63.0, 40, 56, 0.0),
    trefoil(64.2, 63.6, 30, 0.35),
]


@pytest.mark.parametrize("shape", SHAPES_128, ids=["ellipse", "ellipse-tall", "rect-rot", "rect", "trefoil"])
def test_nodes_within_half_pixel_at_128(shape):
    inside, centre = shape
    rgb, cov = render(inside, 128, 128)
    g = extract_object_graph(rgb, depth_for(128, 128, cov), None)
    assert g.ok, g.reason
    err = np.linalg.norm(g.pixels - truth(inside, centre), axis=1)
    assert err.max() < 0.5, err


def test_outermost_crossing_on_non_convex_outline():
    inside, centre = slotted(64.0, 64.0, 70, 50, 80.0, 6.0, 36.0)
    rgb, cov = render(inside, 128, 128)
    g = extract_object_graph(rgb, depth_for(128, 128, cov), None)
    assert g.ok, g.reason
    t = truth(inside, centre)
    assert np.linalg.norm(g.pixels - t, axis=1).max() < 0.5
    assert g.pixels[1, 0] > 98.0  # node 1 (0 deg) sits on the outer edge at x = 99, beyond the slot


@pytest.mark.parametrize("shape", [ellipse(641.3, 355.2, 260, 150, 0.5), rectangle(630.7, 362.4, 380, 240, -0.2),
                                   trefoil(640.5, 360.5, 200, 0.1)], ids=["ellipse", "rect", "trefoil"])
def test_nodes_within_one_pixel_at_720p(shape):
    inside, centre = shape
    rgb, cov = render(inside, 1280, 720, ss=2)
    g = extract_object_graph(rgb, depth_for(720, 1280, cov), None)
    assert g.ok, g.reason
    err = np.linalg.norm(g.pixels - truth(inside, centre), axis=1)
    assert err.max() < 1.0, err


def test_pin_bar_inside_the_outline_does_not_move_the_nodes():
    inside, centre = ellipse(63.3, 64.8, 34, 22, 0.25)
    rgb, cov = render(inside, 128, 128)
    bar = rgb.copy()
    # a pin-coloured bar across the interior (the outline stays visible on all sides)
    bar[58:66, 40:88] = PIN.astype(np.uint8)
    assert inside(40, 58) and inside(87, 65)
    base = extract_object_graph(rgb, depth_for(128, 128, cov), None)
    g = extract_object_graph(bar, depth_for(128, 128, cov), None)
    assert g.ok, g.reason
    assert np.linalg.norm(g.pixels - truth(inside, centre), axis=1).max() < 0.5
    assert np.abs(g.pixels[0] - base.pixels[0]).max() < 0.05


def test_exclude_mask_counts_enclosed_pixels_as_dough():
    inside, centre = ellipse(64.0, 64.0, 34, 22, 0.0)
    rgb, cov = render(inside, 128, 128)
    hand = np.zeros((128, 128), bool)
    hand[50:70, 55:75] = True
    rgb[hand] = (40, 160, 60)  # a green glove: neither dough nor board
    g = extract_object_graph(rgb, depth_for(128, 128, cov), None, exclude_mask=hand)
    assert g.ok, g.reason
    assert np.linalg.norm(g.pixels - truth(inside, centre), axis=1).max() < 0.5


def test_board_frame_mapping_and_node_order():
    """Image right = board +x, image up = board +y; nodes 1..8 counter-clockwise from +x."""
    mpp = 0.005
    inside, centre = ellipse(80.0, 40.0, 20, 12, 0.0)
    rgb, cov = render(inside, 128, 128)
    g = extract_object_graph(rgb, depth_for(128, 128, cov), None, GraphConfig(meters_per_pixel=mpp))
    assert g.ok
    assert g.nodes[0, 0] == pytest.approx((80.0 - 63.5) * mpp, abs=0.2 * mpp)
    assert g.nodes[0, 1] == pytest.approx((63.5 - 40.0) * mpp, abs=0.2 * mpp)
    rel = g.nodes[1:, :2] - g.nodes[0, :2]
    ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0])) % 360
    np.testing.assert_allclose(ang, np.arange(8) * 45.0, atol=1.0)
    assert g.area_m2 == pytest.approx(np.pi * 20 * 12 * mpp ** 2, rel=0.02)
    assert g.centre_px == pytest.approx(tuple(g.pixels[0]))
    assert len(EDGES_OO) == 16 and {tuple(sorted(e)) for e in EDGES_OO} >= {(0, k) for k in range(1, 9)}


def test_heights_from_depth_and_holes_never_reach_features():
    inside, centre = ellipse(64.0, 64.0, 30, 20, 0.3)
    rgb, cov = render(inside, 128, 128)
    depth = depth_for(128, 128, cov, board=0.9, dough_height=0.04)
    g = extract_object_graph(rgb, depth, None)
    np.testing.assert_allclose(g.nodes[0, 2], 0.04, atol=1e-5)
    np.testing.assert_allclose(g.features[:, 3], 0.86, atol=1e-5)
    holey = depth.copy()
    rng = np.random.default_rng(3)
    holes = rng.random(depth.shape) < 0.4
    holey[holes] = rng.choice([0.0, np.nan, np.inf], size=int(holes.sum()))
    for cx, cy in g.pixels:  # every node pixel itself is a hole
        holey[int(round(cy)), int(round(cx))] = np.nan
    h = extract_object_graph(rgb, holey, None)
    assert h.ok and np.all(np.isfinite(h.features))
    np.testing.assert_allclose(h.features, g.features, atol=1e-5)
    blind = extract_object_graph(rgb, np.full_like(depth, np.nan), None)
    assert blind.ok and np.all(np.isfinite(blind.features))
    np.testing.assert_allclose(blind.nodes[:, 2], 0.0)  # no valid depth: heights from the board plane


def test_auto_mode_learns_the_board_colour():
    inside, centre = ellipse(63.0, 65.0, 30, 22, 0.7)
    rgb, cov = render(inside, 128, 128)
    # a board colour the HSV box has never seen, and a dough that is not beige
    recoloured = np.rint(np.array([60, 110, 70]) * (1 - cov[..., None]) + np.array([240, 240, 235]) * cov[..., None])
    recoloured = recoloured.astype(np.uint8)
    hsv = extract_object_graph(recoloured, depth_for(128, 128, cov), None, GraphConfig(mode="hsv"))
    assert not hsv.ok and hsv.segmentation == "hsv"
    for mode in ("auto", "best"):  # without a camera the default learns the colours too
        g = extract_object_graph(recoloured, depth_for(128, 128, cov), None, GraphConfig(mode=mode))
        assert g.ok and g.segmentation == "auto", g.reason
        assert np.linalg.norm(g.pixels - truth(inside, centre), axis=1).max() < 0.5


def test_auto_mode_candidates_are_the_pixels_far_from_every_background_colour():
    """The candidates come from per-channel tables and the board-inside-a-table colour from
    histograms; both must be exactly what the definition says: Lab distance to each learned colour
    above ``auto_min_distance``, and the median colour of the candidate region."""
    import cv2

    from dgform.graph.segment import _channel_medians, dough_candidates, largest_filled, learn_background

    cfg = GraphConfig(mode="auto")
    rng = np.random.default_rng(3)
    inside, _ = ellipse(40.0, 30.0, 14, 9, 0.3)
    rgb, cov = render(inside, 80, 60, noise=9.0)
    table = np.array([90.0, 60.0, 40.0])  # a dark table around the board: the board's colour is learned in round 2
    border = np.zeros((60, 80), bool)
    border[:6], border[-6:], border[:, :6], border[:, -6:] = True, True, True, True
    rgb[border] = np.clip(table + rng.normal(0, 9.0, (border.sum(), 3)), 0, 255).astype(np.uint8)
    background = learn_background(rgb, cfg)
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)

    def far(colours):
        d2 = ((lab[:, :, None, :] - colours[None, None]) ** 2).sum(-1).min(-1)
        return d2 > cfg.auto_min_distance ** 2

    first = far(background.colours[:-1])
    board = np.median(lab[largest_filled(first) & first], axis=0)
    np.testing.assert_array_equal(background.colours[-1], board)  # round 2 took the board's median colour
    np.testing.assert_array_equal(background.far, far(background.colours))
    dough, pin = dough_candidates(rgb, cfg)
    np.testing.assert_array_equal(dough, far(background.colours) & ~pin)
    assert np.mean(dough[cov > 0.99]) > 0.99 and np.mean(dough[(cov == 0) & ~border]) < 0.01
    for n in (1, 2, 7, 50, 51):  # odd and even counts, middle values apart
        image = rng.integers(0, 256, (20, 20, 3), dtype=np.uint8)
        mask = np.zeros((20, 20), bool)
        mask.flat[rng.choice(400, n, replace=False)] = True
        np.testing.assert_array_equal(_channel_medians(image, mask), np.median(image[mask], axis=0))


def test_failures_are_explicit():
    depth = np.ones((128, 128), np.float32)
    empty = np.full((128, 128, 3), BOARD.astype(np.uint8))
    g = extract_object_graph(empty, depth, None)
    assert not g.ok and "no dough" in g.reason and np.all(g.nodes == 0)

    inside, _ = ellipse(20.0, 64.0, 30, 20, 0.0)  # runs off the left edge
    rgb, _ = render(inside, 128, 128)
    g = extract_object_graph(rgb, depth, None, GraphConfig(mode="hsv"))
    assert not g.ok and "border" in g.reason and "dough-coloured region covers 10% of the frame" in g.reason

    outer, _ = ellipse(64.0, 64.0, 40, 40, 0.0)
    inner, _ = ellipse(64.0, 64.0, 28, 28, 0.0)
    # a "C": a ring opened on the left, so the centre lies in the empty middle
    rgb, _ = render(lambda x, y: outer(x, y) & ~inner(x, y) & ~((x < 50) & (np.abs(y - 64) < 10)), 128, 128)
    g = extract_object_graph(rgb, depth, None)
    assert not g.ok and "centre lies outside" in g.reason

    inside, _ = ellipse(64.0, 64.0, 30, 20, 0.0)
    rgb, _ = render(inside, 128, 128)
    occluded = rgb.copy()
    occluded[:, 50:80] = PIN.astype(np.uint8)  # the pin across the whole dough and beyond
    g = extract_object_graph(occluded, depth, None)
    assert not g.ok and "occluded" in g.reason


def test_malformed_frames_and_configs_are_input_errors_naming_the_place():
    rgb, depth = np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10))
    with pytest.raises(InputError) as e:
        extract_object_graph(rgb, np.zeros((10, 11)), None, source="take1/depth_0007.png")
    assert e.value.source == "take1/depth_0007.png" and e.value.where == "depth"
    with pytest.raises(InputError) as e:
        extract_object_graph(rgb[..., 0], depth, None)
    assert e.value.where == "rgb" and "uint8 [H,W,3]" in str(e.value)
    with pytest.raises(InputError) as e:  # a batch names the frame that is malformed
        extract_object_graphs([rgb, rgb[..., :2]], [depth, depth])
    assert e.value.source == "frame 1" and e.value.where == "rgb"
    with pytest.raises(InputError) as e:
        extract_object_graphs(np.stack([rgb] * 2), np.stack([depth] * 2), [None])
    assert e.value.where == "batch"
    with pytest.raises(InputError) as e:
        extract_object_graph(rgb, depth, None, GraphConfig(mode="height"))
    assert (e.value.source, e.value.where) == ("GraphConfig", "mode") and "camera" in str(e.value)
    with pytest.raises(InputError, match="GraphConfig: mode: must be one of best, height, auto, hsv"):
        GraphConfig(mode="colour")


def test_pin_lying_across_the_dough_and_beyond():
    """A pin longer than the dough hides a band of it: the band is dough (the graph is not cut in
    two); only the nodes under the pin lose their sub-pixel accuracy."""
    inside, centre = ellipse(63.3, 64.8, 34, 22, 0.0)
    rgb, cov = render(inside, 128, 128)
    rgb[62:68, 16:112] = PIN.astype(np.uint8)  # across the whole dough, out over the board both sides
    g = extract_object_graph(rgb, depth_for(128, 128, cov), None)
    assert g.ok, g.reason
    err = np.linalg.norm(g.pixels - truth(inside, centre), axis=1)
    assert err[[0, 2, 3, 4, 6, 7, 8]].max() < 0.5, err
    assert err[[1, 5]].max() < 2.5, err  # the outline there is under the pin

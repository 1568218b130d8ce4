"""A capture the project did not render itself: off-white dough on a wooden (or blue) board, a grey
table, a tilted ZED-like head camera, a natural-wood pin, and the camera clock 420 ms behind the
mocap. Frames come from tests/slab_scene.py (an analytic ray caster, anti-aliased, with wood grain,
optics blur and depth noise); the Motive 1.24 CSV and the rosbag2 MCAP are written with the
project's own writers. Import must give ``ok`` graphs in every frame where the pin leaves the
dough's outline in view (no crossing hidden), with nodes within 5 mm of the true slab's.
"""

from __future__ import annotations

import numpy as np
import pytest

from dgform.core.camera import Camera, intrinsics, look_at
from dgform.cli.bench.demos import BenchConfig, pin_trajectory
from dgform.demos.capture.config import ImportConfig, RGBDConfig, WristConfig
from dgform.demos.capture.importer import import_capture
from dgform.demos.capture.optitrack import write_motive_csv
from dgform.demos.capture.rosbag import COLOR_TOPIC, DEPTH_TOPIC, INFO_TOPIC, Rosbag2Writer, camera_info_msg, image_msg
from dgform.demos.capture.synth import STAMP_EPOCH_NS, SynthConfig, mocap_streams
from dgform.demos.dataset import load_demo
from dgform.graph.abstraction import GraphConfig, extract_object_graph
from tests.slab_scene import Look, Slab, render

OFFSET_S = 0.42
TIMING = BenchConfig(seconds=11.0, width=640, height=360, camera_hz=4.0)
PIN_RADIUS = 0.03
PIN_RGB = np.array([205.0, 160.0, 105.0])  # unvarnished beech
LOOKS = {
    "wooden-board": Look(dough=(238, 232, 216), wall_shade=0.88, board=(184, 138, 88), table=(128, 128, 126),
                         grain=14.0, noise=3.0, depth_noise_m=0.001, blur_px=0.6),
    "blue-board": Look(dough=(238, 232, 216), wall_shade=0.88, board=(55, 90, 160), table=(128, 128, 126),
                       noise=3.0, depth_noise_m=0.001, blur_px=0.6),
}


def dough_height(t):
    return 0.035 + 0.01 * np.exp(-t / 30.0)


def slab_at(t: float) -> Slab:
    """The dough thins as it is rolled, keeping its 9-litre volume."""
    h = dough_height(t)
    r = np.sqrt(0.009 / (np.pi * h))
    return Slab(centre=(0.0, 0.0), radii=(1.15 * r, 0.87 * r), yaw=0.0, height=h)


def pin(ends: np.ndarray):
    """Ray-cast callback painting the pin (a cylinder between the handles) over the scene."""
    p0, p1 = ends[0, :3], ends[1, :3]

    def paint(o, d, t, col):
        ba, oc = p1 - p0, o - p0
        baba, bard, baoc = ba @ ba, d @ ba, oc @ ba
        a = baba * np.einsum("...i,...i", d, d) - bard ** 2
        b = baba * (d @ oc) - baoc * bard
        c = baba * (oc @ oc) - baoc ** 2 - PIN_RADIUS ** 2 * baba
        disc = b * b - a * c
        tp = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        along = baoc + tp * bard
        hit = (disc > 0) & (along > 0) & (along < baba) & (tp > 0) & (tp < t)
        return np.where(hit, tp, t), np.where(hit[..., None], PIN_RGB, col), hit
    return paint


def unrolled_part(slab: Slab, look: Look, y0: float, rise: float):
    """Ray-cast callback painting the part of the dough beyond board y = ``y0``, which the pin has not
    rolled yet, ``rise`` higher than the rest: its top, its share of the outline's wall and the step
    down to the rolled part. The footprint stays the slab's ellipse (centred, not turned)."""
    a, b = slab.radii
    top_z = slab.height + rise
    dough = np.array(look.dough)

    def inside(x, y):
        return (x / a) ** 2 + (y / b) ** 2 <= 1.0

    def paint(o, d, t, col):
        t_top = (top_z - o[2]) / d[..., 2]
        x, y = o[0] + t_top * d[..., 0], o[1] + t_top * d[..., 1]
        A = (d[..., 0] / a) ** 2 + (d[..., 1] / b) ** 2
        B = 2 * (o[0] * d[..., 0] / a ** 2 + o[1] * d[..., 1] / b ** 2)
        disc = B * B - 4 * A * ((o[0] / a) ** 2 + (o[1] / b) ** 2 - 1)
        t_wall = (-B - np.sqrt(np.maximum(disc, 0.0))) / (2 * A)
        z_wall, y_wall = o[2] + t_wall * d[..., 2], o[1] + t_wall * d[..., 1]
        t_step = (y0 - o[1]) / d[..., 1]
        x_step, z_step = o[0] + t_step * d[..., 0], o[2] + t_step * d[..., 2]
        best, shade = np.full(t.shape, np.inf), np.ones(t.shape)
        for tc, ok, sh in ((t_top, inside(x, y) & (y > y0), 1.0),
                           (t_wall, (disc >= 0) & (y_wall > y0) & (z_wall >= 0) & (z_wall <= top_z), look.wall_shade),
                           (t_step, inside(x_step, y0) & (z_step >= 0) & (z_step <= top_z), look.wall_shade)):
            ok = ok & (tc > 0) & (tc < best)
            best, shade = np.where(ok, tc, best), np.where(ok, sh, shade)
        hit = best < t
        return np.where(hit, best, t), np.where(hit[..., None], shade[..., None] * dough, col), hit
    return paint


def painted(*painters):
    """Ray-cast callbacks applied in turn, each over what the ones before it left."""
    def paint(o, d, t, col):
        hit_any = np.zeros(t.shape, bool)
        for p in painters:
            t, col, hit = p(o, d, t, col)
            hit_any |= hit
        return t, col, hit_any
    return paint


def head_camera() -> Camera:
    K = intrinsics(TIMING.width, TIMING.height, 44.0)
    return Camera(K, look_at(np.array([0.05, -0.72, 0.62]), np.array([0.0, 0.05, 0.0])), TIMING.width, TIMING.height)


def write_capture(directory, look: Look, unrolled_from_y: float | None = None):
    """Motive CSV + rosbag2 + calibration; returns their paths, the frames' true nodes and whether
    the pin leaves each frame's outline in view. ``unrolled_from_y``: the dough beyond this board y
    stands 3.5 cm higher (the pin has not rolled it yet)."""
    cam = head_camera()
    t_frames = np.arange(0.0, TIMING.seconds, 1.0 / TIMING.camera_hz)
    handles = pin_trajectory(t_frames, TIMING)
    handles[:, :, 2] += (dough_height(t_frames) - (0.05 + 0.04 * np.exp(-t_frames / 30.0)))[:, None]  # rides on this dough
    rng = np.random.default_rng(7)
    t_mo, streams = mocap_streams(SynthConfig(mocap_hz=TIMING.mocap_hz, clock_offset_s=OFFSET_S, gap_rate_hz=0.2),
                                  t_frames, handles, cam.T_board_camera, rng)
    csv = write_motive_csv(directory / "take.csv", t_mo, streams, version="1.24", units="Millimeters",
                           rate_hz=TIMING.mocap_hz, timecode=True, take_name="independent")
    truth, visible = [], []
    alpha = np.full((cam.height, cam.width, 1), 255, np.uint8)
    with Rosbag2Writer(directory / "zed") as bag:
        for k, t in enumerate(t_frames):
            stamp = STAMP_EPOCH_NS + 3_000_000_000 + int(round(t * 1e9))
            if k % 10 == 0:
                bag.write(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", camera_info_msg(stamp, cam.K, cam.width, cam.height), stamp)
            slab = slab_at(t)
            extra = pin(handles[k])
            if unrolled_from_y is not None:
                extra = painted(unrolled_part(slab, look, unrolled_from_y, 0.035), extra)
            f = render(slab, cam, look, ss=2, seed=k, extra=extra)
            clean = render(slab, cam, look, ss=1, seed=k)
            outline = clean.dough ^ _eroded(clean.dough)
            _, _, hit = pin(handles[k])(*_centre_rays(cam), np.full(clean.depth.shape, np.inf), np.zeros(clean.depth.shape + (3,)))
            visible.append(_outline_in_view(cam, slab, outline, _dilated(hit)))
            truth.append(slab.nodes())
            bag.write(COLOR_TOPIC, "sensor_msgs/msg/Image",
                      image_msg(stamp, np.concatenate([f.rgb[..., ::-1], alpha], axis=2), "bgra8"), stamp)
            bag.write(DEPTH_TOPIC, "sensor_msgs/msg/Image", image_msg(stamp, f.depth, "32FC1"), stamp)
    calib = cam.save(directory / "camera_calib.json")
    return csv, directory / "zed", calib, np.array(truth), np.array(visible)


def _outline_in_view(cam: Camera, slab: Slab, outline: np.ndarray, pin_near: np.ndarray) -> bool:
    """The pin hides no crossing (seen at the top edge or the foot) and little of the outline."""
    nodes = slab.nodes()[1:]  # the centre is under the pin most of the time; it is not on the outline
    uv = np.vstack([cam.project(nodes)[0], cam.project(np.column_stack([nodes[:, :2], np.zeros(8)]))[0]])
    u, v = np.clip(np.rint(uv), 0, [cam.width - 1, cam.height - 1]).astype(int).T
    return not pin_near[v, u].any() and (outline & pin_near).sum() < 0.1 * outline.sum()


def _centre_rays(cam: Camera):
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(float)
    K, T = cam.K, cam.T_board_camera
    dc = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    return T[:3, 3], dc @ T[:3, :3].T


def _eroded(m):
    import cv2
    return cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0


def _dilated(m):
    import cv2
    return cv2.dilate(m.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0


@pytest.mark.slow
@pytest.mark.parametrize("look", list(LOOKS), ids=list(LOOKS))
def test_independent_capture_imports_with_good_graphs(look, tmp_path):
    csv, bag, calib, truth, visible = write_capture(tmp_path, LOOKS[look])
    r = import_capture(csv, bag, tmp_path / "demo", calib)
    assert abs(r.sync_offset_ms - OFFSET_S * 1e3) < 15.0, r.sync_offset_ms
    assert r.rollouts == 2 and r.frames == len(truth)
    demo = load_demo(tmp_path / "demo")
    ok = demo.graph.ok.astype(bool)
    assert visible.sum() >= 15
    assert ok[visible].all(), np.flatnonzero(visible & ~ok)
    err = np.linalg.norm(demo.graph.obj[:, :, :2] - truth[:, :, :2], axis=-1)[visible]
    assert err.max() < 0.005, err.max(axis=1)


@pytest.mark.slow
def test_a_half_rolled_dough_keeps_its_unrolled_part_as_the_synced_pin_pose_says_where_the_pin_is(tmp_path):
    """The far quarter of the dough stands 3.5 cm above the rolled rest, higher than a pin lying on
    the dough reaches above it. Only where the synced mocap pose puts the pin (and the hands) does
    standing high mean the pin, so that part stays dough and the footprint is the whole slab's."""
    csv, bag, calib, truth, visible = write_capture(tmp_path, LOOKS["wooden-board"], unrolled_from_y=0.13)
    no_hands = ImportConfig(rgbd=RGBDConfig(hand_radius_m=0.0))  # nobody holds this scene's pin
    r = import_capture(csv, bag, tmp_path / "demo", calib, no_hands)
    assert abs(r.sync_offset_ms - OFFSET_S * 1e3) < 15.0, r.sync_offset_ms
    assert not r.warnings, r.warnings
    demo = load_demo(tmp_path / "demo")
    ok = demo.graph.ok.astype(bool)
    assert visible.sum() >= 15
    assert ok[visible].all(), [demo.graph.reasons[k] for k in np.flatnonzero(visible & ~ok)]
    err = np.linalg.norm(demo.graph.obj[:, :, :2] - truth[:, :, :2], axis=-1)[visible]
    assert err.max() < 0.005, err.max(axis=1)


@pytest.mark.slow
def test_a_pin_pose_the_frames_contradict_is_not_trusted_and_the_import_says_so(tmp_path):
    """Wrist-to-handle offsets 14 cm off put the synced pin where the camera sees no pin. Those frames
    fall back to taking whatever stands high for the pin or hands, and the import warns."""
    csv, bag, calib, truth, visible = write_capture(tmp_path, LOOKS["blue-board"])
    off = (0.0, 0.0, 0.10, 1.0, 0.0, 0.0, 0.0)
    wrong = ImportConfig(wrists=WristConfig(left_to_handle=off, right_to_handle=off))
    r = import_capture(csv, bag, tmp_path / "demo", calib, wrong)
    assert any("synced pin pose" in w for w in r.warnings), r.warnings
    demo = load_demo(tmp_path / "demo")
    assert demo.graph.ok.astype(bool)[visible].all()
    err = np.linalg.norm(demo.graph.obj[:, :, :2] - truth[:, :, :2], axis=-1)[visible]
    assert err.max() < 0.005, err.max(axis=1)


def test_wooden_board_is_not_dough_and_the_reasons_say_what_was_seen(tmp_path):
    cam = head_camera()
    f = render(slab_at(0.0), cam, LOOKS["wooden-board"], ss=2)
    hsv = extract_object_graph(f.rgb, f.depth, cam, GraphConfig(mode="hsv"))
    assert not hsv.ok  # the board's colour is in the HSV box: the "dough" is the board
    g = extract_object_graph(f.rgb, f.depth, cam)
    assert g.ok and g.segmentation == "height", g.reason
    assert np.abs(g.nodes[:, :2] - slab_at(0.0).nodes()[:, :2]).max() < 0.003
    board_only = np.full_like(f.depth, np.nan)
    empty = render(Slab(height=0.0, radii=(1e-3, 1e-3)), cam, LOOKS["wooden-board"], ss=1)
    g = extract_object_graph(empty.rgb, empty.depth, cam, GraphConfig(mode="height"))
    assert not g.ok and "no region above the board plane" in g.reason
    g = extract_object_graph(f.rgb, board_only, cam)  # no depth at all: colours learned from the frame
    assert g.segmentation == "auto"

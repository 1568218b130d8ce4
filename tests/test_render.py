"""The simulator's RGB-D renderer: camera conventions, solid dough, board plane depth, the pin."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dgform.core.camera import Camera
from dgform.graph.config import GraphConfig
from dgform.sim.render.rgbd import (
    CameraConfig,
    HeadCameraConfig,
    RenderConfig,
    head_camera,
    render_rgbd,
    topdown_camera,
)


def box(n=10_000, seed=0, half=0.15, height=0.1):
    rng = np.random.default_rng(seed)
    return rng.uniform([-half, -half, 0.0], [half, half, height], (n, 3))


def in_hsv(rgb, lo, hi):
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8)) > 0


def test_topdown_camera_conventions():
    cfg = CameraConfig()
    cam = topdown_camera(cfg)
    assert (cam.width, cam.height) == (128, 128)
    uv, z = cam.project(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]))
    np.testing.assert_allclose(uv[0], [63.5, 63.5])
    np.testing.assert_allclose(z, cfg.height_m)
    assert uv[1, 0] > uv[0, 0] and uv[1, 1] == pytest.approx(63.5)  # board +x is image right
    assert uv[2, 1] < uv[0, 1] and uv[2, 0] == pytest.approx(63.5)  # board +y is image up
    # the documented board-plane scale
    assert (uv[1, 0] - uv[0, 0]) * cfg.meters_per_pixel == pytest.approx(0.1)
    assert cfg.meters_per_pixel == pytest.approx(2 * np.tan(np.radians(25)) / 128)


def test_jitter_stays_in_range_and_is_reproducible():
    cfg = CameraConfig()
    a = topdown_camera(cfg, np.random.default_rng(5))
    b = topdown_camera(cfg, np.random.default_rng(5))
    np.testing.assert_array_equal(a.T_board_camera, b.T_board_camera)
    poses = [topdown_camera(cfg, np.random.default_rng(s)).T_board_camera for s in range(30)]
    pos = np.array([T[:3, 3] for T in poses])
    assert np.all(np.abs(pos[:, :2]) <= cfg.jitter_xy_m + 1e-12)
    assert np.all(np.abs(pos[:, 2] - cfg.height_m) <= cfg.jitter_height_m + 1e-12)
    axis_down = np.array([-T[2, 2] for T in poses])  # optical axis . (-z)
    tilt = np.degrees(np.arccos(np.clip(axis_down, -1, 1)))
    assert tilt.max() <= np.hypot(cfg.jitter_tilt_deg, cfg.jitter_tilt_deg) + 1e-6 and tilt.max() > 0.5
    assert len({T.tobytes() for T in poses}) == 30


def test_dough_is_a_solid_surface_over_the_board_plane():
    cam = topdown_camera()
    frame = render_rgbd(box(), cam)
    assert frame.rgb.shape == (128, 128, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (128, 128) and frame.depth.dtype == np.float32
    assert frame.camera is cam
    dough = in_hsv(frame.rgb, GraphConfig().dough_hsv_lo, GraphConfig().dough_hsv_hi)
    # inside the box's footprint (shrunk by 2 px) every pixel is dough: no see-through holes
    uv, _ = cam.project(np.array([[-0.15, 0.15, 0.1], [0.15, -0.15, 0.1]]))
    (u0, v0), (u1, v1) = np.ceil(uv[0]) + 2, np.floor(uv[1]) - 2
    inner = dough[int(v0):int(v1) + 1, int(u0):int(u1) + 1]
    assert inner.all()
    # the top of the dough is about 0.1 m up: depth = camera height - top surface height
    top = np.median(frame.depth[int(v0):int(v1) + 1, int(u0):int(u1) + 1])
    assert 1.0 - 0.1 - 0.01 < top < 1.0 - 0.1 + 0.01
    # everything else lies on the board plane z = 0 exactly
    v, u = np.nonzero(~dough)
    pts = cam.deproject(np.stack([u, v], -1).astype(float), frame.depth[v, u].astype(float))
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-5)
    # board colour on the board, table colour outside it, neither is dough
    rc = RenderConfig()
    on_board = (np.abs(pts[:, 0]) < rc.board_size_m[0] / 2 - 0.01) & (np.abs(pts[:, 1]) < rc.board_size_m[1] / 2 - 0.01)
    off_board = (np.abs(pts[:, 0]) > rc.board_size_m[0] / 2 + 0.01) | (np.abs(pts[:, 1]) > rc.board_size_m[1] / 2 + 0.01)
    np.testing.assert_array_equal(frame.rgb[v[on_board], u[on_board]], np.broadcast_to(rc.board_rgb, (on_board.sum(), 3)))
    np.testing.assert_array_equal(frame.rgb[v[off_board], u[off_board]], np.broadcast_to(rc.table_rgb, (off_board.sum(), 3)))
    assert off_board.any()


def test_dough_shading_varies_with_the_surface():
    frame = render_rgbd(box(), topdown_camera())
    dough = in_hsv(frame.rgb, GraphConfig().dough_hsv_lo, GraphConfig().dough_hsv_hi)
    assert frame.rgb[dough].std(axis=0).max() > 3.0


def test_pin_capsule_depth_colour_and_hiding():
    cam = topdown_camera()
    ends = np.array([[-0.2, 0.05, 0.15], [0.2, 0.05, 0.15]])
    r = 0.03
    shown = render_rgbd(box(), cam, pin_ends=ends, pin_radius=r)
    hidden = render_rgbd(box(), cam)
    pin = in_hsv(shown.rgb, GraphConfig().pin_hsv_lo, GraphConfig().pin_hsv_hi)
    assert not in_hsv(hidden.rgb, GraphConfig().pin_hsv_lo, GraphConfig().pin_hsv_hi).any()
    # the pin pixel straight under the axis' middle is at the top of the capsule
    (u, v), _ = cam.project(np.array([0.0, 0.05, 0.15]))
    u, v = int(round(u)), int(round(v))
    assert pin[v, u]
    ray_o, ray_d = cam.pixel_rays(np.array([u, v], float))
    # analytic: distance along the ray to the cylinder (axis along x at y=0.05, z=0.15)
    oc = ray_o - np.array([0.0, 0.05, 0.15])
    dyz, oyz = ray_d[1:], oc[1:]
    a, b, c = dyz @ dyz, 2 * oyz @ dyz, oyz @ oyz - r * r
    t = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    z_expected = t * (ray_d @ cam.T_board_camera[:3, 2])
    assert shown.depth[v, u] == pytest.approx(z_expected, abs=1e-4)
    # the pin is longer than the dough: it shows beyond the dough on both sides, over the board
    (ul, _), _ = cam.project(np.array([-0.18, 0.05, 0.15]))
    (ur, _), _ = cam.project(np.array([0.18, 0.05, 0.15]))
    assert pin[v, int(round(ul))] and pin[v, int(round(ur))]
    # away from the pin nothing changed
    far = ~(cv2.dilate(pin.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
    np.testing.assert_array_equal(shown.rgb[far], hidden.rgb[far])


def test_batch_matches_single_frames():
    rng = np.random.default_rng(2)
    cams = [topdown_camera(rng=rng) for _ in range(3)]
    parts = np.stack([box(seed=s) for s in range(3)])
    batch = render_rgbd(parts, cams)
    assert batch.rgb.shape == (3, 128, 128, 3) and batch.depth.shape == (3, 128, 128)
    for b in range(3):
        one = render_rgbd(parts[b], cams[b])
        np.testing.assert_array_equal(one.rgb, batch.rgb[b])
        np.testing.assert_array_equal(one.depth, batch.depth[b])
    with pytest.raises(ValueError):
        render_rgbd(parts, cams[:2])


def test_head_camera_is_a_tilted_perspective_from_behind_the_board():
    cfg = HeadCameraConfig()
    cam = head_camera(cfg)
    assert (cam.width, cam.height) == (640, 360)
    eye = cam.T_board_camera[:3, 3]
    assert eye[1] < -0.3 and eye[2] > 0.3  # behind the near edge (y < 0), above the board
    frame = render_rgbd(box(), cam)
    dough = in_hsv(frame.rgb, GraphConfig().dough_hsv_lo, GraphConfig().dough_hsv_hi)
    (u, v), z = cam.project(np.zeros(3))
    assert dough[int(round(v)), int(round(u))]  # the board centre is covered by dough
    assert np.all(np.isfinite(frame.depth[dough]))
    bigger = head_camera(HeadCameraConfig(width=1280, height=720))
    assert isinstance(bigger, Camera) and bigger.K[0, 0] == pytest.approx(2 * cam.K[0, 0])
    jittered = head_camera(cfg, np.random.default_rng(0))
    assert not np.allclose(jittered.T_board_camera, cam.T_board_camera)


def test_render_speed_128():
    """A 128 x 128 frame of 10k particles renders in a few ms (generous bound for a loaded CI box)."""
    import time

    parts, cam = box(), topdown_camera()
    render_rgbd(parts, cam)
    t = []
    for _ in range(5):
        t0 = time.perf_counter()
        render_rgbd(parts, cam)
        t.append(time.perf_counter() - t0)
    assert min(t) * 1e3 < 25.0


def test_buried_particle_culling_is_exact():
    """The z-buffer equals a brute-force splat of every particle (no visible particle is culled)."""
    from dgform.sim.render.reference import _splat

    parts = box(3000, seed=4)[None]
    for cam in (topdown_camera(), head_camera(HeadCameraConfig(width=320, height=180))):
        cfg = RenderConfig()
        got = _splat(parts, [cam], cfg)[0]
        r = cfg.splat_radius(parts.shape[1])
        uv, z = cam.project(parts[0])
        r_px = r * cam.K[0, 0] / z
        R = int(np.ceil(r_px.max())) + 1
        ref = np.full((cam.height, cam.width), np.inf)
        for du in range(-R, R + 1):
            for dv in range(-R, R + 1):
                ui, vi = np.rint(uv[:, 0]) + du, np.rint(uv[:, 1]) + dv
                d2 = (ui - uv[:, 0]) ** 2 + (vi - uv[:, 1]) ** 2
                ok = (d2 <= r_px ** 2) & (ui >= 0) & (ui < cam.width) & (vi >= 0) & (vi < cam.height)
                val = z - np.sqrt(np.clip(1 - d2 / r_px ** 2, 0, 1)) * r
                np.minimum.at(ref, (vi[ok].astype(int), ui[ok].astype(int)), val[ok])
        np.testing.assert_allclose(got, ref, atol=2e-5)

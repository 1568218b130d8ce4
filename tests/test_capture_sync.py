"""Clock-offset estimation, handle sampling at frame times, and rollout splitting."""

from __future__ import annotations

import numpy as np
import pytest

from dgform.core.camera import intrinsics
from dgform.demos.capture.config import ImportConfig, RolloutConfig, SyncConfig
from dgform.demos.capture.frame_processor import FrameProcessor
from dgform.demos.capture.rollouts import split_rollouts
from dgform.demos.capture.sync import estimate_offset, sample_handles


def _stroke(t):
    return 0.1 * np.sin(2 * np.pi * t / 1.7) * np.cos(0.4 * t)


@pytest.mark.parametrize("true_offset", [-0.4, 0.0, 0.237, 0.6])
def test_offset_recovered_from_pin_passage(true_offset):
    rng = np.random.default_rng(0)
    mo_t = np.arange(0, 12, 1 / 120)
    cam_t = np.arange(0, 10, 1 / 30)
    mo_s = _stroke(mo_t - 1.0)
    # the camera sees the same passage with a bias (top of the pin) and pixel noise
    cam_s = _stroke(cam_t + true_offset - 1.0) + 0.01 + rng.normal(0, 0.002, len(cam_t))
    ok = rng.random(len(cam_t)) > 0.2
    r = estimate_offset(cam_t, cam_s, ok, mo_t, mo_s, SyncConfig(clock_offset_s=0.3, search_s=1.0))
    assert r.automatic
    assert r.offset_s == pytest.approx(true_offset, abs=0.006)
    assert r.residual_s is not None and r.residual_s < 0.02


def _top_down_scene(pin_y: float, W: int = 320, H: int = 240):
    """A camera 1 m above the board looking straight down, a 3 cm slab, and a flat-topped pin 8 cm
    up lying across it at board y = ``pin_y``: every pin pixel stands at exactly the same height."""
    K = intrinsics(W, H, 40.0)
    T = np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 1.0], [0, 0, 0, 1.0]])  # board <- camera
    v, u = np.mgrid[0:H, 0:W].astype(float)
    x, y = (u - K[0, 2]) / K[0, 0], -(v - K[1, 2]) / K[1, 1]  # board x, y per metre of depth
    height = np.zeros((H, W))
    for _ in range(3):  # where each ray meets the scene: the board point's x, y move with the height
        d = 1.0 - height
        bx, by = x * d, y * d
        slab = (np.abs(bx) < 0.15) & (np.abs(by) < 0.12)
        pin = (np.abs(by - pin_y) < 0.02) & (np.abs(bx) < 0.2)
        height = np.where(pin, 0.08, np.where(slab, 0.03, 0.0))
    proc = FrameProcessor(K, W, H, T, np.array([0.0, 1.0]), ImportConfig())
    depth = (1.0 - height).astype(np.float32)
    return proc, depth, pin, y * depth  # the board y each pixel's depth puts it at


@pytest.mark.parametrize("pin_y", [-0.06, 0.0, 0.047])
def test_the_cameras_pin_signal_is_the_centroid_of_a_flat_topped_pin(pin_y):
    """The sync's camera side: where the pin is along the rolling axis. A flat top (hundreds of
    pixels at one height) must give its centroid, not whichever of them a partial sort keeps; and
    unknown depth (0, NaN) is never the pin."""
    proc, depth, pin, board_y = _top_down_scene(pin_y)
    raised, top, n, signal = proc.raised(depth)
    assert top == pytest.approx(0.03, abs=0.002)  # the slab's face, to a 2 mm height bin
    np.testing.assert_array_equal(raised, pin)
    assert n == int(pin.sum()) and n > proc.cfg.rgbd.pin_top_pixels
    assert signal == pytest.approx(board_y[pin].mean(), abs=1e-5)
    holes = depth.copy()
    holes[::7, ::5], holes[3::11, 1::3], holes[5::13, ::2] = np.nan, 0.0, np.inf
    raised, _, n, signal = proc.raised(holes)
    np.testing.assert_array_equal(raised, pin & np.isfinite(holes) & (holes > 0))
    assert n == int(raised.sum())
    assert signal == pytest.approx(board_y[raised].mean(), abs=1e-5)


def test_manual_offset_kept_when_the_pin_is_rarely_seen():
    t = np.arange(0, 5, 1 / 30)
    ok = np.zeros(len(t), bool)
    ok[:3] = True
    r = estimate_offset(t, np.zeros(len(t)), ok, t, np.zeros(len(t)), SyncConfig(clock_offset_s=0.12))
    assert not r.automatic and r.offset_s == 0.12 and r.residual_s is None


def test_sample_handles_interpolates_and_refuses_long_gaps():
    mo_t = np.arange(0, 2, 0.01)
    h = np.zeros((len(mo_t), 2, 7))
    h[:, :, 0] = mo_t[:, None]
    yaw = mo_t * 0.5
    h[:, :, 3] = np.cos(yaw / 2)[:, None]
    h[:, :, 6] = np.sin(yaw / 2)[:, None]
    valid = np.ones((len(mo_t), 2), bool)
    valid[50:53, 0] = False    # 40 ms gap: bridged
    valid[100:130, 1] = False  # 300 ms gap: frames inside get no handles
    q = np.array([0.515, 1.15, 0.985, 2.5, -0.1])
    out, ok = sample_handles(mo_t, h, valid, q)
    np.testing.assert_array_equal(ok, [True, False, True, False, False])
    np.testing.assert_allclose(out[ok, :, 0], np.repeat(q[ok, None], 2, 1), atol=1e-9)
    np.testing.assert_allclose(2 * np.arctan2(out[ok, 0, 6], out[ok, 0, 3]), q[ok] * 0.5, atol=1e-4)


def test_rollouts_split_where_the_pin_is_lifted_even_as_the_dough_thins():
    t = np.arange(0, 12, 1 / 30)
    z = 0.13 - 0.004 * t  # pressing lower and lower: no fixed height would do
    for a, b in [(3.0, 4.0), (7.0, 8.2)]:
        sel = (t >= a) & (t < b)
        z[sel] += 0.04 * np.sin(np.pi * (t[sel] - a) / (b - a))
    h = np.zeros((len(t), 2, 7))
    h[:, :, 2] = z[:, None]
    r = split_rollouts(t, h, RolloutConfig())
    assert len(r) == 3
    starts, ends = [t[a] for a, _ in r], [t[b - 1] for _, b in r]
    assert starts[0] == 0.0 and ends[-1] == t[-1]
    # the pin leaves the dough at 3.0 s and 7.0 s and is back at 4.0 s and 8.2 s (hysteresis finds it)
    assert 2.95 < ends[0] < 3.1 and 3.9 < starts[1] < 4.05
    assert 6.95 < ends[1] < 7.1 and 8.1 < starts[2] < 8.25


def test_imported_frames_take_the_pin_and_the_hands_holding_it_where_the_synced_pose_puts_them():
    """Occluders of an imported frame: the pin between its handles, and a hand with its forearm
    rising above each handle; the rest of the frame (the dough ahead of the pin) is not."""
    proc, *_ = _top_down_scene(0.0)
    ends = np.array([[-0.15, 0.0, 0.06], [0.15, 0.0, 0.06]])
    cam = proc.camera

    def pixel(p):
        (u, v), = np.rint(cam.project(np.asarray([p], float))[0]).astype(int)
        return v, u

    pin_only = proc.occluders(ends, 0.03, hands=False)
    with_hands = proc.occluders(ends, 0.03, hands=True)
    assert pin_only[pixel([0.0, 0.0, 0.09])] and with_hands[pixel([0.0, 0.0, 0.09])]  # on the pin
    beside_handle = [0.15 + 0.05, 0.05, 0.12]  # a knuckle beside the handle, above it
    assert with_hands[pixel(beside_handle)] and not pin_only[pixel(beside_handle)]
    ahead = [0.0, 0.12, 0.05]  # the dough ahead of the pin, between the hands
    assert not with_hands[pixel(ahead)]
    assert with_hands.sum() > pin_only.sum() and (with_hands | pin_only).sum() == with_hands.sum()

"""ZED input: rosbag2 MCAP (any wrapper's topic names, every encoding), bare .mcap, frame folders."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from dgform.demos.capture.rosbag import Rosbag2Writer, camera_info_msg, image_msg
from dgform.demos.capture.zed import open_rgbd
from dgform.core.errors import InputError

W, H = 16, 12
K = np.array([[20.0, 0, 7.5], [0, 20.0, 5.5], [0, 0, 1]])
IMG, INFO = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
T0 = 1_700_000_000_000_000_000


def _frames(n):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (n, H, W, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 2.0, (n, H, W)).astype(np.float32)
    depth[:, 0, 0] = np.nan
    return rgb, depth


def _bag(path, ns="/zed/zed_node", color="rgb/image_rect_color", enc="bgra8", denc="32FC1",
         info="rgb/camera_info", n=4, depth_size=(H, W), skip_info=False):
    rgb, depth = _frames(n)
    with Rosbag2Writer(path) as bag:
        for k in range(n):
            s = T0 + k * 33_333_333
            if not skip_info:
                bag.write(f"{ns}/{info}", INFO, camera_info_msg(s, K, W, H), s)
            c = {"bgra8": np.concatenate([rgb[k][..., ::-1], np.full((H, W, 1), 255, np.uint8)], 2),
                 "bgr8": rgb[k][..., ::-1], "rgb8": rgb[k]}[enc]
            d = depth[k] if denc == "32FC1" else np.nan_to_num(depth[k] * 1000).astype(np.uint16)
            if depth_size != (H, W):
                d = np.zeros(depth_size, d.dtype)
            bag.write(f"{ns}/{color}", IMG, image_msg(s, c, enc), s)
            bag.write(f"{ns}/depth/depth_registered", IMG, image_msg(s, d, denc), s)
    return rgb, depth


@pytest.mark.parametrize("ns,color,info", [
    ("/zed/zed_node", "rgb/image_rect_color", "rgb/camera_info"),          # wrapper 4.x-5.0
    ("/zed/zed_node", "rgb/color/rect/image", "rgb/color/rect/camera_info"),  # wrapper 5.1+
    ("/zed2i/zed_node", "rgb/image_rect_color", "rgb/camera_info"),        # before 4.0
])
@pytest.mark.parametrize("enc,denc", [("bgra8", "32FC1"), ("rgb8", "16UC1"), ("bgr8", "32FC1")])
def test_rosbag2_topics_by_suffix_and_encodings(tmp_path, ns, color, info, enc, denc):
    rgb, depth = _bag(tmp_path / "bag", ns, color, enc, denc, info)
    src = open_rgbd(tmp_path / "bag")
    assert (src.width, src.height) == (W, H) and src.expected_frames == 4
    np.testing.assert_allclose(src.K, K)
    frames = list(src.frames())
    assert [f.index for f in frames] == [0, 1, 2, 3]
    np.testing.assert_allclose([f.t for f in frames], np.arange(4) * 0.033333333, atol=1e-9)
    np.testing.assert_array_equal(frames[2].rgb, rgb[2])
    tol = 1e-6 if denc == "32FC1" else 1e-3
    np.testing.assert_allclose(frames[2].depth[1:], depth[2][1:], atol=tol)
    assert np.isnan(frames[2].depth[0, 0])
    strided = next(src.frames(stride=2))
    np.testing.assert_array_equal(strided.rgb, rgb[0][::2, ::2])
    _same_depth_without_colour(src, frames)


def _same_depth_without_colour(src, frames):
    """A depth-only pass (the sync's) gives the frames' times and depths, and no colours."""
    depth_only = list(src.frames(colour=False))
    assert [(f.index, f.t) for f in depth_only] == [(f.index, f.t) for f in frames]
    assert all(f.rgb is None for f in depth_only)
    for a, b in zip(depth_only, frames):
        np.testing.assert_array_equal(a.depth, b.depth)


def test_bare_mcap_file(tmp_path):
    _bag(tmp_path / "bag")
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    assert len(list(open_rgbd(mcap).frames())) == 4


def test_missing_topic_and_size_mismatch_and_truncation(tmp_path):
    _bag(tmp_path / "noinfo", skip_info=True)
    with pytest.raises(InputError, match="camera_info"):
        open_rgbd(tmp_path / "noinfo")
    _bag(tmp_path / "sizes", depth_size=(6, 8))
    with pytest.raises(InputError, match="frame 0.*expected"):
        list(open_rgbd(tmp_path / "sizes").frames())
    _bag(tmp_path / "cut")
    mcap = next((tmp_path / "cut").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(InputError, match=str(mcap.name)):
        list(open_rgbd(tmp_path / "cut").frames())


def test_sqlite_bag_is_refused_with_a_hint(tmp_path):
    _bag(tmp_path / "bag")
    meta = tmp_path / "bag" / "metadata.yaml"
    meta.write_text(meta.read_text().replace("storage_identifier: mcap", "storage_identifier: sqlite3"))
    with pytest.raises(InputError, match="ros2 bag convert"):
        open_rgbd(tmp_path / "bag")


@pytest.mark.parametrize("depth_kind", ["png", "npy"])
def test_frame_folder(tmp_path, depth_kind):
    rgb, depth = _frames(3)
    d = tmp_path / "frames"
    (d / "color").mkdir(parents=True)
    for k in range(3):
        cv2.imwrite(str(d / "color" / f"{k:06d}.png"), rgb[k][..., ::-1])
        if depth_kind == "png":
            cv2.imwrite(str(d / f"depth_{k:06d}.png"), np.nan_to_num(depth[k] * 1000).astype(np.uint16))
        else:
            np.save(d / f"depth_{k:06d}.npy", depth[k])
    (d / "camera.json").write_text(json.dumps({"K": K.tolist(), "width": W, "height": H}))
    (d / "timestamps.csv").write_text("frame,time_s\n0,10.0\n1,10.05\n2,10.1\n")
    src = open_rgbd(d)
    assert src.T_board_camera is None
    frames = list(src.frames())
    np.testing.assert_allclose([f.t for f in frames], [0.0, 0.05, 0.1])
    np.testing.assert_array_equal(frames[1].rgb, rgb[1])
    np.testing.assert_allclose(frames[1].depth[1:], depth[1][1:], atol=1e-3)
    _same_depth_without_colour(src, frames)
    np.save(d / "depth_000001.npy", np.zeros((4, 4), np.float32)) if depth_kind == "npy" else \
        cv2.imwrite(str(d / "depth_000001.png"), np.zeros((4, 4), np.uint16))
    with pytest.raises(InputError, match="frame 1"):
        list(open_rgbd(d).frames())

"""Property tests: mutated Motive CSVs and ZED MCAPs give a valid result or an InputError, nothing else."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dgform.demos.capture.board import find_board, handle_poses
from dgform.demos.capture.config import BoardConfig, WristConfig
from dgform.demos.capture.optitrack import MocapStream, read_motive_csv, write_motive_csv
from dgform.demos.capture.rosbag import Rosbag2Writer, camera_info_msg, image_msg
from dgform.demos.capture.zed import open_rgbd
from dgform.core.errors import InputError

SETTINGS = settings(max_examples=80, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
N = 12


def _valid_csv() -> str:
    rng = np.random.default_rng(0)
    t = np.arange(N) / 120.0
    corners = np.array([[-0.4, 0.9, 0.3], [0.4, 0.9, 0.3], [0.4, 0.9, -0.3], [-0.4, 0.9, -0.3]])
    streams = [MocapStream(f"Board:C{k}", "Marker", np.repeat(c[None], N, 0), np.ones(N, bool))
               for k, c in enumerate(corners)]
    for side in ("LeftWrist", "RightWrist"):
        q = np.tile([1.0, 0, 0, 0], (N, 1))
        streams.append(MocapStream(side, "Rigid Body", rng.normal(0, 0.1, (N, 3)), rng.random(N) > 0.1, q, np.zeros(N)))
    with tempfile.TemporaryDirectory() as d:
        return write_motive_csv(Path(d) / "v.csv", t, streams).read_text()


VALID_CSV = _valid_csv()
TEXT = st.text(alphabet="0123456789.,-eE+ \nabcNnaIif\"", max_size=12)
CSV_EDIT = st.one_of(
    st.tuples(st.just("insert"), st.integers(0, len(VALID_CSV)), TEXT),
    st.tuples(st.just("delete"), st.integers(0, len(VALID_CSV)), st.integers(1, 40)),
    st.tuples(st.just("truncate"), st.integers(0, len(VALID_CSV)), st.just(0)),
    st.tuples(st.just("swap_lines"), st.integers(0, 30), st.integers(0, 30)),
)


def _apply_csv(text: str, edit) -> str:
    op, a, b = edit
    if op == "insert":
        return text[:a] + b + text[a:]
    if op == "delete":
        return text[:a] + text[a + b:]
    if op == "truncate":
        return text[:a]
    lines = text.split("\n")
    a, b = a % len(lines), b % len(lines)
    lines[a], lines[b] = lines[b], lines[a]
    return "\n".join(lines)


@SETTINGS
@given(st.lists(CSV_EDIT, min_size=1, max_size=3))
def test_mutated_motive_csv(tmp_path_factory, edits):
    text = VALID_CSV
    for e in edits:
        text = _apply_csv(text, e)
    path = tmp_path_factory.mktemp("csv") / "m.csv"
    path.write_text(text)
    try:
        take = read_motive_csv(path)
        board = find_board(take, BoardConfig())
        handles, valid = handle_poses(take, board, WristConfig())
    except InputError as e:
        assert str(path) in str(e)
        return
    assert np.all(np.isfinite(take.times)) and np.all(np.diff(take.times) > 0)
    for s in take.streams.values():
        assert np.all(np.isfinite(s.position[s.valid]))
        if s.quat is not None:
            np.testing.assert_allclose(np.linalg.norm(s.quat[s.valid], axis=1), 1.0, atol=1e-6)
    assert handles.shape == (len(take.times), 2, 7) and np.all(np.isfinite(handles[valid]))


W, H = 8, 6
K = np.array([[10.0, 0, 3.5], [0, 10.0, 2.5], [0, 0, 1]])
T0 = 1_700_000_000_000_000_000


def _write_bag(directory: Path, color_fields: dict, depth_fields: dict, n: int = 3) -> None:
    rng = np.random.default_rng(1)
    with Rosbag2Writer(directory) as bag:
        for k in range(n):
            s = T0 + k * 50_000_000
            bag.write("/zed/zed_node/rgb/camera_info", "sensor_msgs/msg/CameraInfo", camera_info_msg(s, K, W, H), s)
            c = image_msg(s, rng.integers(0, 255, (H, W, 4), dtype=np.uint8), "bgra8")
            d = image_msg(s, rng.uniform(0.4, 2, (H, W)).astype(np.float32), "32FC1")
            c.update(color_fields)
            d.update(depth_fields)
            bag.write("/zed/zed_node/rgb/image_rect_color", "sensor_msgs/msg/Image", c, s)
            bag.write("/zed/zed_node/depth/depth_registered", "sensor_msgs/msg/Image", d, s)


def _check_source(path: Path) -> None:
    try:
        src = open_rgbd(path)
        frames = list(src.frames())
    except InputError:
        return
    for f in frames:
        assert f.rgb.dtype == np.uint8 and f.rgb.shape == (src.height, src.width, 3)
        assert f.depth.dtype == np.float32 and f.depth.shape == (src.height, src.width)
        assert not np.any(f.depth <= 0)


FIELD = st.one_of(
    st.tuples(st.just("width"), st.integers(0, 20)),
    st.tuples(st.just("height"), st.integers(0, 20)),
    st.tuples(st.just("step"), st.integers(0, 64)),
    st.tuples(st.just("encoding"), st.sampled_from(["bgra8", "rgb8", "mono8", "32FC1", "16UC1", "", "yuv422"])),
    st.tuples(st.just("data"), st.binary(max_size=300)),
    st.tuples(st.just("header"), st.fixed_dictionaries({
        "stamp": st.fixed_dictionaries({"sec": st.integers(0, 2 ** 31 - 1), "nanosec": st.integers(0, 10 ** 9 - 1)}),
        "frame_id": st.text(max_size=5)})),
)


@SETTINGS
@given(st.dictionaries(st.sampled_from(["color", "depth"]), st.lists(FIELD, max_size=2), max_size=2))
def test_mutated_zed_message_fields(tmp_path_factory, changes):
    fields = {k: dict(v) for k, v in changes.items()}
    d = tmp_path_factory.mktemp("bag") / "bag"
    _write_bag(d, fields.get("color", {}), fields.get("depth", {}))
    _check_source(d)


@pytest.fixture(scope="module")
def valid_mcap_bytes(tmp_path_factory) -> bytes:
    d = tmp_path_factory.mktemp("good") / "bag"
    _write_bag(d, {}, {})
    return next(d.glob("*.mcap")).read_bytes()


@SETTINGS
@given(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=4), st.booleans(),
       st.floats(0.05, 1))
def test_mutated_zed_mcap_bytes(tmp_path_factory, valid_mcap_bytes, flips, truncate, keep):
    data = bytearray(valid_mcap_bytes)
    for pos, value in flips:
        data[int(pos * (len(data) - 1))] = value
    if truncate:
        data = data[: int(keep * len(data))]
    p = tmp_path_factory.mktemp("raw") / "x.mcap"
    p.write_bytes(bytes(data))
    _check_source(p)

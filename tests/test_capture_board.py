"""Board frame from the corner markers (Motive y-up -> board z-up), wrist clusters and handle poses."""

from __future__ import annotations

import numpy as np
import pytest

from dgform.demos.capture.board import find_board, handle_poses, stream_pose
from dgform.demos.capture.config import BoardConfig, WristConfig
from dgform.demos.capture.optitrack import MocapStream, read_motive_csv, write_motive_csv
from dgform.demos.capture.synth import WRIST_MARKERS, SynthConfig, motive_from_board
from dgform.core.errors import InputError
from dgform.core.geometry import (
    invert_transform,
    matrix_to_quat,
    pose_to_transform,
    quat_from_yaw,
    transform_points,
)

N = 60


def _take(tmp_path, rng, *, wrists_as: str, extra_static: bool = False, corner_names=None):
    cfg = SynthConfig(motive_yaw=0.7)
    T_mb = motive_from_board(cfg)
    t = np.arange(N) / 120.0
    corners_b = np.array([[-0.4, -0.3, 0], [0.4, -0.3, 0], [0.4, 0.3, 0], [-0.4, 0.3, 0]])
    names = corner_names or [f"Board:Corner{k + 1}" for k in range(4)]
    streams = [MocapStream(n, "Marker", np.repeat(transform_points(T_mb, c[None]), N, 0)
                           + rng.normal(0, 2e-4, (N, 3)), np.ones(N, bool)) for n, c in zip(names, corners_b)]
    if extra_static:  # a static marker that is not a board corner (e.g. on the table)
        streams.append(MocapStream("Table", "Marker", np.repeat(transform_points(T_mb, [[0.9, 0.05, -0.1]]), N, 0),
                                   np.ones(N, bool)))
    # Left handle moves along board y with yaw 0.2; wrist = handle * inverse(offset)
    yaw = np.full(N, 0.2)
    pos = np.stack([np.full(N, -0.15), np.linspace(-0.1, 0.1, N), np.full(N, 0.12)], axis=1)
    T_bh = pose_to_transform(np.concatenate([pos, quat_from_yaw(yaw)], axis=1))
    offset = WristConfig().left_to_handle
    T_mw = T_mb @ T_bh @ invert_transform(pose_to_transform(np.asarray(offset)))
    valid = np.ones((N, len(WRIST_MARKERS)), bool)
    valid[10:20, 0] = False  # one marker occluded: the cluster still has three
    for side in ("LeftWrist", "RightWrist"):
        if wrists_as == "rigid_body":
            streams.append(MocapStream(side, "Rigid Body", T_mw[:, :3, 3], np.ones(N, bool),
                                       matrix_to_quat(T_mw[:, :3, :3]), np.zeros(N)))
        else:
            pts = np.einsum("tij,kj->tki", T_mw[:, :3, :3], WRIST_MARKERS) + T_mw[:, None, :3, 3]
            for k in range(len(WRIST_MARKERS)):
                streams.append(MocapStream(f"{side}:Marker{k + 1}", "Marker", pts[:, k], valid[:, k]))
    path = write_motive_csv(tmp_path / f"{wrists_as}.csv", t, streams, version="1.24")
    return read_motive_csv(path), T_bh


@pytest.mark.parametrize("wrists_as", ["rigid_body", "markers"])
def test_board_frame_and_handles_recover_the_board_frame_truth(tmp_path, wrists_as):
    rng = np.random.default_rng(0)
    take, T_bh = _take(tmp_path, rng, wrists_as=wrists_as, extra_static=True)
    board = find_board(take, BoardConfig())
    assert sorted(board.markers) == [f"Board:Corner{k + 1}" for k in range(4)]
    assert board.size_m == pytest.approx((0.8, 0.6), abs=2e-3)
    handles, valid = handle_poses(take, board, WristConfig())
    assert valid.all()
    np.testing.assert_allclose(handles[:, 0, :3], T_bh[:, :3, 3], atol=3e-3)
    q_true = matrix_to_quat(T_bh[:, :3, :3])
    dots = np.abs(np.sum(handles[:, 0, 3:] * q_true, axis=1))
    assert dots.min() > 0.9995  # within ~3.6 degrees, up to sign


def test_named_board_markers(tmp_path):
    rng = np.random.default_rng(1)
    names = ["Table:TL", "Table:TR", "Table:BR", "Table:BL"]
    take, _ = _take(tmp_path, rng, wrists_as="rigid_body", corner_names=names)
    board = find_board(take, BoardConfig(marker_names=("TL", "TR", "BR", "BL")))
    corners = transform_points(board.T_board_motive, np.stack([take.streams[n].position[0] for n in names]))
    np.testing.assert_allclose(np.abs(corners[:, :2]), [[0.4, 0.3]] * 4, atol=2e-3)
    np.testing.assert_allclose(corners[:, 2], 0.0, atol=2e-3)
    with pytest.raises(InputError, match="no marker named 'Nope'"):
        find_board(take, BoardConfig(marker_names=("TL", "TR", "BR", "Nope")))


def test_cluster_with_too_few_visible_markers_is_invalid(tmp_path):
    rng = np.random.default_rng(2)
    take, _ = _take(tmp_path, rng, wrists_as="markers")
    for k in (1, 2):
        take.streams[f"LeftWrist:Marker{k + 1}"].valid[30:35] = False
    _, ok = stream_pose(take, "LeftWrist")
    assert not ok[30:35].any() and ok[:10].all()
    with pytest.raises(InputError, match="expected a rigid body or a cluster"):
        stream_pose(take, "Head")


def test_no_rectangle_is_an_input_error(tmp_path):
    t = np.arange(N) / 120.0
    pts = [[0, 0, 0], [1, 0, 0], [0.2, 0, 0.3], [0.9, 0, 1.7]]  # static but not a rectangle
    streams = [MocapStream(f"M{k}", "Marker", np.repeat([p], N, 0), np.ones(N, bool)) for k, p in enumerate(pts)]
    take = read_motive_csv(write_motive_csv(tmp_path / "x.csv", t, streams))
    with pytest.raises(InputError, match="rectangle"):
        find_board(take, BoardConfig())

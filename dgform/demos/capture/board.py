"""Board frame from the four board markers, and wrist/camera poses in it.

The board frame (docs/design.md) has its origin at the board centre, x along the long edge, z up out of
the board. Motive's world is y-up; this module is where positions leave it. Wrists are rigid bodies
or clusters of >= 3 markers (``Wrist:Marker1`` ...); a cluster's frame is fixed by its own markers
(origin at their centroid, x from the first to the second, z normal to the first three).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from dgform.demos.capture.config import BoardConfig, WristConfig
from dgform.demos.capture.optitrack import ROTATING_TYPES, MocapTake
from dgform.core.errors import InputError
from dgform.core.geometry import (
    invert_transform,
    make_transform,
    matrix_to_quat,
    pose_to_transform,
    quat_to_matrix,
    transform_to_pose,
)

MIN_EDGE_M = 0.05
MAX_BOARD_CANDIDATES = 16
"""Only the most static markers are tried as board corners (C(16, 4) = 1820 rectangles at most)."""


@dataclass
class BoardFrame:
    T_board_motive: np.ndarray
    markers: list[str]
    size_m: tuple[float, float]
    """Long and short edge lengths of the marker rectangle."""


def find_board(take: MocapTake, cfg: BoardConfig) -> BoardFrame:
    """The board frame from the named board markers, or from four static markers forming a rectangle."""
    if cfg.marker_names:
        if len(cfg.marker_names) != 4:
            raise InputError(take.path, "board markers", f"{len(cfg.marker_names)} names given; expected 4")
        names = []
        for n in cfg.marker_names:
            s = take.find(n)
            if s is None:
                raise InputError(take.path, "header", f"no marker named {n!r} (board marker)")
            names.append(s.name)
        pts = _static_positions(take, names)
    else:
        names, pts = _auto_board(take, cfg)
    return _frame_from_corners(take, names, pts, cfg)


def _static_positions(take: MocapTake, names: list[str]) -> np.ndarray:
    out = []
    for n in names:
        s = take.streams[n]
        if not s.valid.any():
            raise InputError(take.path, f"marker {n!r}", "never visible; expected a board marker position")
        out.append(np.median(s.position[s.valid], axis=0))
    return np.array(out)


def _auto_board(take: MocapTake, cfg: BoardConfig) -> tuple[list[str], np.ndarray]:
    spread = {}
    for n, s in take.streams.items():
        if s.kind in ROTATING_TYPES or s.valid.mean() < 0.5:
            continue
        sd = float(np.max(np.std(s.position[s.valid], axis=0)))
        if sd < cfg.static_max_std_m:
            spread[n] = sd
    cands = sorted(spread, key=spread.get)[:MAX_BOARD_CANDIDATES]
    if len(cands) < 4:
        raise InputError(take.path, "markers", f"found {len(cands)} static markers; expected the four "
                         "board-corner markers (or name them: --board-markers A B C D)")
    pts_all = _static_positions(take, cands)
    best: tuple[float, float, tuple[int, ...]] | None = None
    for combo in itertools.combinations(range(len(cands)), 4):
        p = _order_ring(pts_all[list(combo)])
        d1, d2 = np.linalg.norm(p[0] - p[2]), np.linalg.norm(p[1] - p[3])
        edges = np.linalg.norm(p - np.roll(p, -1, axis=0), axis=1)
        if edges.min() < MIN_EDGE_M:
            continue
        defect = (abs(d1 - d2) + np.linalg.norm((p[0] + p[2] - p[1] - p[3]) / 2)) / (0.5 * (d1 + d2))
        area = edges[0] * edges[1]
        if defect < cfg.rectangle_tolerance and (best is None or (defect, -area) < best[:2]):
            best = (defect, -area, combo)
    if best is None:
        raise InputError(take.path, "markers", f"no four of the {len(cands)} static markers form a rectangle "
                         f"(tolerance {cfg.rectangle_tolerance}); name the board markers instead")
    idx = list(best[2])
    return [cands[i] for i in idx], pts_all[idx]


def _plane_normal(p: np.ndarray) -> np.ndarray:
    return np.linalg.svd(p - p.mean(axis=0))[2][-1]


def _order_ring(p: np.ndarray) -> np.ndarray:
    """Order four points by angle around their centroid in their best-fit plane."""
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c)
    uv = (p - c) @ vt[:2].T
    return p[np.argsort(np.arctan2(uv[:, 1], uv[:, 0]))]


def _frame_from_corners(take: MocapTake, names: list[str], pts: np.ndarray, cfg: BoardConfig) -> BoardFrame:
    p = _order_ring(pts)
    c = p.mean(axis=0)
    z = _plane_normal(p)
    if z[cfg.motive_up_axis] < 0:
        z = -z
    e = p - np.roll(p, -1, axis=0)
    lengths = np.linalg.norm(e, axis=1)
    if lengths.min() < MIN_EDGE_M:
        raise InputError(take.path, "board markers", f"markers {names} are {lengths.min():.3f} m apart; "
                         "expected board corners at least 5 cm apart")
    # Opposite edges point opposite ways around the ring: e0 - e2 and e1 - e3 are the two edge axes.
    a, b = e[0] - e[2], e[1] - e[3]
    long_axis, long_len, short_len = (a, lengths[[0, 2]].mean(), lengths[[1, 3]].mean())
    if lengths[[1, 3]].mean() > long_len:
        long_axis, long_len, short_len = b, lengths[[1, 3]].mean(), lengths[[0, 2]].mean()
    x = long_axis - np.dot(long_axis, z) * z
    x /= np.linalg.norm(x)
    if x[cfg.x_hint_axis] < 0:
        x = -x
    y = np.cross(z, x)
    T_motive_board = make_transform(np.stack([x, y, z], axis=1), c)
    return BoardFrame(invert_transform(T_motive_board), names, (float(long_len), float(short_len)))


def stream_pose(take: MocapTake, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Poses [T,4,4] in Motive's frame and validity [T] of a rigid body or a marker cluster."""
    s = take.find(name)
    if s is not None and s.kind in ROTATING_TYPES:
        pos = np.where(s.valid[:, None], s.position, 0.0)  # invalid samples: identity, masked out
        return make_transform(quat_to_matrix(s.quat), pos), s.valid.copy()
    members = [n for n, st in take.streams.items()
               if n.startswith(name + ":") and st.kind not in ROTATING_TYPES]
    if len(members) < 3:
        raise InputError(take.path, "header", f"no rigid body {name!r} and {len(members)} markers "
                         f"named '{name}:...'; expected a rigid body or a cluster of >= 3 markers")
    P = np.stack([take.streams[n].position for n in members], axis=1)
    W = np.stack([take.streams[n].valid for n in members], axis=1)
    full = W.all(axis=1)
    if not full.any():
        raise InputError(take.path, f"cluster {name!r}", "its markers are never all visible together; "
                         "expected at least one frame with the whole cluster")
    R0, c0 = _cluster_axes(P[full])
    local = np.median(np.einsum("tji,tkj->tki", R0, P[full] - c0[:, None]), axis=0)
    return _kabsch(local, np.where(W[..., None], P, 0.0), W)


def _cluster_axes(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = P.mean(axis=1)
    x = P[:, 1] - P[:, 0]
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=-1), c


def _kabsch(local: np.ndarray, P: np.ndarray, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame rigid fit of the cluster's local shape [K,3] to the visible markers (>= 3)."""
    w = W.astype(float)
    n = w.sum(axis=1)
    ok = n >= 3
    nn = np.maximum(n, 1.0)[:, None]
    lc = (w @ local) / nn
    pc = np.einsum("tk,tki->ti", w, P) / nn
    H = np.einsum("tk,tki,tkj->tij", w, local[None] - lc[:, None], P - pc[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, 1, 2) @ np.swapaxes(U, 1, 2)))
    D = np.zeros_like(H)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.where(d == 0, 1.0, d)
    R = np.swapaxes(Vt, 1, 2) @ D @ np.swapaxes(U, 1, 2)
    t = pc - np.einsum("tij,tj->ti", R, lc)
    T = make_transform(R, t)
    T[~ok] = np.eye(4)
    return T, ok


def handle_poses(take: MocapTake, board: BoardFrame, cfg: WristConfig) -> tuple[np.ndarray, np.ndarray]:
    """Left/right rolling-pin handle poses [T,2,7] in the board frame and their validity [T,2]."""
    poses, valid = [], []
    for name, offset in ((cfg.left_name, cfg.left_to_handle), (cfg.right_name, cfg.right_to_handle)):
        T, ok = stream_pose(take, name)
        T_board = board.T_board_motive @ T @ pose_to_transform(np.asarray(offset, float))
        poses.append(transform_to_pose(T_board))
        valid.append(ok)
    return np.stack(poses, axis=1), np.stack(valid, axis=1)


def camera_from_body(take: MocapTake, board: BoardFrame, body: str, body_to_optical) -> np.ndarray:
    """T_board_camera from a rigid body on the camera (mean pose: the camera does not move)."""
    T, ok = stream_pose(take, body)
    if not ok.any():
        raise InputError(take.path, f"rigid body {body!r}", "never tracked; expected the camera pose")
    t = np.median(T[ok, :3, 3], axis=0)
    q = matrix_to_quat(T[ok, :3, :3])
    q = q * np.sign(q @ q[0])[:, None]
    qm = q.mean(axis=0)
    T_motive_body = make_transform(quat_to_matrix(qm / np.linalg.norm(qm)), t)
    return board.T_board_motive @ T_motive_body @ pose_to_transform(np.asarray(body_to_optical, float))

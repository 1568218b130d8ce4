"""RGB-D frame -> the paper's 9-node object graph, in the board frame (paper Section III-A).

Pipeline: segmentation of the dough (``height``: what stands above the board plane, colour moving
the outline onto the visible edge; or by colour: ``segment``), its footprint on the board plane,
the centre, four lines through it at 0/45/90/135 deg IN THE BOARD PLANE and their eight outermost
crossings with the outline, then heights and raw depths from the depth image.

Node order (docs/design.md): node 0 the centre, nodes 1..8 the crossings counter-clockwise from board +x
(0, 45, ..., 315 deg). Features per node: x, y (board frame, m), height above the board (m), and
the raw sensor depth (m). Boundary nodes read height and depth ``cfg.edge_inset_m`` inside the
outline (at the outline itself depth jumps between dough and board). Depth holes (0, NaN, inf) are
filled from the median of the valid dough depths around; with none valid the height comes from the
board plane.

Two ways to read an image:
- with a ``Camera`` (sim renders, real ZED frames): the image outline's rays are cut with the board
  and the dough's top (``outline``): a footprint polygon in the board plane, the same for top-down
  and tilted views; its centroid and exact crossings, refined by colour along each line's image.
- without one, the image is a top-down orthographic view at ``cfg.meters_per_pixel``, image centre
  at the board origin, image right = board +x, image up = board +y. Crossings are then refined to
  sub-pixel accuracy from the colours across the edge.

Failure is explicit: ``ok`` is False with a ``reason`` (no dough, dough touching the image border,
occluded outline, degenerate contour), and the node arrays are zeros.

``extract_object_graphs`` takes a batch's camera frames through the stages after the segmentation
together: the same graphs as one frame at a time, with the small-array work of all frames done as
one array computation (for one frame it is mostly NumPy call overhead).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import Sequence

import cv2
import numpy as np

from dgform.core.camera import Camera
from dgform.core.errors import InputError
from dgform.graph import contour
from dgform.graph.config import TOPDOWN_HEIGHT_M, TOPDOWN_METERS_PER_PIXEL, GraphConfig
from dgform.graph.height import heights, segment_by_height
from dgform.graph.outline import board_outline, polygon_centroid, ray_crossings, refine
from dgform.graph.rectify import growing_window_median, median, valid_depth, window_median
from dgform.graph.segment import Segmentation, segment

__all__ = ["GraphConfig", "ObjectGraph", "extract_object_graph", "extract_object_graphs", "EDGES_OO",
           "N_OBJECT_NODES", "N_FEATURES"]

N_OBJECT_NODES = 9
N_FEATURES = 4
EDGES_OO: list[tuple[int, int]] = [(0, k) for k in range(1, 9)] + [(k, k % 8 + 1) for k in range(1, 9)]
"""Undirected object-object edges: each boundary node to the centre and to its ring neighbours."""


@dataclass
class ObjectGraph:
    ok: bool
    reason: str
    nodes: np.ndarray = field(default_factory=lambda: np.zeros((N_OBJECT_NODES, 3)))
    """[9,3] board x, y and height above the board (m)."""
    features: np.ndarray = field(default_factory=lambda: np.zeros((N_OBJECT_NODES, N_FEATURES)))
    """[9,4] x, y, height, raw depth (m); always finite."""
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((N_OBJECT_NODES, 2)))
    """[9,2] (u, v) image coordinates of the nodes."""
    area_m2: float = 0.0
    centre_px: tuple[float, float] = (0.0, 0.0)
    mask: np.ndarray | None = None
    """bool [H,W] dough region in the image (None when segmentation found nothing)."""
    segmentation: str = ""
    """The segmentation mode that ran (``height``, ``auto`` or ``hsv``; ``best`` picks one)."""

    @classmethod
    def failed(cls, reason: str, mask: np.ndarray | None = None, segmentation: str = "") -> "ObjectGraph":
        return cls(False, reason, mask=mask, segmentation=segmentation)


def _directions(image_axes: bool) -> np.ndarray:
    """Unit grid directions of the eight half-lines; image rows grow towards board -y."""
    a = np.radians(contour.NODE_ANGLES_DEG)
    return np.stack([np.cos(a), -np.sin(a) if image_axes else np.sin(a)], axis=-1)


_IMAGE_DIRS, _BOARD_DIRS = _directions(image_axes=True), _directions(image_axes=False)


def _degenerate(t: np.ndarray) -> str | None:
    missing = np.flatnonzero(~np.isfinite(t) | (t <= 0))
    if missing.size:
        angles = ", ".join(f"{contour.NODE_ANGLES_DEG[i]:.0f}" for i in missing)
        return f"degenerate contour: no outline crossing along the half-line(s) at {angles} deg"
    return None


def _outside(region: np.ndarray, c: tuple[float, float]) -> str | None:
    r, col = int(round(c[1])), int(round(c[0]))
    if not region[r, col]:
        return "degenerate contour: the contour centre lies outside the dough (ring or crescent shape)"
    return None


def _inset(c, t: np.ndarray, dirs: np.ndarray, inset: float) -> np.ndarray:
    """Where nodes read height and depth: the centre, and each crossing moved ``inset`` grid units
    back towards it (never past it)."""
    return np.vstack([c, np.asarray(c) + np.maximum(t - inset, 0.0)[:, None] * dirs])


def _raw_depth(depth: np.ndarray, region: np.ndarray, pixels: np.ndarray, half: int,
               fallback: np.ndarray) -> np.ndarray:
    """Sensor depth at each node pixel: median of valid dough depths in a window, else ``fallback``."""
    d = window_median(depth, region, pixels[:, ::-1], half, depth=True)
    return np.where(np.isfinite(d), d, fallback)


def _orthographic(rgb, depth, seg: Segmentation, cfg: GraphConfig):
    mpp = cfg.meters_per_pixel or TOPDOWN_METERS_PER_PIXEL
    mask, off = seg.dough, seg.offset
    c = contour.centroid_of(contour.soft_coverage(rgb[seg.window], mask, 2, cfg.min_contrast))
    if (reason := _outside(mask, c)) is not None:
        return reason
    dirs = _IMAGE_DIRS
    t = contour.half_line_crossings(mask.astype(np.float32), c, dirs, cfg.line_step_px)
    if (reason := _degenerate(t)) is not None:
        return reason
    t = contour.refine_by_colour(rgb[seg.window], c, dirs, t, cfg.colour_band_px, cfg.line_step_px, cfg.min_contrast)
    local = np.vstack([c, np.asarray(c) + t[:, None] * dirs])
    inside = _inset(c, t, dirs, cfg.edge_inset_m / mpp)
    pixels = local + off
    H, W = seg.shape
    xy = np.stack([(pixels[:, 0] - (W - 1) / 2) * mpp, ((H - 1) / 2 - pixels[:, 1]) * mpp], axis=-1)
    d = depth[seg.window]
    board = valid_depth(d) & ~mask & ~seg.excluded
    if cfg.board_depth_m is not None:
        board_depth = cfg.board_depth_m
    elif board.any():
        board_depth = float(np.median(d[board]))
    else:
        board_depth = TOPDOWN_HEIGHT_M
    raw = _raw_depth(d, mask & ~seg.excluded, inside, cfg.depth_window_px, np.full(9, board_depth))
    height = board_depth - raw
    area = float(np.count_nonzero(mask)) * mpp * mpp
    return xy, height, raw, pixels, area


class _PoseOnce(Camera):
    """A frame's camera with its inverse pose computed once (``Camera.project`` inverts the pose on
    every call, and one frame's extraction projects four times)."""

    @functools.cached_property
    def T_camera_board(self) -> np.ndarray:
        return super().T_camera_board


@dataclass
class _Crossings:
    """A camera frame between its footprint on the board and the colour refinement of its crossings."""

    camera: Camera
    seg: Segmentation
    z: np.ndarray
    """[h,w] board height of the window's pixels."""
    visible: np.ndarray
    """[h,w] the dough itself: not a pin lying on it, nor board pixels the mask took in at its edge."""
    board: np.ndarray
    """[n,2] float32 footprint polygon."""
    centre: np.ndarray
    t: np.ndarray
    """[8] distance of each crossing from the centre along its half-line (board m)."""
    z_edge: np.ndarray
    """[8] height of the footprint's plane at each crossing."""
    rgb: np.ndarray
    """The window's colours (contiguous)."""


def _crossings(rgb, depth, seg: Segmentation, camera: Camera, cfg: GraphConfig) -> _Crossings | str:
    """A camera frame's footprint and the crossings of its four lines, or why it has none."""
    camera = _PoseOnce(camera.K, camera.T_board_camera, camera.width, camera.height)
    d = depth[seg.window]
    z = seg.height if seg.height is not None else heights(d, camera, seg.offset)
    visible = seg.dough & ~seg.excluded & (z > cfg.height_min_m)
    out = board_outline(seg.dough, z if visible.any() else None, d, visible, camera, seg.offset)
    c = None if out is None else polygon_centroid(out.board)
    if c is None:
        return "degenerate contour: the outline encloses no area on the board plane"
    board = out.board.astype(np.float32)
    if cv2.pointPolygonTest(board, (float(c[0]), float(c[1])), False) < 0:
        return "degenerate contour: the contour centre lies outside the dough (ring or crescent shape)"
    t, edge = ray_crossings(out.board, c, _BOARD_DIRS)
    if (reason := _degenerate(t)) is not None:
        return reason
    i, frac = edge[:, 0].astype(np.int64), edge[:, 1]  # every half-line crossed an edge: frac is finite
    z_edge = out.z[i] * (1 - frac) + out.z[(i + 1) % len(out.z)] * frac
    return _Crossings(camera, seg, z, visible, board, c, t, z_edge, np.ascontiguousarray(rgb[seg.window]))


def _nodes(fs: list[_Crossings], t: np.ndarray, cfg: GraphConfig) -> list[tuple]:
    """The nodes (xy, height, raw, pixels, area) of frames from their refined crossings ``t`` [F,8]."""
    c = np.array([f.centre for f in fs])[:, None]  # np.array, not np.stack: less overhead
    xy = np.concatenate([c, c + t[..., None] * _BOARD_DIRS], axis=1)  # [F,9,2]
    inside = np.concatenate([c, c + np.maximum(t - cfg.edge_inset_m, 0.0)[..., None] * _BOARD_DIRS], axis=1)
    at = np.empty((len(fs), 9, 3))  # where nodes read their heights: inside, at the dough's top
    at[..., :2] = inside
    at[..., 2] = [[float(median(f.z, f.visible)) if f.visible.any() else 0.0] for f in fs]
    # nodes whose window holds no dough depth (under a pin) take the heights around them
    h = np.array([growing_window_median(f.z, f.visible, (f.camera.project(p)[0] - f.seg.offset)[:, ::-1],
                                        (cfg.depth_window_px, 8, 32)) for f, p in zip(fs, at)])
    height = np.where(np.isfinite(h), h, 0.0)
    nodes = np.empty((len(fs), 18, 3))  # the nodes and where they read, at their heights
    nodes[:, :9, :2], nodes[:, 9:, :2] = xy, inside
    nodes[:, :9, 2] = nodes[:, 9:, 2] = height
    out = []
    for f, p, xy_f, height_f in zip(fs, nodes, xy, height):
        # the depth at which the camera sees each node's surface point: at a grazing far side the
        # sensor depth changes by centimetres per pixel, so a window read there is only as good as its position
        uv, zc = f.camera.project(p)
        out.append((xy_f, height_f, zc[9:], uv[:9], abs(float(cv2.contourArea(f.board)))))
    return out


def _with_cameras(frames: list[tuple], cfg: GraphConfig) -> list:
    """``_crossings``, ``refine`` and ``_nodes`` of (rgb, depth, seg, camera) frames: the colour
    refinement of all their crossings at once, and the array work around it (one frame's eight
    lines are mostly call overhead)."""
    out = [_crossings(rgb, depth, seg, camera, cfg) for rgb, depth, seg, camera in frames]
    todo = [k for k, f in enumerate(out) if isinstance(f, _Crossings)]
    if todo:
        fs = [out[k] for k in todo]
        t = refine([f.rgb for f in fs], [f.camera for f in fs], np.array([f.seg.offset for f in fs]),
                   np.array([f.centre for f in fs]), _BOARD_DIRS, np.array([f.t for f in fs]),
                   np.array([f.z_edge for f in fs]), cfg.colour_band_px, cfg.line_step_px, cfg.min_contrast)
        for k, nodes in zip(todo, _nodes(fs, t, cfg)):
            out[k] = nodes
    return out


def _segment(rgb, depth, camera, cfg: GraphConfig, exclude_mask, occluders=None) -> tuple[Segmentation, str]:
    """Segmentation in the configured mode, and the mode; ``best``: by height with a camera and
    depth, else by colours learned from the frame (``occluders``: height mode only)."""
    mode = cfg.mode
    if mode == "best":
        mode = "height" if camera is not None and _has_depth(depth, cfg) else "auto"
    if mode == "height":
        if camera is None:
            raise InputError("GraphConfig", "mode", "'height' needs a calibrated camera (K, T_board_camera)")
        return segment_by_height(rgb, depth, camera, cfg, exclude_mask, occluders), mode
    return segment(rgb, replace(cfg, mode=mode), exclude_mask), mode


def _has_depth(depth: np.ndarray, cfg: GraphConfig) -> bool:
    s = max(1, int(np.sqrt(depth.size / 4096)))
    return valid_depth(depth[::s, ::s]).mean() >= cfg.min_depth_fraction


def _checked(rgb, depth, camera: Camera | None, source: str) -> tuple[np.ndarray, np.ndarray]:
    """The frame as uint8 rgb [H,W,3] and float32 depth [H,W]; a malformed one raises ``InputError``
    naming ``source``."""
    rgb = np.asarray(rgb)
    try:
        depth = np.asarray(depth, dtype=np.float32)
    except (TypeError, ValueError):
        raise InputError(source, "depth", "expected a float array of metres [H,W]") from None
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise InputError(source, "rgb", f"expected uint8 [H,W,3], got {rgb.dtype} {list(rgb.shape)}")
    if depth.shape != rgb.shape[:2]:
        raise InputError(source, "depth", f"shape {list(depth.shape)} does not match the image {list(rgb.shape[:2])}")
    if camera is not None and (camera.width, camera.height) != (rgb.shape[1], rgb.shape[0]):
        raise InputError(source, "camera", f"camera is {camera.width}x{camera.height} but the image is "
                         f"{rgb.shape[1]}x{rgb.shape[0]}")
    return rgb, depth


def _graphs(frames: list[tuple], cfg: GraphConfig, exclude_mask: np.ndarray | None) -> list[ObjectGraph]:
    """Object graphs of (rgb, depth, camera, source, occluders) frames: each checked and segmented in
    turn, then the camera frames' later stages together (``_with_cameras``)."""
    checked, segs, out = [], [], []
    for rgb, depth, camera, source, occluders in frames:
        rgb, depth = _checked(rgb, depth, camera, source)
        checked.append((rgb, depth, camera))
        segs.append(_segment(rgb, depth, camera, cfg, exclude_mask, _checked_occluders(occluders, rgb, source)))
        seg = segs[-1][0]
        if seg.reason is not None:
            out.append(seg.reason)
        elif camera is None:
            out.append(_orthographic(rgb, depth, seg, cfg))
        else:
            out.append(None)  # a camera frame: with the others below
    todo = [k for k, o in enumerate(out) if o is None]
    for k, o in zip(todo, _with_cameras([(*checked[k][:2], segs[k][0], checked[k][2]) for k in todo], cfg)):
        out[k] = o
    return [_graph(o, seg, mode) for o, (seg, mode) in zip(out, segs)]


def _checked_occluders(occluders, rgb: np.ndarray, source: str) -> np.ndarray | None:
    if occluders is None:
        return None
    occluders = np.asarray(occluders)
    if occluders.dtype != bool or occluders.shape != rgb.shape[:2]:
        raise InputError(source, "occluders", f"expected a bool mask {list(rgb.shape[:2])}, got "
                         f"{occluders.dtype} {list(occluders.shape)}")
    return occluders


def _graph(out, seg: Segmentation, mode: str) -> ObjectGraph:
    """The graph of a frame from its nodes (xy, height, raw, pixels, area), or why it has none."""
    if isinstance(out, str):
        return ObjectGraph.failed(out, seg.full_mask(), mode)
    xy, height, raw, pixels, area = out
    nodes = np.column_stack([xy, height])
    features = np.column_stack([nodes, raw])
    if not np.isfinite(features).all() or not np.isfinite(pixels).all():
        return ObjectGraph.failed("degenerate contour: non-finite node coordinates", seg.full_mask(), mode)
    return ObjectGraph(True, "", nodes, features, pixels, area, (float(pixels[0, 0]), float(pixels[0, 1])),
                       seg.full_mask(), mode)


def extract_object_graph(rgb: np.ndarray, depth: np.ndarray, camera: Camera | None = None,
                         cfg: GraphConfig = GraphConfig(), exclude_mask: np.ndarray | None = None,
                         source: str = "frame", occluders: np.ndarray | None = None) -> ObjectGraph:
    """The 9-node object graph of one RGB-D frame (rgb uint8 [H,W,3], depth float metres [H,W]).

    ``occluders`` (bool [H,W]) is where the pin and hands can be when their pose is known
    (``camera.capsule_mask``); None: anywhere (``segment_by_height``). A malformed frame raises
    ``InputError`` naming ``source`` (the file or frame it came from)."""
    return _graphs([(rgb, depth, camera, source, occluders)], cfg, exclude_mask)[0]


def batch_cameras(rgb, depth, cameras, occluders, source: str) -> list:
    """One camera per frame of a batch (a single camera is shared); refuses a batch whose colour,
    depth, camera and occluder counts differ."""
    B = len(rgb)
    cams = list(cameras) if isinstance(cameras, (list, tuple)) else [cameras] * B
    if len(cams) != B or len(depth) != B or (occluders is not None and len(occluders) != B):
        raise InputError(source, "batch", f"{B} colour images, {len(depth)} depth images, {len(cams)} cameras"
                         + ("" if occluders is None else f" and {len(occluders)} occluder masks")
                         + "; expected one of each per frame")
    return cams


def extract_object_graphs(rgb: np.ndarray, depth: np.ndarray, cameras: Camera | Sequence[Camera] | None = None,
                          cfg: GraphConfig = GraphConfig(), source: str = "frame",
                          occluders: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, list[ObjectGraph]]:
    """A batch of frames (rgb [B,H,W,3], depth [B,H,W]; ``occluders`` [B,H,W] or None) -> features
    [B,9,4], ok [B], the graphs (a malformed frame b raises ``InputError`` naming ``f"{source} {b}"``).
    The frames go through the pipeline together: the same graphs as ``extract_object_graph`` of
    each, at less cost."""
    B = len(rgb)
    cams = batch_cameras(rgb, depth, cameras, occluders, source)
    occ = [None] * B if occluders is None else occluders
    graphs = _graphs([(rgb[b], depth[b], cams[b], f"{source} {b}", occ[b]) for b in range(B)], cfg, None)
    features = np.stack([g.features for g in graphs]).astype(np.float32)
    ok = np.array([g.ok for g in graphs], bool)
    return features, ok, graphs

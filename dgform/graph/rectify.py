"""Depth handling and the board-plane view of the dough for a general (tilted) camera.

The four lines of the graph are at 0/45/90/135 deg in the BOARD plane. For a tilted camera the
dough's image outline mixes its top edge (far side) and its side faces (near side), so the image is
not a scaled view of the board. Every dough pixel is therefore deprojected with its own depth into
the board frame and its (x, y) marked on a board-plane grid: the footprint of the visible dough seen
from straight above, the same for a top-down and a tilted camera. Height above the board is kept
per cell for the node features.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dgform.camera import Camera
from dgform.graph.segment import largest_filled


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Sensors mark unknown depth as 0, NaN or inf (ZED: NaN/inf, 16-bit PNG: 0)."""
    return np.isfinite(depth) & (depth > 0)


def fill_nearby(values: np.ndarray, valid: np.ndarray, region: np.ndarray,
                radii=(2, 8, 32)) -> tuple[np.ndarray, np.ndarray]:
    """``values`` inside ``region`` with invalid entries filled from the mean of valid ones nearby.

    Returns (filled values, bool mask of entries that now hold a valid value). Growing windows
    fill large holes; entries with no valid value anywhere near stay invalid.
    """
    out = np.where(valid, values, 0.0).astype(np.float32, copy=False)
    have = valid.copy()
    todo = region & ~have
    for r in radii:
        if not todo.any():
            break
        k = (2 * r + 1, 2 * r + 1)
        # ``out`` is 0 wherever ``have`` is False, so its box sums are the sums of the valid values
        s = cv2.boxFilter(out, -1, k, normalize=False)
        c = cv2.boxFilter(have.view(np.uint8), cv2.CV_32F, k, normalize=False)
        new = todo & (c > 0.5)
        out = np.where(new, s / np.maximum(c, 1.0), out)  # c >= 1 wherever new (a masked divide is slower)
        have |= new
        todo &= ~new
    return out, have


def fill_depth(depth: np.ndarray, region: np.ndarray, source: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Depth inside ``region`` with holes filled from valid ``source`` depths nearby (``source``
    defaults to the region; pass the region without the pin so its pixels take the depth of the
    dough around them)."""
    return fill_nearby(depth, valid_depth(depth) & (region if source is None else source), region)


def _median(x: np.ndarray) -> float:
    """np.median of a small 1-D array without NaNs, minus its ~10 us of overhead (hot on small frames)."""
    s = np.sort(x)
    return float((s[(len(s) - 1) // 2] + s[len(s) // 2]) / 2)


def window_median(values: np.ndarray, valid: np.ndarray, rc: np.ndarray, half: int,
                  depth: bool = False) -> np.ndarray:
    """Median of ``values`` over valid pixels in a (2 half + 1)^2 window around each (row, col) in
    ``rc`` [L,2]; NaN where a window holds no valid pixel. ``depth``: pixels must also hold a valid
    depth (checked on the windows only, not on the whole image)."""
    H, W = values.shape
    d = np.arange(-half, half + 1)
    centre = np.rint(np.where(np.isfinite(rc), rc, -1e6)).astype(np.int64)
    r, c = centre[:, :1] + d, centre[:, 1:] + d  # [L,k] window rows and columns
    r_in, c_in = (r >= 0) & (r < H), (c >= 0) & (c < W)
    r, c = np.where(r_in, r, 0)[:, :, None], np.where(c_in, c, 0)[:, None, :]  # any pixel: read only where inside
    v = values[r, c].reshape(len(rc), -1)
    ok = (r_in[:, :, None] & c_in[:, None, :] & valid[r, c]).reshape(len(rc), -1)
    if depth:
        ok &= valid_depth(v)
    v = np.sort(np.where(ok, v, np.nan), axis=1)  # NaNs sort last
    n = ok.sum(axis=1)
    rows = np.arange(len(rc))
    lo, hi = v[rows, np.maximum(n - 1, 0) // 2], v[rows, np.minimum(n // 2, v.shape[1] - 1)]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)


def growing_window_median(values: np.ndarray, valid: np.ndarray, rc: np.ndarray,
                          halves: tuple[int, ...]) -> np.ndarray:
    """``window_median`` whose window grows through ``halves`` for points with no valid value in it
    yet: nodes in cells no point landed on (a pin hides the dough behind it from a tilted view) take
    the heights around them, and only the nodes' windows are read, not a filled copy of the grid."""
    out = window_median(values, valid, rc, halves[0])
    for half in halves[1:]:
        missing = np.isnan(out)
        if not missing.any():
            break
        out[missing] = window_median(values, valid, rc[missing], half)
    return out


@dataclass
class PlaneView:
    """The dough's footprint on a board-plane grid: cell (row i, col j) is board point
    (x0 + j * mpp, y0 + i * mpp)."""

    mask: np.ndarray
    """bool [Hg,Wg]."""
    height: np.ndarray
    """float32 [Hg,Wg] height above the board of a dough point in the cell (NaN: none)."""
    x0: float
    y0: float
    mpp: float

    def to_board(self, col_row: np.ndarray) -> np.ndarray:
        return np.asarray(col_row) * self.mpp + np.array([self.x0, self.y0])


def _deproject(camera: Camera, u: np.ndarray, v: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Camera.deproject in float32 on flat arrays (the hot path for large frames); rows x, y, z [3,n]."""
    K, T = camera.K, camera.T_board_camera.astype(np.float32)
    xc = (u - np.float32(K[0, 2])) * (d / np.float32(K[0, 0]))
    yc = (v - np.float32(K[1, 2])) * (d / np.float32(K[1, 1]))
    P = np.empty((3, len(d)), np.float32)
    for i in range(3):
        P[i] = T[i, 0] * xc + T[i, 1] * yc + T[i, 2] * d + T[i, 3]
    return P


def _sample_depth(depth: np.ndarray, region: np.ndarray, source: np.ndarray | None, v: np.ndarray,
                  u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth at the region pixels (v, u) and whether it is known; the hole filling (several passes
    over the whole window) runs only when some of these pixels lack a valid source depth."""
    d = depth[v, u]
    known = valid_depth(d) & (region if source is None else source)[v, u]
    if not known.all():
        filled, have = fill_depth(depth, region, source)
        d, known = filled[v, u], have[v, u]
    return d.astype(np.float32, copy=False), known


def _pixels(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of a bool mask's pixels in row-major order, like np.nonzero but several times
    faster on small masks."""
    pts = cv2.findNonZero(np.ascontiguousarray(mask).view(np.uint8))
    if pts is None:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pts = pts.reshape(-1, 2).astype(np.int64)
    return pts[:, 1], pts[:, 0]


def _neighbour_pairs(vs: np.ndarray, us: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (a, b) of the samples (vs, us) on a [h,w] grid that are next to each other along
    a row or a column."""
    w = shape[1] + 1  # an extra row and column without samples: no neighbour there
    index = np.full((shape[0] + 1) * w, -1, np.int64)
    i = np.arange(len(vs))
    flat = vs * w + us
    index[flat] = i
    b = np.concatenate([index[flat + 1], index[flat + w]])
    keep = b >= 0
    return np.concatenate([i, i])[keep], b[keep]


def board_points(region: np.ndarray, depth: np.ndarray, camera: Camera, offset: np.ndarray,
                 stride: int = 1, source: np.ndarray | None = None) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Board-frame points of the region's pixels, deprojected with hole-filled depth, or the ray's
    hit on the board plane z = 0 where no depth is known nearby.

    Samples every ``stride``-th row and column of the region plus, at full resolution, its outline
    pixels (so a coarse sampling of the interior never moves the outline). ``region`` and ``depth``
    are a window of the image whose top-left pixel is ``offset`` (u, v). Returns the points as rows
    x, y, z [3,n] and the point-index pairs (a, b) of strided samples that are neighbours on the pixel
    grid (kept for rasterising). Depth is taken from ``source`` pixels only.
    """
    sub = region[::stride, ::stride]
    vs, us = _pixels(sub)
    v, u = vs * stride, us * stride
    if stride > 1:
        edge = region & ~(cv2.erode(region.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
        ve, ue = _pixels(edge)
        v, u = np.concatenate([v, ve]), np.concatenate([u, ue])
    d, known = _sample_depth(depth, region, source, v, u)
    uf = (u + offset[0]).astype(np.float32)
    vf = (v + offset[1]).astype(np.float32)
    P = _deproject(camera, uf, vf, d)
    if not known.all():
        o, ray = camera.pixel_rays(np.stack([uf[~known], vf[~known]], axis=-1).astype(np.float64))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[:, 2] / ray[:, 2]
        P[:, ~known] = (o + np.where(t > 0, t, 0.0)[:, None] * ray).T
    return P, _neighbour_pairs(vs, us, sub.shape)


def _long_joins(pairs: tuple[np.ndarray, np.ndarray], gx: np.ndarray, gy: np.ndarray,
                min_len: float) -> tuple[np.ndarray, np.ndarray]:
    """The neighbour pairs (a, b) that lie more than ``min_len`` grid cells apart on the board plane."""
    a, b = pairs
    far = (gx[a] - gx[b]) ** 2 + (gy[a] - gy[b]) ** 2 > min_len * min_len
    return a[far], b[far]


def _rasterise_segments(mask: np.ndarray, gx: np.ndarray, gy: np.ndarray, a: np.ndarray, b: np.ndarray,
                        max_len: float) -> None:
    """Mark every cell of ``mask`` that the segments from points a to points b (grid coordinates
    gx, gy: column, row) pass over."""
    if not len(a):
        return
    ax, ay = gx[a], gy[a]
    dx, dy = gx[b] - ax, gy[b] - ay
    n = np.minimum(np.ceil(np.sqrt(dx * dx + dy * dy) / 0.5), 2 * max_len).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(a)), n)
    t = (np.arange(len(seg)) - (np.cumsum(n) - n)[seg]) / np.maximum(n[seg] - 1, 1)
    mask[np.rint(ay[seg] + t * dy[seg]).astype(np.int64), np.rint(ax[seg] + t * dx[seg]).astype(np.int64)] = 1


def plane_view(region: np.ndarray, depth: np.ndarray, camera: Camera, offset: np.ndarray,
               source: np.ndarray | None = None, mpp: float | None = None, min_mpp: float = 0.0,
               cell_per_pixel: float = 0.5, close_px: int = 1, pad: int = 4, max_gap_m: float = 0.05,
               max_extent_m: float = 0.6) -> PlaneView:
    """The dough's footprint on the board plane, on a grid of ``cell_per_pixel`` times the dough's
    pixel footprint (finer than the pixels, so where a pixel centre falls in a cell matters less).

    Neighbouring dough pixels are joined by segments in the board plane before rasterising, so the
    areas a tilted view sees at a grazing angle (pixels stretched far apart) or that a bump of the
    dough hides from it are filled, not left as bays in the outline. Joins longer than
    ``max_gap_m`` are clipped (they would only come from depth outliers).
    """
    footprint_m = None
    if mpp is None:
        # the dough's pixel footprint: lateral size of one pixel at the dough's median depth
        d = depth[region if source is None else source]
        d = d[valid_depth(d)][::7]  # a sample is plenty for a scale
        z = _median(d) if d.size else float(camera.T_board_camera[2, 3])
        footprint_m = z / camera.K[0, 0]
        mpp = max(cell_per_pixel * footprint_m, min_mpp)
    # sample every k-th pixel where the grid is much coarser than the pixels (large frames)
    stride = max(1, int(mpp / (cell_per_pixel * footprint_m))) if footprint_m else 1
    P, pairs = board_points(region, depth, camera, offset, stride, source)
    # depth outliers (flying pixels at edges, sensor glitches) must not stretch the grid: when the
    # points spread wider than a dough can, those implausibly far from the dough's median move to it
    # (inside the footprint, where they are harmless)
    lo, hi = P[:2].min(axis=1), P[:2].max(axis=1)
    if np.any(hi - lo > 2 * max_extent_m):
        centre = np.median(P[:2, ::7], axis=1)
        far = ((P[:2] - centre[:, None]) ** 2).sum(axis=0) > max_extent_m ** 2
        P[:2, far] = centre[:, None]
        P[2, far] = np.nan
        lo = P[:2].min(axis=1)
    x0 = float(lo[0]) - pad * mpp
    y0 = float(lo[1]) - pad * mpp
    gx, gy = (P[0] - x0) / mpp, (P[1] - y0) / mpp
    Hg, Wg = int(np.ceil(gy.max())) + pad + 1, int(np.ceil(gx.max())) + pad + 1
    # joins short enough for the closing below need no drawing
    mask = np.zeros((Hg, Wg), np.uint8)
    _rasterise_segments(mask, gx, gy, *_long_joins(pairs, gx, gy, 2 * close_px + 0.5), max_gap_m / mpp)
    ci, cj = np.rint(gy).astype(np.int64), np.rint(gx).astype(np.int64)
    mask[ci, cj] = 1
    height = np.full((Hg, Wg), np.nan, np.float32)
    height[ci, cj] = P[2]
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1, 2 * close_px + 1))
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    # the outline lies half a pixel beyond the outermost dough pixel centres
    grow = int(round(0.5 * footprint_m / mpp)) if footprint_m else 0
    if grow > 0:
        mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1)))
    return PlaneView(mask > 0, height, x0, y0, float(mpp))


def footprint(mask: np.ndarray) -> np.ndarray:
    """The rectified dough region: its largest component with holes filled (pixels the tilted view
    stretched apart, occluded spots), opened so single stray points leave no spurs."""
    solid = largest_filled(mask).view(np.uint8)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    opened = cv2.morphologyEx(solid, cv2.MORPH_OPEN, k)
    if np.array_equal(opened, solid):  # the usual case: no spurs, so nothing to pick or fill again
        return solid.view(bool)
    return largest_filled(opened)

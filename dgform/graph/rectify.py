"""Depth helpers of the graph abstraction: which depths are valid, and reads of a value map
(heights, depths, colours): under a mask, and robust ones around a few points, without filling a
copy of the whole map."""

from __future__ import annotations

from typing import Sequence

import numpy as np


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Sensors mark unknown depth as 0, NaN or inf (ZED: NaN/inf, 16-bit PNG: 0)."""
    return np.isfinite(depth) & (depth > 0)


def masked(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``img[mask]`` of an [H,W] or [H,W,C] image and an [H,W] mask, row by row (a flat take where
    the image is contiguous: several times faster than boolean indexing of an image's channels)."""
    if not img.flags.c_contiguous:
        return img[mask]
    return img.reshape((mask.size,) + img.shape[2:])[np.flatnonzero(mask)]


def median(values: np.ndarray, mask: np.ndarray):
    """``np.median(values[mask])`` of a float map without NaN under the mask (the same value: the
    mean of the middle two in the map's precision), from one partition."""
    v = masked(values, mask)
    n = len(v)
    v = np.partition(v, [(n - 1) // 2, n // 2])
    return (v[(n - 1) // 2] + v[n // 2]) / 2


def window_medians(maps: Sequence[np.ndarray], valid: np.ndarray, rc: np.ndarray, half: int,
                   depth: Sequence[bool] = ()) -> np.ndarray:
    """Median of each map [H,W] over valid pixels in a (2 half + 1)^2 window around each (row, col)
    in ``rc`` [L,2]: [M,L], NaN where a window holds no valid pixel. The windows are found once for
    all maps. ``depth[m]``: map m's pixels must also hold a valid depth (checked on the windows
    only, not on the whole image)."""
    H, W = valid.shape
    d = np.arange(-half, half + 1)
    centre = np.rint(np.where(np.isfinite(rc), rc, -1e6)).astype(np.int64)
    r, c = centre[:, :1] + d, centre[:, 1:] + d  # [L,k] window rows and columns
    r_in, c_in = (r >= 0) & (r < H), (c >= 0) & (c < W)
    r, c = np.where(r_in, r, 0), np.where(c_in, c, 0)  # any pixel: read only where inside
    flat = ((r * W)[:, :, None] + c[:, None, :]).reshape(len(rc), -1)  # [L,k*k] pixels, row by row
    inside = _at(valid, flat)
    if not (r_in.all() and c_in.all()):
        inside &= (r_in[:, :, None] & c_in[:, None, :]).reshape(len(rc), -1)
    v = [_at(m, flat) for m in maps]
    ok = [inside & valid_depth(vm) if m < len(depth) and depth[m] else inside for m, vm in enumerate(v)]
    v, ok = (v[0], ok[0]) if len(maps) == 1 else (np.concatenate(v), np.concatenate(ok))  # [M*L,k*k]
    v = np.sort(np.where(ok, v, np.nan), axis=1)  # NaNs sort last
    n = (ok.astype(np.float32) @ np.ones(v.shape[1], np.float32)).astype(np.int64)  # counts: faster than a bool sum
    rows = np.arange(len(v))
    lo, hi = v[rows, np.maximum(n - 1, 0) // 2], v[rows, np.minimum(n // 2, v.shape[1] - 1)]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan).reshape(len(maps), len(rc))


def _at(a: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """``a`` [H,W] at flat pixel indices (a flat take is several times faster than 2-D indexing;
    a window of a larger image is not contiguous and is read in 2-D)."""
    if a.flags.c_contiguous:
        return a.reshape(-1)[flat]
    return a[np.divmod(flat, a.shape[1])]


def window_median(values: np.ndarray, valid: np.ndarray, rc: np.ndarray, half: int,
                  depth: bool = False) -> np.ndarray:
    """``window_medians`` of one map: [L]."""
    return window_medians((values,), valid, rc, half, (depth,))[0]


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

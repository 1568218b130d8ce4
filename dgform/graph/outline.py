"""The dough's outline on the board plane from any calibrated camera, to sub-pixel accuracy.

The image outline of a slab mixes edges: where the camera looks down past the dough (its far
side, and every side from straight above) the outline is the top edge, at the top's height; where
it sees a wall (the near side of a tilted view) the outline is the wall's foot, on the board; in
between the ray grazes the wall. Each outline pixel's ray is therefore cut with the board (z = 0)
and with the local top height read from the depth just inside, and of the stretch between the two
the point nearest the dough seen just inside (deprojected with its own depth) is the footprint's.
The footprint is then a polygon in the board plane: the centre is its centroid, the crossings are
exact ray-segment intersections, and each crossing is moved onto the visible edge by colour
unmixing along the line's image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dgform.core.camera import Camera
from dgform.graph import contour
from dgform.graph.rectify import window_medians


@dataclass
class Outline:
    board: np.ndarray
    """[n,2] footprint polygon (board x, y)."""
    z: np.ndarray
    """[n] height of the plane each vertex was taken on (0: the board, else the top)."""
    image: np.ndarray
    """[n,2] the vertices' (u, v) in the image."""


def image_outline(region: np.ndarray) -> np.ndarray | None:
    """Outer contour of a mask, [n,2] (u, v) window coordinates moved half a pixel outwards (the
    edge lies between the last dough pixel centre and the first board one)."""
    cs, _ = cv2.findContours(region.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return None
    c = max(cs, key=len).reshape(-1, 2).astype(np.float64)
    if len(c) < 8:
        return None
    normal = (_cyclic(c, 2) - _cyclic(c, -2))[:, ::-1] * (1.0, -1.0)  # the tangent turned a quarter
    normal /= np.maximum(_norm(normal), 1e-9)
    if (normal * (c - c.sum(axis=0) / len(c))).sum() < 0:  # outwards: away from the mean
        normal = -normal
    return c + 0.5 * normal


def _cyclic(p: np.ndarray, k: int) -> np.ndarray:
    """``p[(i + k) % n]`` for every row i: ``np.roll(p, -k, axis=0)`` without its overhead."""
    return np.concatenate([p[k:], p[:k]])


def _norm(v: np.ndarray) -> np.ndarray:
    """Lengths [...,1] of vectors v [...,2], as ``np.linalg.norm(v, axis=-1, keepdims=True)``
    computes them (without its overhead)."""
    return np.sqrt((v * v).sum(axis=-1, keepdims=True))


def _plane_hits(rays: tuple[np.ndarray, np.ndarray], z) -> np.ndarray:
    """Board (x, y) where ``rays`` (origins, directions [n,3]) meet the planes at heights ``z`` [n]."""
    o, d = rays
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - o[:, 2]) / d[:, 2]
    return o[:, :2] + t[:, None] * d[:, :2]


def polygon_centroid(p: np.ndarray) -> np.ndarray | None:
    x, y = p[:, 0], p[:, 1]
    pn = _cyclic(p, 1)
    xn, yn = pn[:, 0], pn[:, 1]
    cross = x * yn - xn * y
    a = cross.sum() / 2
    if abs(a) < 1e-12:
        return None
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * a)


def board_outline(region: np.ndarray, height: np.ndarray | None, depth: np.ndarray, visible: np.ndarray,
                  camera: Camera, offset: np.ndarray, inset_px: float = 1.5, window_px: int = 2) -> Outline | None:
    """The footprint polygon of an image region (window at ``offset``), from its image outline and
    the heights (``height`` [h,w], board frame; None: no depth, every vertex on the board)."""
    local = image_outline(region)
    if local is None:
        return None
    uv = local + offset
    rays = camera.pixel_rays(uv)
    on_board = _plane_hits(rays, 0.0)
    if height is None:
        return Outline(on_board, np.zeros(len(uv)), uv)
    # the local top height, read a few pixels inside the outline (sparse along it: heights vary slowly)
    k = max(1, len(local) // 256)
    inward = local.sum(axis=0) / len(local) - local[::k]  # towards the mean
    inward /= np.maximum(_norm(inward), 1e-9)
    probe = local[::k] + inset_px * inward
    h, d = window_medians((height, depth), visible, probe[:, ::-1], window_px, depth=(False, True))
    idx = np.arange(0, len(local), k)
    ok = np.isfinite(h) & (h > 0) & np.isfinite(d)
    if not ok.any():
        return Outline(on_board, np.zeros(len(uv)), uv)
    # the dough seen just inside, where it is (deprojected with its own depth)
    seen = camera.deproject(probe[ok] + offset, d[ok])[:, :2]
    known = _closed_interp(len(local), idx[ok], np.column_stack([h[ok], seen]))
    top, seen = known[:, 0], known[:, 1:]
    on_top = _plane_hits(rays, top)
    if not np.isfinite(on_top).all():
        return Outline(on_board, np.zeros(len(uv)), uv)
    # of the ray's stretch between the two planes, the point nearest (in the board plane) to the dough
    # seen just inside: the top end at a top edge, the board end at a wall's foot, the grazing point
    # where the ray runs along the outline (a wall's limb), and where a bulge hides the foot the point
    # under the bulge
    seg = on_top - on_board
    tau = _nearest_on(on_board, seg, seen)
    return Outline(on_board + tau[:, None] * seg, tau * top, uv)


def _closed_interp(n: int, at: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Values [m,C] known at increasing vertex indices ``at`` [m] of a closed outline of n vertices,
    linearly interpolated to every vertex [n,C]: ``np.interp(np.arange(n), at, values[:, j],
    period=n)`` for all columns at once, in its arithmetic (bit for bit, for finite values)."""
    if len(at) == n:  # known at every vertex: np.interp returns the values there
        return values.astype(np.float64)
    xp = np.concatenate([at[-1:] - n, at, at[:1] + n]).astype(np.float64)
    fp = np.concatenate([values[-1:], values, values[:1]]).astype(np.float64)
    x = np.arange(n, dtype=np.float64)
    j = np.searchsorted(xp, x, side="right") - 1  # xp[j] <= x < xp[j + 1]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])[:, None]
    out = slope * (x - xp[j])[:, None] + fp[j]
    hit = x == xp[j]
    out[hit] = fp[j[hit]]
    return out


def _nearest_on(start: np.ndarray, seg: np.ndarray, p) -> np.ndarray:
    """Fraction along each segment (start, start + seg) of its point nearest ``p``."""
    return np.clip(((p - start) * seg).sum(axis=1) / np.maximum((seg * seg).sum(axis=1), 1e-18), 0.0, 1.0)


def ray_crossings(poly: np.ndarray, centre: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outermost crossing of each half-line (unit ``dirs`` [L,2] from ``centre``) with the closed
    polygon [n,2]: distance t [L] (NaN: none) and the crossed edge's index and fraction [L,2]."""
    a = poly - centre
    e = _cyclic(poly, 1) - poly
    denom = dirs[:, None, 0] * e[None, :, 1] - dirs[:, None, 1] * e[None, :, 0]  # [L,n]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[None, :, 0] * e[None, :, 1] - a[None, :, 1] * e[None, :, 0]) / denom
        s = (a[None, :, 0] * dirs[:, None, 1] - a[None, :, 1] * dirs[:, None, 0]) / denom
    hit = (s >= 0) & (s < 1) & (t > 0) & np.isfinite(t)
    t = np.where(hit, t, -np.inf)
    i = np.argmax(t, axis=1)
    rows = np.arange(len(dirs))
    best = t[rows, i]
    return np.where(np.isfinite(best), best, np.nan), np.column_stack([i, s[rows, i]])


def refine(rgbs: list[np.ndarray], cameras: list[Camera], offsets: np.ndarray, centres: np.ndarray,
           dirs: np.ndarray, t: np.ndarray, z: np.ndarray, band: float, step: float, min_contrast: float,
           rounds: int = 2, max_shift_px: float = 1.5) -> np.ndarray:
    """Crossings ``t`` moved onto the colour edge: each board half-line, in its plane z, is a line
    in the image; along it the colours are unmixed around the crossing (``contour.unmix``) and the
    sub-pixel shift is carried back to the board at the line's local pixel scale. The outline is
    already within a pixel of the edge: a colour edge further than ``max_shift_px`` away is another
    one (shading on the dough, a mark on the board), and the crossing stays.

    F frames at once (their window images, cameras and window ``offsets`` [F,2]; ``centres`` [F,2],
    ``t`` and ``z`` [F,L]): only the projections and the image reads are per frame, the rest is one
    array computation over all F L lines (for a frame's eight lines alone it is mostly call overhead).
    """
    eps = 1e-3
    F, L = t.shape
    offs = contour.colour_offsets(band, step)
    t0, moved, zero = t, np.zeros((F, L)), np.zeros(F * L)
    ends = np.empty((F, 2 * L, 3))  # each line's two points eps either side of its crossing, in its plane
    ends[:, :L, 2] = ends[:, L:, 2] = z
    for _ in range(rounds):
        ends[:, :L, :2] = centres[:, None] + (t - eps)[..., None] * dirs
        ends[:, L:, :2] = centres[:, None] + (t + eps)[..., None] * dirs
        uv = np.array([camera.project(e)[0] for camera, e in zip(cameras, ends)])
        a, b = uv[:, :L], uv[:, L:]
        ab = b - a
        length = _norm(ab)
        px_per_m = length[..., 0] / (2 * eps)
        img_dir = ab / np.maximum(length, 1e-12)
        x, y = contour.line_points(0.5 * (a + b) - offsets[:, None], img_dir, zero.reshape(F, L), offs)
        col = np.concatenate([contour.sample(rgb, xf, yf) for rgb, xf, yf in zip(rgbs, x, y)])
        shift = contour.unmix(col, offs, zero, min_contrast).reshape(F, L)
        moved = moved + shift
        t = t + shift / np.maximum(px_per_m, 1e-9)
    return np.where(np.abs(moved) <= max_shift_px, t, t0)

"""Segmentation by geometry: with a calibrated camera and metric depth the dough is what stands
above the board plane, and the pin and hands are what stand above the dough's top, whatever their
colours. Colour only moves the outline onto the visible edge (a per-frame two-colour model learned
from the pixels geometry already labelled), because depth at an outline is the least reliable.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from dgform.core.camera import Camera
from dgform.graph.config import GraphConfig
from dgform.graph.contour import median_colour
from dgform.graph.rectify import masked
from dgform.graph.segment import (
    Segmentation,
    box_around,
    bridged,
    disc,
    dough_region,
    largest_filled,
    outline_check,
    touches,
)


@dataclass(frozen=True)
class _Rays:
    """The board-frame rays through a grid of pixels (the image's pixels (offset_v + stride i,
    offset_u + stride j)), per unit depth: z is linear in depth along each ray, with separable terms."""

    u: np.ndarray
    """[1,w] normalised image x of the columns."""
    v: np.ndarray
    """[h,1] normalised image y of the rows."""
    z: np.ndarray
    """[h,w] float32 board z of each ray per unit depth."""
    xy_reach: np.ndarray
    """[2] largest |board x|, |board y| of a ray per unit depth (at a corner: they are affine)."""


def _rays(camera: Camera, offset, stride: int, shape: tuple[int, int]) -> _Rays:
    """The rays of a depth window; those of the whole image (the coarse pass) are the same for
    every frame of a camera and are kept (a task's cameras stay put for an episode)."""
    K, T = camera.K, camera.T_board_camera
    if tuple(offset) == (0, 0):
        return _image_rays(K.tobytes(), T.tobytes(), stride, shape)
    return _ray_grid(K, T, offset, stride, shape)


@functools.lru_cache(maxsize=128)
def _image_rays(K: bytes, T: bytes, stride: int, shape: tuple[int, int]) -> _Rays:
    rays = _ray_grid(np.frombuffer(K).reshape(3, 3), np.frombuffer(T).reshape(4, 4), (0, 0), stride, shape)
    for a in (rays.u, rays.v, rays.z, rays.xy_reach):  # shared by every later frame
        a.flags.writeable = False
    return rays


def _ray_grid(K: np.ndarray, T: np.ndarray, offset, stride: int, shape: tuple[int, int]) -> _Rays:
    h, w = shape
    u = ((offset[0] + stride * np.arange(w) - K[0, 2]) / K[0, 0])[None, :]
    v = ((offset[1] + stride * np.arange(h) - K[1, 2]) / K[1, 1])[:, None]
    z = (T[2, 0] * u + (T[2, 1] * v + T[2, 2])).astype(np.float32)
    corners = np.array([[uc, vc, 1.0] for uc in _ends(u[0]) for vc in _ends(v[:, 0])]).reshape(-1, 3)
    return _Rays(u, v, z, np.abs(corners @ T[:2, :3].T).max(axis=0, initial=0.0))


def _ends(a: np.ndarray) -> np.ndarray:
    """First and last entries (none of an empty array)."""
    return a[[0, -1]] if a.size else a


def heights(depth: np.ndarray, camera: Camera, offset=(0, 0), stride: int = 1) -> np.ndarray:
    """Board-frame height z of every pixel of a depth window (NaN where depth is unknown).

    ``depth`` holds the image's pixels (offset_v + stride i, offset_u + stride j): one multiply-add
    per pixel along its ray.
    """
    with np.errstate(invalid="ignore"):
        z = _rays(camera, offset, stride, depth.shape).z * depth + np.float32(camera.T_board_camera[2, 3])
        known = (depth > 0) & np.isfinite(depth)
    if not known.all():
        z[~known] = np.nan
    return z


def board_xy_far(depth: np.ndarray, camera: Camera, offset, stride: int, limit: float) -> np.ndarray | None:
    """Pixels whose board point lies more than ``limit`` from the board origin in x or y (the room
    beyond the table can stand above the board plane too, but holds no dough); None when no pixel's
    can (the usual view of the board alone: checked from the corner rays and the depth range)."""
    if not depth.size:
        return None
    T = camera.T_board_camera
    rays = _rays(camera, offset, stride, depth.shape)
    reach = max(np.fmax.reduce(depth, axis=None, initial=-np.inf),  # NaN depth: no board point
                -np.fmin.reduce(depth, axis=None, initial=np.inf))
    if np.all(rays.xy_reach * reach + np.abs(T[:2, 3]) < limit * (1 - 1e-6)):  # margin: rounding
        return None
    u, v = rays.u, rays.v
    with np.errstate(invalid="ignore"):
        x = (T[0, 0] * u + T[0, 1] * v + T[0, 2]) * depth + T[0, 3]
        y = (T[1, 0] * u + T[1, 1] * v + T[1, 2]) * depth + T[1, 3]
        return (np.abs(x) > limit) | (np.abs(y) > limit)


def dough_top(z: np.ndarray, cfg: GraphConfig) -> float | None:
    """Height of the dough's top face: the most common height in the largest region above the
    board (the top outnumbers the sides, a pin lying on it and the hands; a pin held clear of the
    dough is a region of its own); None when nothing stands above the board."""
    above = (z > cfg.height_min_m) & (z < cfg.height_max_m)  # NaN (unknown) compares False
    if np.count_nonzero(above) < cfg.min_area_px:
        return None
    above = z[largest_filled(above) & above]
    bins = np.bincount((above / cfg.height_bin_m).astype(np.int64))
    return float((np.argmax(bins) + 0.5) * cfg.height_bin_m)


def support_height(z: np.ndarray, occluders: np.ndarray, cfg: GraphConfig) -> float | None:
    """Height of the dough the pin (or a hand) lies on: the lower quartile of the dough heights in a
    ring just outside where it can be (a pin lies on the part it has rolled, beside the part it has
    not); None when no dough borders it. The dough's top does not tell it: the part the pin has not
    rolled can stand 10 cm higher, and a pin lying on a domed dough has a flatter top than the dough."""
    ring = (cv2.dilate(occluders.view(np.uint8), disc(cfg.support_ring_px)) > 0) & ~occluders
    h = z[ring]
    h = h[(h > cfg.height_min_m) & (h < cfg.height_max_m)]  # NaN (unknown) compares False
    return float(np.percentile(h, 25)) if h.size >= cfg.min_area_px else None


def _masks(z: np.ndarray, far: np.ndarray | None, top: float, cfg: GraphConfig,
           occluders: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(dough candidates, raised) of a height window (``far``: pixels out of the board's reach, None
    for none; ``occluders``: where the pin or a hand can be, None for anywhere: what stands high
    elsewhere is dough); unknown depth next to dough counts as dough. Raised is what stands
    ``above_top_m`` over the dough's top, or, within ``occluders``, over the dough they lie on."""
    if occluders is None:
        raised = z > top + cfg.above_top_m  # NaN (unknown) compares False
    else:
        base = support_height(z, occluders, cfg)
        raised = occluders & (z > (top if base is None else base) + cfg.above_top_m)
    dough = (z > cfg.height_min_m) & ~raised
    if far is not None:
        raised &= ~far
        dough &= ~far
    unknown = np.isnan(z)
    if unknown.any():
        dough |= unknown & (cv2.dilate(dough.view(np.uint8), disc(1)) > 0)
    return dough, raised


def colour_edge(rgb: np.ndarray, region: np.ndarray, excluded: np.ndarray, cfg: GraphConfig) -> np.ndarray:
    """The region's edge moved onto the colour edge: within ``cfg.colour_band_px`` of the outline a
    pixel is dough when its colour is nearer the dough's just inside than the board's just outside
    (linear unmixing). Depth is least reliable at an outline (mixed pixels, and the foot of a wall
    a tilted camera sees stands less than ``height_min_m`` above the board); colour is not."""
    band = int(np.ceil(cfg.colour_band_px))
    box = box_around(region, 2 * band)  # the rings and the band lie within 2 band of the region
    if box is None:
        return region
    inner, excluded = region[box], excluded[box]
    r8 = np.ascontiguousarray(inner).view(np.uint8)
    grown = cv2.dilate(r8, disc(band)) > 0
    core = cv2.erode(r8, disc(band)) > 0
    ring_in = inner & ~core & ~excluded
    ring_out = (cv2.dilate(r8, disc(2 * band)) > 0) & ~grown & ~excluded
    if np.count_nonzero(ring_in) < cfg.min_area_px or np.count_nonzero(ring_out) < cfg.min_area_px:
        return region
    rgb = np.ascontiguousarray(rgb[box])
    c_in = median_colour(rgb, ring_in).astype(np.float32)
    c_out = median_colour(rgb, ring_out).astype(np.float32)
    diff = c_in - c_out
    contrast2 = float(diff @ diff)
    if contrast2 < cfg.min_contrast ** 2:
        return region
    band_px = grown & ~core & ~excluded
    alpha = ((masked(rgb, band_px).astype(np.float32) - c_out) @ diff) / contrast2
    out = region.copy()
    out[box][band_px] = alpha > 0.5
    return largest_filled(out)


def segment_by_height(rgb: np.ndarray, depth: np.ndarray, camera: Camera, cfg: GraphConfig,
                      exclude_mask: np.ndarray | None = None, occluders: np.ndarray | None = None) -> Segmentation:
    """The dough region from the height map (coarse pass on every k-th pixel, then full resolution
    in a box around the dough), or the reason there is none.

    ``occluders`` (bool [H,W], None for anywhere) is where the pin and hands can be in the image,
    where their pose is known (the manipulator nodes): only there does what stands more than
    ``cfg.above_top_m`` above the dough's top count as them. Elsewhere it is dough: a part the pin
    has not rolled yet stands 10 cm above the part it has."""
    shape = depth.shape
    H, W = shape
    full = (slice(0, H), slice(0, W))
    s = max(1, int(np.ceil(np.sqrt(H * W / cfg.coarse_pixels))))
    zc = heights(depth[::s, ::s], camera, (0, 0), s)
    far_c = board_xy_far(depth[::s, ::s], camera, (0, 0), s, cfg.board_reach_m)
    top = dough_top(zc if far_c is None else np.where(far_c, np.nan, zc), cfg)
    if top is None:
        return Segmentation(np.zeros(shape, bool), np.zeros(shape, bool),
                            f"no region above the board plane (fewer than {cfg.min_area_px} pixels stand "
                            f"{cfg.height_min_m * 1e3:.0f}-{cfg.height_max_m * 1e3:.0f} mm above it)", full, shape)
    window, z, far = full, None, None
    if s == 1:
        z, far = zc, far_c
    else:
        dough_c, raised_c = _masks(zc, far_c, top, cfg, None if occluders is None else occluders[::s, ::s])
        region_c = largest_filled(bridged(dough_c, raised_c, 1))
        if region_c.any():
            rows, cols = np.flatnonzero(region_c.any(axis=1)), np.flatnonzero(region_c.any(axis=0))
            m = cfg.coarse_margin_px
            window = (slice(max(rows[0] * s - m, 0), min((rows[-1] + 1) * s + m, H)),
                      slice(max(cols[0] * s - m, 0), min((cols[-1] + 1) * s + m, W)))
    seg = _segment_window(rgb, depth, camera, cfg, exclude_mask, window, shape, top, z,
                          far if s == 1 else _far_in(far_c, s, window), occluders)
    if window != full and touches(seg.dough, window, shape)[1]:
        seg = _segment_window(rgb, depth, camera, cfg, exclude_mask, full, shape, top, None, _far_in(far_c, s, full),
                              occluders)
    return seg


def _far_in(far_c: np.ndarray, s: int, window: tuple[slice, slice]) -> np.ndarray | None:
    """The coarse far-away mask at full resolution in ``window`` (None when there is none: the
    usual case, the whole view within reach of the board)."""
    if far_c is None or not far_c.any():
        return None
    rows = np.arange(window[0].start, window[0].stop) // s
    cols = np.arange(window[1].start, window[1].stop) // s
    return far_c[np.minimum(rows, far_c.shape[0] - 1)][:, np.minimum(cols, far_c.shape[1] - 1)]


def _segment_window(rgb, depth, camera, cfg, exclude_mask, window, shape, top, z=None, far=None,
                    occluders=None) -> Segmentation:
    """Full-resolution segmentation in ``window`` (``z``: the window's heights when the coarse pass
    has them at full resolution; ``far``: pixels out of the board's reach, None for none)."""
    if z is None:
        z = heights(depth[window], camera, (window[1].start, window[0].start))
    dough, excluded = _masks(z, far, top, cfg, None if occluders is None else occluders[window])
    region, dough, excluded = dough_region(dough, excluded, exclude_mask, window, cfg)
    area = int(np.count_nonzero(region & dough))
    if area < cfg.min_area_px:
        return Segmentation(region, excluded, f"no dough above the board plane (largest region standing "
                            f"above it {area} px < {cfg.min_area_px} px)", window, shape)
    region = colour_edge(np.ascontiguousarray(rgb[window]), region, excluded if far is None else excluded | far, cfg)
    reason = outline_check(region, excluded, window, shape, cfg, "the region above the board plane",
                           None if occluders is None else cfg.max_occluded_fraction_posed)
    return Segmentation(region, excluded, reason, window, shape, z)

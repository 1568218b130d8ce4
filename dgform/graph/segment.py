"""Dough segmentation by colour: threshold, clean-up, the largest component, holes filled.

The same code runs on simulator renders and on real ZED frames; it works on uint8 RGB images only.
Pin and hand pixels (pin colour or a caller's mask) are "excluded": they are never dough, but where
they lie on the dough they are counted as dough so the outline, not the occluder, defines the shape.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from dgform.core.errors import InputError
from dgform.graph.config import GraphConfig


@dataclass
class Segmentation:
    dough: np.ndarray
    """bool [h,w] within ``window``: the dough region (largest component, holes and enclosed
    occluders filled)."""
    excluded: np.ndarray
    """bool [h,w] within ``window``: pin-coloured pixels and the caller's exclude mask."""
    reason: str | None
    """Why no usable dough region was found, or None."""
    window: tuple[slice, slice]
    """The image rows and columns analysed (the whole image, or a box around the dough in large
    images, found on a downscaled copy first)."""
    shape: tuple[int, int]
    """Full image size (H, W)."""
    height: np.ndarray | None = None
    """float32 [h,w] within ``window``: board-frame height of each pixel (NaN: unknown), when the
    segmentation measured it."""

    @property
    def offset(self) -> np.ndarray:
        """(u, v) of the window's top-left pixel."""
        return np.array([self.window[1].start, self.window[0].start], float)

    def full_mask(self) -> np.ndarray:
        m = np.zeros(self.shape, bool)
        m[self.window] = self.dough
        return m


@functools.cache
def disc(radius: int) -> np.ndarray:
    """A disc-shaped structuring element (made once per radius: a frame uses several)."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    k.flags.writeable = False
    return k


def _hsv_box(hsv: np.ndarray, lo, hi) -> np.ndarray:
    return cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8)) > 0


def background_colours(lab: np.ndarray, cfg: GraphConfig) -> np.ndarray:
    """Lab colours of the board (and table) learned from the image border, [k,3]."""
    border = np.concatenate([lab[0], lab[-1], lab[1:-1, 0], lab[1:-1, -1]]).astype(np.float32)
    k = min(cfg.auto_clusters, len(border))
    cv2.setRNGSeed(0)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
    _, labels, centres = cv2.kmeans(border, k, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
    support = np.bincount(labels.ravel(), minlength=k) / len(border)
    return centres[support >= cfg.auto_min_support]


@dataclass(frozen=True)
class Background:
    """Auto mode's background, learned from one frame: its Lab colours [k,3], and which of that
    frame's pixels are far from all of them (the frame's dough candidates, kept so that segmenting
    the same frame does not compute them again)."""
    colours: np.ndarray
    far: np.ndarray


def learn_background(rgb: np.ndarray, cfg: GraphConfig) -> Background:
    """Auto mode: Lab background colours from the image border, then, while the candidate "dough"
    still fills much of the frame (the board seen inside a table border), its colour too."""
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB)
    bg = background_colours(lab, cfg)
    far = _far_from(lab, bg, cfg)
    for _ in range(cfg.auto_rounds):
        region = largest_filled(far)
        if region.mean() <= cfg.auto_max_fraction:
            break
        colour = _channel_medians(lab, region & far)[None]
        bg = np.vstack([bg, colour])
        far = _far_from(lab, colour, cfg, far)
    return Background(bg, far)


def _channel_medians(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``np.median(image[mask], axis=0)`` of a uint8 image as float32, from each channel's histogram
    (sorting the masked pixels costs three times more)."""
    n = int(np.count_nonzero(mask))
    out = np.empty(image.shape[2], np.float32)
    for c in range(image.shape[2]):
        cum = np.cumsum(cv2.calcHist([image], [c], mask.view(np.uint8), [256], [0, 256]).ravel())
        lo, hi = np.searchsorted(cum, [(n - 1) // 2, n // 2], side="right")
        out[c] = (lo + hi) / 2.0
    return out


def _far_from(lab: np.ndarray, colours: np.ndarray, cfg: GraphConfig, far: np.ndarray | None = None) -> np.ndarray:
    """Pixels of a uint8 Lab image farther than ``auto_min_distance`` from every colour [k,3] (and,
    given ``far``, also far in it). A channel holds 256 levels, so each colour's squared differences
    are a 256-entry table per channel (``cv2.LUT``): the float32 values of subtracting per pixel,
    without the per-pixel arithmetic."""
    far = np.ones(lab.shape[:2], bool) if far is None else far.copy()
    levels = np.arange(256, dtype=np.float32)[:, None]
    for colour in np.asarray(colours, np.float32):
        squares = cv2.LUT(lab, ((levels - colour) ** 2).reshape(256, 1, 3))
        d2 = squares[..., 0] + squares[..., 1]
        d2 += squares[..., 2]
        far &= d2 > cfg.auto_min_distance ** 2
    return far


def dough_candidates(rgb: np.ndarray, cfg: GraphConfig, background: Background | None = None,
                     far: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Raw per-pixel dough and pin masks from colour alone. Auto mode: ``background`` from
    ``learn_background`` of the whole frame (learned from ``rgb`` itself when None); ``far``: its
    candidates where ``rgb`` is (part of) the frame it was learned from."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    pin = _hsv_box(hsv, cfg.pin_hsv_lo, cfg.pin_hsv_hi)
    if cfg.mode == "hsv":
        dough = _hsv_box(hsv, cfg.dough_hsv_lo, cfg.dough_hsv_hi)
    elif cfg.mode == "auto":
        if far is not None:
            dough = far
        elif background is None:
            dough = learn_background(rgb, cfg).far
        else:
            dough = _far_from(cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB), background.colours, cfg)
    else:
        raise InputError("GraphConfig", "mode", f"colour segmentation needs auto or hsv, got {cfg.mode!r}")
    return dough & ~pin, pin


def box_around(mask: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    """The box around a mask's pixels grown by ``margin`` on each side (within the mask), None when
    it has none: an operation that reaches no farther than ``margin`` from them is the same there as
    on the whole mask, at a fraction of the cost."""
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(mask).view(np.uint8))
    if w == 0:
        return None
    H, W = mask.shape
    return (slice(max(y - margin, 0), min(y + h + margin, H)), slice(max(x - margin, 0), min(x + w + margin, W)))


def largest_filled(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected region of ``mask`` with its holes filled (outer contour, drawn solid)."""
    m = np.ascontiguousarray(mask, dtype=bool).view(np.uint8)
    out = np.zeros(mask.shape, np.uint8)
    x, y, w, h = cv2.boundingRect(m)  # all the work is done in the box around the mask's pixels
    if w == 0:
        return out.view(bool)
    # fill the holes first (flood the background from around the box): findContours traces every
    # hole border, and the sparse masks of rectified views have thousands of one-cell holes
    padded = cv2.copyMakeBorder(m[y:y + h, x:x + w], 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    cv2.floodFill(padded, None, (0, 0), 2)
    solid = padded[1:-1, 1:-1] != 2
    contours, _ = cv2.findContours(solid.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if len(contours) == 1:
        out[y:y + h, x:x + w] = solid
    else:
        # pixel count of a region ~ polygon area through the pixel centres + half its perimeter
        biggest = max(contours, key=lambda c: cv2.contourArea(c) + 0.5 * cv2.arcLength(c, True))
        cv2.drawContours(out[y:y + h, x:x + w], [biggest], -1, 1, thickness=cv2.FILLED)
    return out.view(bool)


def _downscale(rgb: np.ndarray, cfg: GraphConfig) -> tuple[np.ndarray, int]:
    """A copy of about ``cfg.coarse_pixels`` pixels and its integer scale (1: the frame itself)."""
    H, W = rgb.shape[:2]
    scale = int(np.ceil(np.sqrt(H * W / cfg.coarse_pixels)))
    if scale < 2:
        return rgb, 1
    return cv2.resize(rgb, (W // scale, H // scale), interpolation=cv2.INTER_AREA), scale


def _coarse_window(small: np.ndarray, scale: int, shape: tuple[int, int], cfg: GraphConfig,
                   exclude_mask: np.ndarray | None, background: Background | None) -> tuple[slice, slice] | None:
    """Box around the dough found on the downscaled copy (large frames only), or None for the whole image."""
    H, W = shape
    if scale < 2:
        return None
    dough, pin = dough_candidates(small, cfg, background, None if background is None else background.far)
    if exclude_mask is not None:
        ex = cv2.resize(np.asarray(exclude_mask, np.uint8), (W // scale, H // scale), interpolation=cv2.INTER_NEAREST)
        pin |= ex > 0
    region = largest_filled(bridged(dough, pin, max(cfg.bridge_px // scale, 1)))
    if not region.any():
        return None
    rows, cols = np.flatnonzero(region.any(axis=1)), np.flatnonzero(region.any(axis=0))
    m = cfg.coarse_margin_px
    return (slice(max(rows[0] * scale - m, 0), min((rows[-1] + 1) * scale + m, H)),
            slice(max(cols[0] * scale - m, 0), min((cols[-1] + 1) * scale + m, W)))


def _between(dough: np.ndarray, excluded: np.ndarray) -> np.ndarray:
    """Excluded pixels whose run along the row has dough at both ends: a pin or hand lying across
    the dough, which hides dough, not board."""
    out = np.zeros(dough.shape, bool)
    rows = np.flatnonzero(excluded.any(axis=1))
    if not rows.size:
        return out
    d, x = dough[rows], excluded[rows]
    n, W = d.shape
    cols = np.arange(W)
    # index of the nearest non-excluded pixel at or before / at or after each pixel (-1 / W: none)
    left = np.maximum.accumulate(np.where(~x, cols, -1), axis=1)
    right = np.minimum.accumulate(np.where(~x, cols, W)[:, ::-1], axis=1)[:, ::-1]
    padded = np.zeros((n, W + 2), bool)  # index -1 -> column 0, W -> column W + 1: no dough
    padded[:, 1:-1] = d
    at = padded.reshape(-1)  # read by flat index: several times faster than 2-D indexing
    start = np.arange(n)[:, None] * (W + 2) + 1
    out[rows] = x & at[start + left] & at[start + right]
    return out


def bridged(dough: np.ndarray, excluded: np.ndarray, bridge_px: int) -> np.ndarray:
    """Dough plus the excluded pixels that hide dough: those next to it and those lying across it."""
    if not excluded.any():
        return dough
    hidden = np.zeros(dough.shape, bool)
    if (box := box_around(dough, 0)) is not None:  # a run with dough at both ends lies in its box
        d, x = dough[box], excluded[box]
        hidden[box] = _between(d, x) | _between(d.T, x.T).T
    if bridge_px > 0:
        hidden |= cv2.dilate(dough.astype(np.uint8), disc(bridge_px)) > 0
    return dough | (excluded & hidden)


def touches(region: np.ndarray, window: tuple[slice, slice], shape: tuple[int, int]) -> tuple[bool, bool]:
    """(touches the image border, touches a window edge that is not the image border)."""
    edges = [(region[0].any(), window[0].start == 0), (region[-1].any(), window[0].stop == shape[0]),
             (region[:, 0].any(), window[1].start == 0), (region[:, -1].any(), window[1].stop == shape[1])]
    return any(t and b for t, b in edges), any(t and not b for t, b in edges)


def dough_region(dough: np.ndarray, excluded: np.ndarray, exclude_mask: np.ndarray | None,
                 window: tuple[slice, slice], cfg: GraphConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The dough's region in ``window`` from candidate pixels, whatever found them (colour or height):
    the caller's exclusions removed, opened and closed, bridged across what hides it, the largest
    piece with its holes filled (holes count as dough). Returns (region, dough, excluded)."""
    if exclude_mask is not None:
        excluded = excluded | np.asarray(exclude_mask, bool)[window]
        dough = dough & ~excluded
    region = np.zeros(dough.shape, bool)
    box = box_around(dough | excluded, cfg.open_px + 2 * cfg.close_px)  # as far as opening and closing reach
    if box is None:
        return region, dough, excluded
    m = dough[box].astype(np.uint8)
    if cfg.open_px > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, disc(cfg.open_px))
    if cfg.close_px > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, disc(cfg.close_px))
    region[box] = largest_filled(bridged(m > 0, excluded[box], cfg.bridge_px))
    return region, dough, excluded


def segment(rgb: np.ndarray, cfg: GraphConfig = GraphConfig(), exclude_mask: np.ndarray | None = None) -> Segmentation:
    """The dough region of an RGB frame, or the reason there is none (``Segmentation.reason``)."""
    shape = rgb.shape[:2]
    full = (slice(0, shape[0]), slice(0, shape[1]))
    small, scale = _downscale(rgb, cfg)
    # auto mode learns the background from the whole frame, never from a box around the dough
    background = learn_background(small, cfg) if cfg.mode == "auto" else None
    far = background.far if background is not None and scale == 1 else None  # the frame's own candidates
    window = _coarse_window(small, scale, shape, cfg, exclude_mask, background) or full
    seg = _segment_window(rgb, cfg, exclude_mask, window, shape, background, far)
    if window != full and touches(seg.dough, window, shape)[1]:
        seg = _segment_window(rgb, cfg, exclude_mask, full, shape, background, far)  # the box cut the dough
    return seg


def _segment_window(rgb, cfg, exclude_mask, window, shape, background, far) -> Segmentation:
    dough, excluded = dough_candidates(np.ascontiguousarray(rgb[window]), cfg, background,
                                       None if far is None else far[window])
    region, dough, excluded = dough_region(dough, excluded, exclude_mask, window, cfg)

    def result(reason: str | None) -> Segmentation:
        return Segmentation(region, excluded, reason, window, shape)

    true_area = np.count_nonzero(region & dough)
    if true_area < cfg.min_area_px:
        return result(f"no dough found (largest dough-coloured region {true_area} px < {cfg.min_area_px} px)")
    return result(outline_check(region, excluded, window, shape, cfg, "the dough-coloured region"))


def outline_check(region: np.ndarray, excluded: np.ndarray, window: tuple[slice, slice],
                  shape: tuple[int, int], cfg: GraphConfig, what: str, limit: float | None = None) -> str | None:
    """Why ``region``'s outline cannot give the graph (it touches the image border, or the pin hides
    more than ``limit`` of it, by default ``cfg.max_occluded_fraction``), saying what was seen; None
    when it can."""
    if touches(region, window, shape)[0]:
        share = np.count_nonzero(region) / float(shape[0] * shape[1])
        return (f"dough touches the image border (outline not fully visible): {what} covers "
                f"{share:.0%} of the frame")
    if not excluded.any():  # nothing can occlude the outline
        return None
    if (box := box_around(region, 1)) is None:  # the ring just outside the outline lies in this box
        return None
    inner = region[box]
    ring = (cv2.dilate(inner.astype(np.uint8), disc(1)) > 0) & ~inner
    occluded = float(np.count_nonzero(ring & excluded[box])) / max(np.count_nonzero(ring), 1)
    limit = cfg.max_occluded_fraction if limit is None else limit
    if occluded > limit:
        return (f"dough outline occluded: {occluded:.0%} of it borders the pin or excluded pixels "
                f"(limit {limit:.0%})")
    return None

"""Contour centre and the crossings of four lines through it (0, 45, 90, 135 deg) with the outline,
on the image of a top-down orthographic frame; colour unmixing along any image line. Along each of the eight half-lines from the centre the coverage
profile is sampled every ``step`` cells and the crossing is where it falls through 0.5, linearly
interpolated, so positions are sub-pixel. For non-convex outlines a half-line can leave and re-enter
the dough; the OUTERMOST crossing is kept, so a bay in the outline never pulls a node inwards.
"""

from __future__ import annotations

import cv2
import numpy as np

from dgform.graph.rectify import masked

NODE_ANGLES_DEG = np.arange(8) * 45.0
"""Directions of boundary nodes 1..8 in the board frame, counter-clockwise from +x."""


def soft_coverage(rgb: np.ndarray, mask: np.ndarray, band: int, min_contrast: float) -> np.ndarray:
    """Dough coverage in [0,1]: 1 inside, 0 outside, and near the outline the unmixed fraction
    between the median colours just inside and just outside (a sub-pixel area measure)."""
    m8 = mask.astype(np.uint8)
    k = np.ones((2 * band + 1, 2 * band + 1), np.uint8)
    inner = cv2.erode(m8, k) > 0
    outer = cv2.dilate(m8, k) > 0
    edge = outer & ~inner
    ring_in = mask & edge
    ring_out = edge & ~mask
    cov = mask.astype(np.float32)
    if not ring_in.any() or not ring_out.any():
        return cov
    c_in, c_out = median_colour(rgb, ring_in), median_colour(rgb, ring_out)
    diff = (c_in - c_out).astype(np.float32)
    contrast2 = float(diff @ diff)
    if contrast2 < min_contrast ** 2:
        return cov
    alpha = ((masked(rgb, edge).astype(np.float32) - c_out) @ diff) / contrast2
    cov[edge] = np.clip(alpha, 0.0, 1.0)
    return cov


def median_colour(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``np.median(img[mask], axis=0)`` (float64 [C]) of an integer image, from one partition
    (exact: the mean of two integers is)."""
    p = masked(img, mask).T
    n = p.shape[1]
    q = np.partition(p, [(n - 1) // 2, n // 2], axis=1)
    return 0.5 * (q[:, (n - 1) // 2].astype(np.float64) + q[:, n // 2])


def centroid_of(coverage: np.ndarray) -> tuple[float, float] | None:
    """(x, y) centre of a soft region from its moments."""
    m = cv2.moments(coverage.astype(np.float32))
    if m["m00"] <= 0:
        return None
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


def sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples (float32) of an image (any channels) at float (x, y); zero outside."""
    # the maps go in as one row: OpenCV splits a remap's rows over its threads, and for a few
    # thousand samples waking them costs more than the whole remap
    if img.dtype != np.uint8:  # uint8 images are read as they are (OpenCV interpolates them at 1/32 px)
        img = np.ascontiguousarray(img, dtype=np.float32)
    flat = cv2.remap(np.ascontiguousarray(img), x.reshape(1, -1).astype(np.float32),
                     y.reshape(1, -1).astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=0)
    return flat.reshape(x.shape + img.shape[2:]).astype(np.float32, copy=False)


def outermost_falling(profile: np.ndarray, s: np.ndarray, level: float = 0.5) -> np.ndarray:
    """For each row of ``profile`` (values at positions ``s``), the last position where it falls
    through ``level``, linearly interpolated; NaN where it never does."""
    above = profile >= level
    falls = above[:, :-1] & ~above[:, 1:]
    any_fall = falls.any(axis=1)
    last = falls.shape[1] - 1 - np.argmax(falls[:, ::-1], axis=1)
    rows = np.arange(len(profile))
    a, b = profile[rows, last], profile[rows, last + 1]
    frac = (a - level) / np.maximum(a - b, 1e-9)  # in [0, 1] where it falls: a >= level > b
    s_a = s[last]
    t = s_a + frac * (s[last + 1] - s_a)
    return np.where(any_fall, t, np.nan)


def half_line_crossings(coverage: np.ndarray, centre: tuple[float, float], dirs: np.ndarray,
                        step: float) -> np.ndarray:
    """Distance from ``centre`` along each unit direction [L,2] to the outermost 0.5-crossing of
    ``coverage`` (a [H,W] float image in [0,1]); NaN where a half-line finds none."""
    H, W = coverage.shape
    reach = np.hypot(max(centre[0], W - centre[0]), max(centre[1], H - centre[1])) + 2
    s = np.arange(0.0, reach + step, step)
    x = centre[0] + dirs[:, :1] * s
    y = centre[1] + dirs[:, 1:] * s
    return outermost_falling(sample(coverage, x, y), s)


def colour_offsets(band: float, step: float) -> np.ndarray:
    """Where along a line, relative to its crossing, its colours are read: every ``step`` within ``band``."""
    return np.arange(-band, band + step / 2, step)


def line_points(centre, dirs: np.ndarray, t0: np.ndarray, offs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image x, y [..., L, S] at ``offs`` around the crossings ``t0`` [..., L] of lines from
    ``centre`` ((x, y), or one per line [..., L, 2]) along unit ``dirs`` [..., L, 2]."""
    s = t0[..., None] + offs
    c = np.asarray(centre, float)
    return c[..., :1] + dirs[..., :1] * s, c[..., 1:] + dirs[..., 1:] * s


def unmix(col: np.ndarray, offs: np.ndarray, t0: np.ndarray, min_contrast: float) -> np.ndarray:
    """Sub-pixel crossings from the colours ``col`` [L,S,3] read at ``offs`` around each coarse
    crossing ``t0`` [L] (any number of lines, from any number of images).

    Along the line, pixels near the edge are linear mixtures of the dough colour just inside and
    the background colour just outside (anti-aliasing, optics); unmixing gives a coverage profile
    whose 0.5 level is the edge. Where the two colours are too alike, the coarse crossing stays.
    """
    # offs increase: those <= -1 lie inside, those >= 1 outside
    n_in, out_from = int(np.searchsorted(offs, -1.0, side="right")), int(np.searchsorted(offs, 1.0))
    c_in = col[:, :n_in].sum(axis=1) / n_in  # the mean, in float32 (without np.mean's overhead)
    c_out = col[:, out_from:].sum(axis=1) / (len(offs) - out_from)
    diff = c_in - c_out
    contrast2 = (diff ** 2).sum(-1)
    alpha = ((col - c_out[:, None]) * diff[:, None]).sum(-1) / np.maximum(contrast2, 1e-9)[:, None]
    t = outermost_falling(alpha, offs)
    ok = np.isfinite(t) & (contrast2 >= min_contrast ** 2) & np.isfinite(t0)
    return np.where(ok, t0 + t, t0)


def refine_by_colour(rgb: np.ndarray, centre, dirs: np.ndarray, t0: np.ndarray,
                     band: float, step: float, min_contrast: float) -> np.ndarray:
    """Sub-pixel crossings from the colours around each coarse crossing ``t0`` of lines from one
    ``centre`` (x, y), or from one centre per line [L,2] (``unmix``)."""
    offs = colour_offsets(band, step)
    return unmix(sample(rgb, *line_points(centre, dirs, t0, offs)), offs, t0, min_contrast)

"""Every threshold of the graph abstraction in one place (paper Section III-A: colour threshold,
contour centre, four lines through it, eight crossings)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from dgform.core.errors import require

MODES = ("best", "height", "auto", "hsv")
TOPDOWN_HEIGHT_M = 1.0
TOPDOWN_METERS_PER_PIXEL = 2.0 * TOPDOWN_HEIGHT_M * math.tan(math.radians(25.0)) / 128
"""The sim's top-down camera (1 m above the board, 50 deg, 128 px), the orthographic default
without a camera; tests/test_graph_sim.py holds it to the simulator's CameraConfig."""


@dataclass(frozen=True)
class GraphConfig:
    mode: Literal["best", "height", "auto", "hsv"] = "best"
    """``height``: dough is what stands above the board plane (needs a camera and depth), the pin
    and hands what stands above the dough's top; colour only refines the outline. ``auto``: the
    board colours are learned from the image border (k-means in Lab) and dough is whatever differs
    from all of them by ``auto_min_distance``. ``hsv``: dough is the HSV box below (the simulator's
    colours). ``best``: ``height`` where a camera is given and the frame has depth, else ``auto``."""
    height_min_m: float = 0.004
    """Height mode: a pixel this far above the board plane is dough (depth noise stays below it)."""
    height_max_m: float = 0.5
    """Height mode: nothing higher is taken for the dough's top."""
    height_bin_m: float = 0.002
    """Height mode: histogram bin of the dough-top estimate."""
    above_top_m: float = 0.03
    """Height mode: pixels this far above the dough's top are the pin or hands (excluded); rolled
    dough is uneven by a good part of this (one pin radius)."""
    support_ring_px: int = 3
    """Height mode, where the pin's pose is known: the dough just outside where it can be (a ring
    this wide) tells the height of the dough it lies on, and what stands ``above_top_m`` over that
    is the pin."""
    board_reach_m: float = 1.0
    """Height mode: points farther than this from the board origin in x or y are not dough."""
    min_depth_fraction: float = 0.3
    """Mode ``best``: a frame with less valid depth than this is segmented by colour."""
    dough_hsv_lo: tuple[int, int, int] = (10, 60, 80)
    """OpenCV HSV (H 0..180): warm yellow-beige dough, including its shaded sides."""
    dough_hsv_hi: tuple[int, int, int] = (32, 230, 255)
    pin_hsv_lo: tuple[int, int, int] = (0, 100, 15)
    """Dark red-brown rolling pin: excluded from the dough, never counted as background."""
    pin_hsv_hi: tuple[int, int, int] = (9, 255, 180)
    auto_clusters: int = 3
    auto_min_support: float = 0.05
    """Border colour clusters holding less than this share of the border are ignored (dough or pin
    touching the border must not become 'background')."""
    auto_min_distance: float = 30.0
    """Lab distance from every background colour above which a pixel is dough."""
    auto_max_fraction: float = 0.3
    """A candidate region larger than this share of the frame is the board (inside a table
    border): its colour joins the background colours, up to ``auto_rounds`` times."""
    auto_rounds: int = 3
    open_px: int = 1
    """Radius of the morphological opening that removes speckle."""
    close_px: int = 1
    """Radius of the closing that joins the dough across thin gaps."""
    bridge_px: int = 3
    """Excluded pixels (pin, hands) within this distance of the dough join it; so do excluded runs
    with dough at both ends along a row or column, so a pin lying across the dough does not cut
    it in two."""
    min_area_px: int = 30
    coarse_pixels: int = 40_000
    """Frames larger than this are first segmented on a copy downscaled to about this many pixels,
    and the full-resolution work is done only in a box around the dough found there."""
    coarse_margin_px: int = 16
    max_occluded_fraction: float = 0.25
    """Fail when more than this share of the outline borders excluded pixels (outline unknown)."""
    max_occluded_fraction_posed: float = 0.4
    """The same where the pin's pose is known (``occluders``): only its own footprint is excluded,
    and a pin lying across a small dough near its edge borders a third of the outline while the rest
    still gives the graph (on the task's frames, about as accurately as where it borders less)."""
    line_step_px: float = 0.25
    """Sampling step along the four lines, in pixels (or plane-grid cells)."""
    colour_band_px: float = 3.0
    """Half-width of the band around a crossing used for sub-pixel colour unmixing."""
    min_contrast: float = 12.0
    """Smallest inside/outside RGB difference for which sub-pixel unmixing is trusted."""
    depth_window_px: int = 2
    """Half-size of the window whose valid-depth median fills holes at a node."""
    edge_inset_m: float = 0.01
    """Boundary nodes read height and depth this far inside the outline along their half-line: at
    the outline itself depth jumps between dough and board, a few mm inside it is the dough's."""
    meters_per_pixel: float | None = None
    """Top-down orthographic scale used without a camera; None = ``TOPDOWN_METERS_PER_PIXEL``."""
    board_depth_m: float | None = None
    """Orthographic mode: depth of the board plane; None = median depth of the non-dough pixels."""

    def __post_init__(self) -> None:
        require(self.mode in MODES, "GraphConfig", "mode", f"must be one of {', '.join(MODES)}, got {self.mode!r}")

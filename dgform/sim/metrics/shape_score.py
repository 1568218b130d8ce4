"""Shape scores with a ceiling of 1: how much of the dough is where the goal solid is.

``shape_iou`` is the volumetric IoU of the dough and the goal solid (an elliptic cylinder on the
board of the dough's volume). The particles are volume samples of the dough (each holds
``volume / N``), so the volume of the dough inside the goal is the share of particles inside it,
``I = V * inside / N``; both solids have the dough's volume ``V``, so ``IoU = I / (2V - I)``. A dough
in the goal's shape scores 1 whatever the particle count, and a wrong shape scores the true overlap
of the two solids: no grid, no sampling noise at the outline, no two-cell-thin top layer. A particle
counts as inside up to ``tolerance_m`` above the goal's top (a dough at rest settles and bulges by a
fraction of a particle spacing; a millimetre changes a wrong shape's score by about 1%).

``footprint_iou`` is the top-down outline a person compares by eye: the particles' columns on a fine
board raster, closed by a disc of about one particle spacing (the gaps between sampled particles are
dough, not holes), against the goal's ellipse rasterised on the same cells.

``normalized_iou`` is PlasticineLab's incremental IoU: ``(IoU_T - IoU_0) / (IoU* - IoU_0)``, IoU* the
score of a dough in the goal's shape (``ideal_shape_iou``: 1 by construction of the score).

The kernel that counts the particles inside on the simulator's arch is ``metric_kernels.inside_fraction``
(Taichi is imported only there, once a simulator runs).
"""


import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np


@dataclass(frozen=True)
class ShapeScoreConfig:
    tolerance_m: float = 0.002
    """A particle this far above the goal's top (or outside its outline) still counts as inside."""
    footprint_cell_m: float = 0.004
    """Side of the footprint raster's cells."""
    closing_spacings: float = 1.0
    """The footprint's closing disc, in particle spacings ((volume / N)^(1/3))."""


def goal_solids(goals) -> np.ndarray:
    """[G, 7] per goal: centre x, y, radii a, b (m), cos and sin of the yaw, height (m)."""
    out = []
    for g in goals:
        s = g.shape
        out.append([s.centre[0], s.centre[1], s.radii[0], s.radii[1], math.cos(s.yaw), math.sin(s.yaw),
                    s.height(g.volume_m3)])
    return np.asarray(out, dtype=np.float64)


def inside_fraction_numpy(particles: np.ndarray, goals: Sequence,
                          cfg: ShapeScoreConfig = ShapeScoreConfig()) -> tuple[np.ndarray, np.ndarray]:
    """[B] share of each env's particles (board frame [B, N, 3]) inside its goal solid, and [B] the
    share inside its outline at any height, in NumPy: the reference of the kernel
    ``metric_kernels.inside_fraction`` (the simulator's arch), and the score of particles that are not
    in a simulator, such as a goal's own."""
    s = goal_solids(goals)[:, None, :]
    p = np.asarray(particles, dtype=np.float64)
    px, py = p[..., 0] - s[..., 0], p[..., 1] - s[..., 1]
    u, v = s[..., 4] * px + s[..., 5] * py, -s[..., 5] * px + s[..., 4] * py
    tol = cfg.tolerance_m
    outline = (u / (s[..., 2] + tol)) ** 2 + (v / (s[..., 3] + tol)) ** 2 <= 1.0
    return (outline & (p[..., 2] <= s[..., 6] + tol)).mean(axis=1), outline.mean(axis=1)


def shape_iou_from_inside(inside: np.ndarray) -> np.ndarray:
    """Volumetric IoU of two solids of equal volume of which the share ``inside`` overlaps."""
    inside = np.asarray(inside, dtype=np.float64)
    return inside / (2.0 - inside)


def ideal_shape_iou(goals: Sequence, cfg: ShapeScoreConfig = ShapeScoreConfig()) -> np.ndarray:
    """IoU* per goal: the score of a dough in the goal's own shape (its sampled particles)."""
    return shape_iou_from_inside(np.concatenate([inside_fraction_numpy(g.particles[None], [g], cfg)[0] for g in goals]))


def normalized_iou(start: np.ndarray, end: np.ndarray, ideal: np.ndarray) -> np.ndarray:
    """PlasticineLab's normalised incremental IoU: 0 where the dough started, 1 at the goal's shape."""
    return (np.asarray(end) - np.asarray(start)) / np.maximum(np.asarray(ideal) - np.asarray(start), 1e-9)


def _raster(half_m: float, cell: float) -> tuple[int, np.ndarray]:
    n = int(math.ceil(2 * half_m / cell))
    centres = (np.arange(n) + 0.5) * cell - half_m
    return n, centres


def footprint_iou(particles: np.ndarray, goals: Sequence, half_m: float, volume_m3: float,
                  cfg: ShapeScoreConfig = ShapeScoreConfig()) -> np.ndarray:
    """[B] IoU of each dough's top-down outline (board-frame particles [B, N, 3]) with its goal's
    ellipse, on cells of ``footprint_cell_m`` over the board's ``half_m``."""
    cell = cfg.footprint_cell_m
    n, centres = _raster(half_m, cell)
    N = particles.shape[1]
    spacing = (volume_m3 / N) ** (1.0 / 3.0)
    r = max(1, int(round(cfg.closing_spacings * spacing / cell)))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    gx, gy = np.meshgrid(centres, centres, indexing="ij")
    out = np.zeros(len(particles))
    for e, (pts, goal) in enumerate(zip(particles, goals)):
        ij = np.clip(np.floor((pts[:, :2] + half_m) / cell).astype(np.int64), 0, n - 1)
        occ = np.zeros((n + 2 * r, n + 2 * r), np.uint8)  # padded: the closing does not clip at the edge
        occ[ij[:, 0] + r, ij[:, 1] + r] = 1
        occ = cv2.morphologyEx(occ, cv2.MORPH_CLOSE, disc)[r:-r, r:-r].astype(bool)
        s = goal.shape
        px, py = gx - s.centre[0], gy - s.centre[1]
        c, si = math.cos(s.yaw), math.sin(s.yaw)
        u, v = c * px + si * py, -si * px + c * py
        target = (u / s.radii[0]) ** 2 + (v / s.radii[1]) ** 2 <= 1.0
        out[e] = np.sum(occ & target) / max(np.sum(occ | target), 1)
    return out

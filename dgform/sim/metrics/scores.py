"""Task metrics of a batched dough state against a goal (PlasticineLab's losses plus shape measures).

Losses are in sim units on the MPM grid: ``density = sum |m - m*|``, ``sdf = sum sdf* m``,
``contact = (min_p max(sdf_pin(x_p), 0))^2`` and ``loss = 10 density + 10 sdf + 1 contact``
(weights in ``LossWeights``); reward is ``L_0 - L_t``. ``iou`` is PlasticineLab's soft IoU (a grid
with itself scores about 0.33); ``binary_iou`` compares occupancy, a node being occupied when it
holds at least half the mass of a node deep inside uniform dough (``occupancy * rho * dx^3``).
``area_m2`` is the top-down footprint (grid columns of size dx holding a particle) and
``max_height_m`` the highest particle above the board.

``shape_iou`` is the headline shape score (``dgform.sim.metrics.shape_score``): the volumetric IoU of the
dough and the goal solid, 1 for a dough in the goal's shape. ``binary_iou`` is the grid occupancy IoU
the project reported before it (a goal-shaped dough scores 0.6-0.8 there), also named
``binary_iou_grid``. ``outside_outline`` is the share of the dough outside the goal's outline (at any
height): the part of a shape error a rolling pin cannot undo, as it only spreads dough.

``evaluate`` runs on the simulator's arch (``metric_kernels``); ``evaluate_numpy`` is its NumPy
reference, kept for tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dgform.sim.goals import Goal
from dgform.sim.metrics.gridmass import grid_mass
from dgform.sim.pin import capsule_sdf
from dgform.sim.metrics.shape_score import inside_fraction_numpy, shape_iou_from_inside


@dataclass(frozen=True)
class LossWeights:
    density: float = 10.0
    sdf: float = 10.0
    contact: float = 1.0
    occupancy: float = 0.5


def soft_iou(m: np.ndarray, target: np.ndarray) -> np.ndarray:
    """PlasticineLab's IoU of grid masses [B, ...] with target grids [B or 1, ...]."""
    axes = tuple(range(1, m.ndim))
    mmax = np.maximum(m.max(axis=axes), 1e-12)
    if target.ndim < m.ndim:
        target = target[None]
    tmax = np.maximum(target.max(axis=axes), 1e-12)
    inter = np.sum(m * target, axis=axes) / (mmax * tmax)
    union = np.sum(m, axis=axes) / mmax + target.sum(axis=axes) / tmax
    return inter / (union - inter)


def binary_iou(occ: np.ndarray, target_occ: np.ndarray) -> np.ndarray:
    axes = tuple(range(1, occ.ndim))
    inter = np.sum(occ & target_occ, axis=axes)
    union = np.sum(occ | target_occ, axis=axes)
    return inter / np.maximum(union, 1)


def footprint_area(x_board: np.ndarray, cell: float) -> np.ndarray:
    """Top-down footprint [B] (m^2): columns of side ``cell`` that hold at least one particle."""
    B = x_board.shape[0]
    ij = np.floor(x_board[..., :2] / cell).astype(np.int64)
    ij -= ij.reshape(-1, 2).min(axis=0)
    w = int(ij.max()) + 1
    keys = (np.arange(B)[:, None] * w + ij[..., 0]) * w + ij[..., 1]
    occupied = np.bincount(keys.ravel(), minlength=B * w * w).reshape(B, -1) > 0
    return occupied.sum(axis=1) * cell * cell


def _support(m: np.ndarray, target: np.ndarray) -> tuple[slice, slice, slice]:
    """The smallest box holding every node with mass in any env or in any target."""
    occ = (m > 0).any(axis=0) | (target > 0).any(axis=0)
    box = []
    for axis in range(3):
        idx = np.flatnonzero(occ.any(axis=tuple(a for a in range(3) if a != axis)))
        box.append(slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(0, 0))
    return tuple(box)


def evaluate(env, goal: Goal | Sequence[Goal], weights: LossWeights = LossWeights()) -> dict[str, np.ndarray]:
    """Metrics of every env against ``goal`` (one for all envs, or one per env): float64 arrays [B].

    Computed by Taichi kernels on the simulator's arch from its particle field (``metric_kernels``);
    only per-env sums reach the host. ``evaluate_numpy`` is the same in NumPy.
    """
    from dgform.sim.metrics import kernels as metric_kernels

    cfg = env.cfg
    thr = weights.occupancy * cfg.material.density * cfg.dx ** 3
    node, particle, g = metric_kernels.env_stats(env, goal, thr)
    density, sdf = node[:, 0], node[:, 1]
    contact = np.maximum(particle[:, 0], 0.0) ** 2
    mmax, tmax = np.maximum(node[:, 4], 1e-12), np.maximum(g.peak, 1e-12)
    inter = node[:, 2] / (mmax * tmax)
    union = node[:, 3] / mmax + g.total / tmax
    cell = cfg.dx * cfg.m_per_unit
    goals = list(goal) if isinstance(goal, (list, tuple)) else [goal] * env.n_envs
    grid_iou = node[:, 5] / np.maximum(node[:, 6], 1)
    inside, outline = metric_kernels.inside_fraction(env, goals)
    return {
        "density": density,
        "sdf": sdf,
        "contact": contact,
        "loss": weights.density * density + weights.sdf * sdf + weights.contact * contact,
        "iou": inter / (union - inter),
        "binary_iou": grid_iou,
        "binary_iou_grid": grid_iou,
        "shape_iou": shape_iou_from_inside(inside),
        "outside_outline": 1.0 - outline,
        "area_m2": node[:, 7] * cell * cell,
        "max_height_m": particle[:, 1],
    }


def goal_targets(goals: Goal | Sequence[Goal]) -> tuple[np.ndarray, np.ndarray]:
    """Target grid mass and SDF stacked [G, n, n, n] (G = 1 for one goal shared by every env)."""
    goals = [goals] if isinstance(goals, Goal) else list(goals)
    return np.stack([g.grid_mass for g in goals]), np.stack([g.sdf for g in goals])


def evaluate_numpy(env, goal: Goal | Sequence[Goal], weights: LossWeights = LossWeights()) -> dict[str, np.ndarray]:
    """``evaluate`` in NumPy from host copies of the particles: the reference the kernels are tested against."""
    cfg = env.cfg
    m_full = grid_mass(env.particles_sim(), cfg.n_grid, env.particle_mass)
    target_full, sdf_full = goal_targets(goal)
    box = _support(m_full, target_full)  # nodes outside it add nothing to any metric
    sl = (slice(None),) + box
    m, target, target_sdf = m_full[sl], target_full[sl], sdf_full[sl]
    axes = (1, 2, 3)
    density = np.abs(m - target).sum(axis=axes)
    sdf = np.sum(m * target_sdf, axis=axes)
    centre, yaw = env.pin_pose()
    x_board = env.particles().astype(np.float64)
    gap = capsule_sdf(x_board, centre, yaw, env.pin_radius, env.pin_half_length) / cfg.m_per_unit
    contact = np.maximum(gap.min(axis=1), 0.0) ** 2
    loss = weights.density * density + weights.sdf * sdf + weights.contact * contact
    thr = weights.occupancy * cfg.material.density * cfg.dx ** 3
    goals = list(goal) if isinstance(goal, (list, tuple)) else [goal] * env.n_envs
    grid_iou = binary_iou(m >= thr, target >= thr)
    inside, outline = inside_fraction_numpy(x_board, goals)
    return {
        "density": density,
        "sdf": sdf,
        "contact": contact,
        "loss": loss,
        "iou": soft_iou(m, target),
        "binary_iou": grid_iou,
        "binary_iou_grid": grid_iou,
        "shape_iou": shape_iou_from_inside(inside),
        "outside_outline": 1.0 - outline,
        "area_m2": footprint_area(x_board, cfg.dx * cfg.m_per_unit),
        "max_height_m": x_board[..., 2].max(axis=1),
    }

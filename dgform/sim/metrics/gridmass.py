"""Particle mass on the MPM grid (numpy), with the same quadratic B-spline the simulator's P2G uses.

Goals (``goal.grid_mass``) and ``metrics.evaluate_numpy`` use it; ``metric_kernels`` scatters the
same weights on the simulator's arch (equal to rounding) for ``metrics.evaluate``.
"""

from __future__ import annotations

import numpy as np


def grid_mass(x_sim: np.ndarray, n_grid: int, p_mass: float) -> np.ndarray:
    """Scatter particles [B, N, 3] (sim units, unit cube) to grid mass [B, n, n, n] (float64).

    Particles whose stencil leaves the grid are dropped (a faulted env never reaches here, as the
    env resets it first).
    """
    x = np.asarray(x_sim, dtype=np.float64)
    B, N, _ = x.shape
    gx = x * n_grid
    base = np.floor(gx - 0.5).astype(np.int64)
    fx = gx - base
    w = np.stack([0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2], axis=-2)  # [B,N,3,3]
    ok = np.all((base >= 0) & (base <= n_grid - 3), axis=-1)
    cell = np.arange(B)[:, None] * n_grid + base[..., 0]  # [B, N]
    off = np.arange(3)
    # Flat indices and weights of the 27 stencil nodes, [B, N, 3, 3, 3].
    idx = (((cell[..., None, None, None] + off[:, None, None]) * n_grid
            + base[..., 1, None, None, None] + off[None, :, None]) * n_grid
           + base[..., 2, None, None, None] + off[None, None, :])
    weight = (w[..., :, 0][..., :, None, None] * w[..., :, 1][..., None, :, None]
              * w[..., :, 2][..., None, None, :]) * p_mass
    out = np.bincount(idx[ok].ravel(), weights=weight[ok].ravel(), minlength=B * n_grid ** 3)
    return out.reshape(B, n_grid, n_grid, n_grid)

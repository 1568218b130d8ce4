"""Board frame (metres) <-> sim units: ``p_sim = p_board / m_per_unit + (0.5, 0.5, bound * dx)``.

The only place the simulator's internal scaling appears; positions cross it as float32.
"""

from __future__ import annotations

import numpy as np

from dgform.sim.config import SimConfig


def sim_offset(cfg: SimConfig) -> np.ndarray:
    return np.array([0.5, 0.5, cfg.bound * cfg.dx])


def to_sim(p_board: np.ndarray, cfg: SimConfig) -> np.ndarray:
    return (np.asarray(p_board, dtype=np.float64) / cfg.m_per_unit + sim_offset(cfg)).astype(np.float32)


def to_board(p_sim: np.ndarray, cfg: SimConfig) -> np.ndarray:
    return ((np.asarray(p_sim, dtype=np.float64) - sim_offset(cfg)) * cfg.m_per_unit).astype(np.float32)

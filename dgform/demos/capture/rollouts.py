"""Splitting a demonstration into rollouts: a rollout ends where the pin leaves the dough.

The pin's contact height changes as the dough thins, so no fixed height separates rolling from
lifting. A frame is lifted when the pin axis is more than ``lift_m`` above its lowest height both in
the preceding and in the following ``window_s``: a bump above the contact level on both sides, which
a steady press into the dough never makes. Each lift then extends (hysteresis) to the frames where
the pin is still ``lift_start_fraction * lift_m`` above contact: where it actually left the dough.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import label, minimum_filter1d

from dgform.demos.capture.config import RolloutConfig


def split_rollouts(times: np.ndarray, handles: np.ndarray, cfg: RolloutConfig) -> list[tuple[int, int]]:
    """Frame index ranges [start, end) of the rollouts, from handle poses [T,2,7] at frame times [T]."""
    n = len(times)
    if n == 0:
        return []
    z = handles[:, :, 2].mean(axis=1)
    dt = float(np.median(np.diff(times))) if n > 1 else 1.0
    w = max(1, int(round(cfg.window_s / (2 * dt))))
    size = 2 * w + 1  # with origin +-w the window is [t - 2w, t] or [t, t + 2w]
    past = minimum_filter1d(z, size, mode="nearest", origin=w)
    future = minimum_filter1d(z, size, mode="nearest", origin=-w)
    excess = z - np.maximum(past, future)
    rising, _ = label(excess > cfg.lift_start_fraction * cfg.lift_m)
    lifts = np.unique(rising[excess > cfg.lift_m])
    on = ~np.isin(rising, lifts[lifts > 0])
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(int(a), int(b)) for a, b in zip(starts, ends) if times[b - 1] - times[a] >= cfg.min_duration_s]

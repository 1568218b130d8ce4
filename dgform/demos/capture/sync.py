"""Clock alignment of camera frames to mocap, and sampling the handle poses at frame times.

Convention: ``mocap_time = camera_time + offset`` with both times counted from each stream's first
sample. The automatic estimate matches the pin's passage over the dough seen by both devices: the
pin's position along its rolling direction from the handles (mocap), and the centroid of the highest
raised pixels over the dough, the pin's top (depth camera). The offset minimises the variance of
their difference (a constant bias is allowed: the camera sees the top of the pin, hands included).
The residual is the spread of offsets re-estimated in short windows: it shows drift or a poor match.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgform.demos.capture.config import SyncConfig
from dgform.core.geometry import quat_normalize

MAX_GAP_S = 0.1
"""Mocap occlusion gaps up to this long are bridged; frames in longer gaps get no handle poses."""


@dataclass
class SyncResult:
    offset_s: float
    residual_s: float | None
    """RMS spread of per-window offsets around offset_s; None when too few windows saw the pin."""
    automatic: bool
    matched_frames: int


def rolling_axis(handles: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Unit xy direction of the pin centre's motion (principal axis), in the board frame."""
    c = handles[:, :, :2].mean(axis=1)[valid.all(axis=1)]
    if len(c) < 3:
        return np.array([1.0, 0.0])
    _, _, vt = np.linalg.svd(c - c.mean(axis=0), full_matrices=False)
    return vt[0]


def mocap_signal(times: np.ndarray, handles: np.ndarray, valid: np.ndarray, axis: np.ndarray):
    """Pin centre along the rolling axis at mocap times (valid samples only)."""
    ok = valid.all(axis=1)
    return times[ok], handles[ok, :, :2].mean(axis=1) @ axis


def estimate_offset(cam_t: np.ndarray, cam_s: np.ndarray, cam_ok: np.ndarray, mo_t: np.ndarray,
                    mo_s: np.ndarray, cfg: SyncConfig) -> SyncResult:
    """Offset from the camera and mocap passage signals (see the module docstring)."""
    t, s = cam_t[cam_ok], cam_s[cam_ok]
    if not cfg.auto or len(t) < cfg.min_signal_frames or len(mo_t) < 2:
        return SyncResult(cfg.clock_offset_s, None, False, int(len(t)))
    step = 1.0 / cfg.resample_hz
    lags = cfg.clock_offset_s + np.arange(-cfg.search_s, cfg.search_s + step / 2, step)
    best = _best_lag(t, s, mo_t, mo_s, lags)
    if best is None:
        return SyncResult(cfg.clock_offset_s, None, False, int(len(t)))
    window_offsets = []
    fine = best + np.arange(-0.25, 0.25 + step / 2, step)
    # windows of window_s from the first frame on; only those holding frames (a gap costs nothing)
    for w0 in t[0] + cfg.window_s * np.unique(np.floor((t - t[0]) / cfg.window_s)):
        sel = (t >= w0) & (t < w0 + cfg.window_s)
        if sel.sum() >= cfg.min_signal_frames and np.ptp(s[sel]) > 0.02:
            b = _best_lag(t[sel], s[sel], mo_t, mo_s, fine)
            if b is not None:
                window_offsets.append(b)
    residual = float(np.sqrt(np.mean((np.array(window_offsets) - best) ** 2))) if len(window_offsets) >= 2 else None
    return SyncResult(float(best), residual, True, int(len(t)))


def _best_lag(t, s, mo_t, mo_s, lags) -> float | None:
    """Lag minimising var(camera - mocap(t + lag)) over samples inside the mocap span; parabolic refine."""
    q = t[None, :] + lags[:, None]
    inside = (q >= mo_t[0]) & (q <= mo_t[-1])
    m = np.interp(q, mo_t, mo_s)
    n = inside.sum(axis=1)
    diff = np.where(inside, s[None, :] - m, 0.0)
    mean = diff.sum(axis=1) / np.maximum(n, 1)
    var = (np.where(inside, (diff - mean[:, None]) ** 2, 0.0)).sum(axis=1) / np.maximum(n, 1)
    var = np.where(n >= max(4, 0.5 * len(t)), var, np.inf)
    k = int(np.argmin(var))
    if not np.isfinite(var[k]):
        return None
    lag = lags[k]
    if 0 < k < len(lags) - 1 and np.all(np.isfinite(var[k - 1:k + 2])):
        a, b, c = var[k - 1], var[k], var[k + 1]
        denom = a - 2 * b + c
        if denom > 0:
            lag += 0.5 * (a - c) / denom * (lags[1] - lags[0])
    return float(lag)


def sample_handles(mo_t: np.ndarray, handles: np.ndarray, valid: np.ndarray, query: np.ndarray):
    """Handle poses [Q,2,7] at query times (linear position, normalised-lerp quaternion) and validity [Q].

    Only valid samples are interpolated between; a query is valid when it lies inside the mocap span
    and its bracketing valid samples are at most MAX_GAP_S apart for both handles.
    """
    out = np.zeros((len(query), 2, 7))
    ok = (query >= mo_t[0]) & (query <= mo_t[-1])
    for h in range(2):
        idx = np.flatnonzero(valid[:, h])
        if len(idx) < 2:
            ok[:] = False
            continue
        t = mo_t[idx]
        p = handles[idx, h]
        j = np.clip(np.searchsorted(t, query, side="right"), 1, len(t) - 1)
        t0, t1 = t[j - 1], t[j]
        w = np.clip((query - t0) / np.maximum(t1 - t0, 1e-9), 0.0, 1.0)[:, None]
        ok &= (t1 - t0 <= MAX_GAP_S) & (query >= t[0]) & (query <= t[-1])
        out[:, h, :3] = (1 - w) * p[j - 1, :3] + w * p[j, :3]
        q0, q1 = p[j - 1, 3:], p[j, 3:]
        q1 = q1 * np.sign(np.sum(q0 * q1, axis=1, keepdims=True) + 1e-12)
        out[:, h, 3:] = quat_normalize((1 - w) * q0 + w * q1)
    return out, ok

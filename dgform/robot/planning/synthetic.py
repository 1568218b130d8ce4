"""Human-like rolling-pin handle motions in the board frame, for tests, benchmarks and demos.

A person rolls back and forth along y over the dough while slowly turning the pin (yaw) and pressing
it down as the dough flattens; both hands hold the pin's handles, so they keep its length apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgform.core.geometry import quat_from_yaw, quat_mul, quat_exp
from dgform.core.rig import FromRig, rig_field


@dataclass(frozen=True)
class RollingMotion(FromRig):
    pin_length: float = rig_field(lambda rig: rig.pin_length_m)   # distance between the handles (m)
    stroke_m: float = 0.08          # amplitude of the back-and-forth roll along y
    stroke_hz: float = 0.35
    yaw_amplitude_rad: float = 0.35
    yaw_hz: float = 0.07
    height_start_m: float = rig_field(lambda rig: rig.pin_rest_height_m)   # the pin on the initial dough
    height_end_m: float = 0.06
    centre_xy: tuple[float, float] = (0.0, 0.0)


def rolling_handles(times: np.ndarray, motion: RollingMotion = RollingMotion(),
                    rng: np.random.Generator | None = None) -> np.ndarray:
    """Handle poses [T, 2, 7] (left, right) at ``times``; ``rng`` randomises phase and amplitudes."""
    t = np.asarray(times, dtype=float)
    jitter = (lambda lo, hi: rng.uniform(lo, hi)) if rng is not None else (lambda lo, hi: 0.5 * (lo + hi))
    phase = jitter(-0.3, 0.3) * 2 * np.pi
    stroke = motion.stroke_m * jitter(0.8, 1.2)
    yaw_phase = jitter(0.0, 2 * np.pi) if rng is not None else 0.0
    span = max(t[-1] - t[0], 1e-9)
    centre = np.stack([
        np.full_like(t, motion.centre_xy[0]) + 0.02 * np.sin(2 * np.pi * motion.yaw_hz * t + yaw_phase),
        motion.centre_xy[1] + stroke * np.sin(2 * np.pi * motion.stroke_hz * t + phase),
        motion.height_start_m + (motion.height_end_m - motion.height_start_m) * (t - t[0]) / span,
    ], axis=1)
    yaw = motion.yaw_amplitude_rad * np.sin(2 * np.pi * motion.yaw_hz * t + yaw_phase)
    axis = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    half = 0.5 * motion.pin_length * axis
    quat = quat_from_yaw(yaw)
    poses = np.empty((len(t), 2, 7))
    poses[:, 0, :3] = centre - half
    poses[:, 1, :3] = centre + half
    poses[:, :, 3:] = quat[:, None]
    return poses


def perturb(poses: np.ndarray, rng: np.random.Generator, pos_std_m: float,
            rot_std_rad: float = 0.0) -> np.ndarray:
    """Independent noise on each hand's pose, as a learned policy's or a tracker's output has."""
    out = np.array(poses, dtype=float)
    out[..., :3] += rng.normal(scale=pos_std_m, size=out[..., :3].shape)
    if rot_std_rad > 0:
        out[..., 3:] = quat_mul(out[..., 3:], quat_exp(rng.normal(scale=rot_std_rad, size=out[..., :3].shape)))
    return out

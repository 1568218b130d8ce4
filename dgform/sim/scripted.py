"""A scripted rolling policy: the pin goes back and forth across the dough, pressing a little lower
on each step until its lowest point reaches the goal's thickness; optionally its yaw sways so the
dough spreads in more directions (human demonstrations do).

It is stateless (handle poses + step index in, handle targets out), so it drives ``dgform sim`` and
can synthesise human-like demonstrations from any env state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dgform.sim.config import PinConfig
from dgform.sim.goals import Goal
from dgform.sim.pin import pin_axis


@dataclass(frozen=True)
class RollingScript:
    amplitude_m: float = 0.14
    """Half the stroke length along the rolling direction, around ``centre_xy``."""
    period_steps: int = 28
    """Steps for one full back-and-forth stroke."""
    descent_m: float = 0.001
    """Lowering per step (the pin's per-step height limit by default)."""
    bottom_m: float = 0.045
    """The pin's lowest point is not pushed below this height above the board (the goal's thickness)."""
    yaw_amplitude: float = 0.0
    """Yaw sway (rad) about the board's z axis; 0 keeps the pin across x."""
    yaw_period_steps: int = 56


def goal_script(pin: PinConfig, goals: Sequence[Goal]) -> RollingScript:
    """The stroke for these goals: lowered at the pin's height limit per step, down to the thinnest
    goal's thickness (deeper would thin the dough past every goal)."""
    return RollingScript(descent_m=pin.max_dz_m, bottom_m=min(g.shape.height(g.volume_m3) for g in goals))


def scripted_rolling_targets(handle_poses: np.ndarray, step: int, pin_radius: float,
                             centre_xy: np.ndarray | tuple[float, float] = (0.0, 0.0),
                             script: RollingScript = RollingScript()) -> np.ndarray:
    """Next handle targets [B, 2, 3] for envs whose handles are at ``handle_poses`` [B, 2, 7].

    ``centre_xy`` ([2] or [B, 2], m) is the middle of the stroke, usually the goal's centre.
    """
    pos = np.asarray(handle_poses, dtype=np.float64)[..., :3]
    centre = pos.mean(axis=1)
    half_length = 0.5 * np.linalg.norm(pos[:, 1] - pos[:, 0], axis=-1)
    phase = ((step + 1) / script.period_steps + 0.25) % 1.0  # starts mid-stroke
    tri = 4.0 * np.abs(phase - 0.5) - 1.0  # +1 -> -1 -> +1 over one period
    yaw = script.yaw_amplitude * np.sin(2.0 * np.pi * (step + 1) / script.yaw_period_steps)
    direction = np.array([-np.sin(yaw), np.cos(yaw)])
    target = np.empty_like(centre)
    target[:, :2] = np.broadcast_to(np.asarray(centre_xy, dtype=np.float64), centre[:, :2].shape) \
        - script.amplitude_m * tri * direction
    target[:, 2] = np.maximum(centre[:, 2] - script.descent_m, script.bottom_m + pin_radius)
    off = half_length[:, None] * pin_axis(np.full(len(centre), yaw))
    return np.stack([target - off, target + off], axis=1)

"""CLI: ``dgform plan``: the policy's waypoints -> a 1 kHz dual-arm trajectory (Bi-RP + LQT).

With ``--demos DIR`` Bi-RP's relative motion comes from the demonstration datasets there, through
the same function as the app's Robot panel and ``dgform deploy`` (``dgform.demos.robot_plans``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError
from dgform.core.rig import RIG
from dgform.core.npio import read_numpy
from dgform.robot.planning.bimanual import PlanConfig

MAX_POINTS = 1_000_000
"""100 x the paper's 10,000 points (about 1 GB of solver state)."""
PIN_LENGTH_TOL_M = 0.01
PLAN_KEYS = ["points", "duration_s", "solve_ms", "via_error_mm", "relative_error_mm", "max_accel"]


def load_array(path: Path, key: str) -> np.ndarray:
    """A .npy file, or array ``key`` of a .npz file; unreadable files raise InputError."""
    loaded = read_numpy(path)
    if isinstance(loaded, dict):
        if key not in loaded:
            raise InputError(path, key, f"missing array {key!r} (has {sorted(loaded)})")
        return loaded[key]
    return loaded


def check_pin_length(waypoints: np.ndarray, cfg: PlanConfig, source: Path, from_waypoints: bool) -> PlanConfig:
    """The plan config to use: with ``from_waypoints`` the pin takes the waypoints' median handle
    distance; otherwise waypoints more than ``PIN_LENGTH_TOL_M`` off the pin's length are refused
    (the rigid coupling would pull the hands to the pin's length, off the via-points)."""
    distance = np.linalg.norm(waypoints[:, 1, :3] - waypoints[:, 0, :3], axis=-1)
    if from_waypoints:
        return dataclasses.replace(cfg, pin_length_m=float(np.median(distance)))
    off = np.abs(distance - cfg.pin_length_m)
    if off.max() > PIN_LENGTH_TOL_M:
        i = int(np.argmax(off))
        raise InputError(source, f"waypoint {i}", f"handles are {distance[i]:.3f} m apart but the pin is "
                         f"{cfg.pin_length_m:.3f} m long; pass --pin-length-from-waypoints to plan with "
                         "the waypoints' length")
    return cfg


@dataclass
class Plan(Command):
    """Turn the policy's handle waypoints into a smooth dual-arm trajectory (Bi-RP + LQT)."""

    waypoints: Path = Path("waypoints.npy")
    """Waypoints [N, 2, 7] (position + quaternion wxyz per handle) or [N, 2, 3], .npy (or .npz 'waypoints')."""
    points: int = PlanConfig.points
    rate: float = RIG.control_rate_hz
    """Trajectory rate (Hz); the CURI controller runs at the rig's control rate."""
    out: Path | None = None
    """Write times, poses [T, 2, 7] and velocities [T, 2, 6] to this .npz."""
    order: Literal[2, 3] = PlanConfig.order
    """2: the control is the acceleration; 3: the jerk."""
    demos: Path | None = None
    """Fit Bi-RP's relative motion on the demonstration datasets in this folder (``demos/`` ships
    samples), as the app and ``dgform deploy`` do; default: the rigid pin."""
    uncoupled: bool = not PlanConfig.couple
    """Plan each hand on its own (no Bi-RP coupling), for comparison."""
    pin_length_from_waypoints: bool = False
    """Take the rigid pin's length from the waypoints' handle distance instead of refusing waypoints
    whose handles are not the pin's length apart."""

    def config(self) -> PlanConfig:
        if not 2 <= self.points <= MAX_POINTS or not 0 < self.rate < float("inf"):
            raise InputError("dgform plan", "--points/--rate", f"need 2 <= points <= {MAX_POINTS} and a finite "
                                                               "rate > 0")
        return dataclasses.replace(PlanConfig(), points=self.points, rate_hz=self.rate, order=self.order,
                                   couple=not self.uncoupled)

    def run(self) -> CommandResult:
        from dgform.demos.robot_plans import relative_model_from_demos
        from dgform.robot.planning.bimanual import plan_bimanual, validate_waypoints, warm_up

        cfg = self.config()
        waypoints = validate_waypoints(load_array(self.waypoints, "waypoints"), self.waypoints, cfg)
        if self.demos is None:  # the rigid pin model: its length must be the one the waypoints hold
            cfg = check_pin_length(waypoints, cfg, self.waypoints, self.pin_length_from_waypoints)
        if self.points < len(waypoints):
            raise InputError(self.waypoints, "shape", f"{len(waypoints)} waypoints need at least as many points")
        demonstrated = relative_model_from_demos(self.demos) if self.demos is not None else None
        warm_up(cfg)
        trajectory = plan_bimanual(waypoints, cfg, demonstrated.model if demonstrated else None)
        if self.out is not None:
            trajectory.save(self.out)
        data = {k: trajectory.stats[k] for k in PLAN_KEYS}
        data["relative_model"] = demonstrated.name if demonstrated else "rigid pin"
        data["pin_length_error_mm"] = trajectory.stats["pin_length_error_mm"]
        data["out"] = str(self.out) if self.out else None
        return CommandResult(data, summary_lines("dgform plan", data))

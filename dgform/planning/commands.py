"""CLI: ``dgform plan`` (waypoints -> 1 kHz dual-arm trajectory) and ``dgform bench lqt``."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from dgform.command import Command, CommandResult, summary_lines
from dgform.errors import InputError
from dgform.npio import read_archive, read_numpy
from dgform.rig import RIG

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


def load_demos(path: Path) -> list[np.ndarray]:
    """Demonstrations as an .npz of handle pose sequences, one [T_i, 2, 7] array per demo."""
    named = read_archive(path, "an .npz of [T, 2, 7] handle pose arrays")
    for name, demo in named.items():
        if demo.ndim != 3 or demo.shape[1:] != (2, 7) or len(demo) < 2 or not np.isfinite(demo).all():
            raise InputError(path, name, f"expected a finite [T, 2, 7] handle pose array, got {list(demo.shape)}")
    if not named:
        raise InputError(path, "", "no demonstrations in the file")
    return list(named.values())


def check_pin_length(waypoints: np.ndarray, cfg, source: Path, from_waypoints: bool):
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
    points: int = 10_000
    rate: float = RIG.control_rate_hz
    """Trajectory rate (Hz); the CURI controller runs at the rig's control rate."""
    out: Path | None = None
    """Write times, poses [T, 2, 7] and velocities [T, 2, 6] to this .npz."""
    order: Literal[2, 3] = 2
    demos: Path | None = None
    """Learn the Bi-RP relative motion from these demonstrations (.npz of [T, 2, 7]); default: rigid pin."""
    uncoupled: bool = False
    """Plan each hand on its own (no Bi-RP coupling), for comparison."""
    pin_length_from_waypoints: bool = False
    """Take the rigid pin's length from the waypoints' handle distance instead of refusing waypoints
    whose handles are not the pin's length apart."""

    def run(self) -> CommandResult:
        from dgform.planning.bimanual import PlanConfig, plan_bimanual, validate_waypoints, warm_up
        from dgform.planning.relative import fit_relative_model

        if not 2 <= self.points <= MAX_POINTS or not 0 < self.rate < float("inf"):
            raise InputError("dgform plan", "--points/--rate", f"need 2 <= points <= {MAX_POINTS} and a finite "
                                                               "rate > 0")
        cfg = PlanConfig(points=self.points, rate_hz=self.rate, order=self.order, couple=not self.uncoupled)
        waypoints = validate_waypoints(load_array(self.waypoints, "waypoints"), self.waypoints, cfg)
        if not self.demos:  # the rigid pin model: its length must be the one the waypoints hold
            cfg = check_pin_length(waypoints, cfg, self.waypoints, self.pin_length_from_waypoints)
        if self.points < len(waypoints):
            raise InputError(self.waypoints, "shape", f"{len(waypoints)} waypoints need at least as many points")
        model = fit_relative_model(load_demos(self.demos)) if self.demos else None
        warm_up(cfg)
        trajectory = plan_bimanual(waypoints, cfg, model)
        if self.out is not None:
            trajectory.save(self.out)
        data = {k: trajectory.stats[k] for k in PLAN_KEYS}
        data["pin_length_error_mm"] = trajectory.stats["pin_length_error_mm"]
        data["out"] = str(self.out) if self.out else None
        return CommandResult(data, summary_lines("dgform plan", data))


@dataclass
class BenchLqt(Command):
    """Riccati LQT solve time for the dual-arm plan, and its speed-up over the batch form, same run."""

    points: int = 10_000
    batch_points: int = 1000
    """Steps for the Riccati-vs-batch comparison (the batch form is O(T^3): keep it <= ~1000)."""
    repeats: int = 5
    """Riccati timings are the best of this many solves (after a compile warm-up)."""

    def run(self) -> CommandResult:
        from dgform.planning.bimanual import PlanConfig, plan_bimanual, warm_up
        from dgform.planning.synthetic import rolling_handles

        if self.points < 50 or self.batch_points < 50 or self.repeats < 1:
            raise InputError("dgform bench lqt", "--points/--batch-points/--repeats",
                             "need points, batch_points >= 50 and repeats >= 1")
        waypoints = rolling_handles(np.linspace(0.0, 10.0, 50))
        warm_up()

        def best_ms(cfg: PlanConfig):
            times, last = [], None
            for _ in range(self.repeats):
                start = time.perf_counter()
                last = plan_bimanual(waypoints, cfg)
                times.append((time.perf_counter() - start) * 1e3)
            return min(times), last

        rate = RIG.control_rate_hz
        riccati_ms, _ = best_ms(PlanConfig(points=self.points, rate_hz=rate))
        small_ms, small = best_ms(PlanConfig(points=self.batch_points, rate_hz=rate * self.batch_points / self.points))
        start = time.perf_counter()
        batch = plan_bimanual(waypoints, PlanConfig(points=self.batch_points, solver="batch",
                                                    rate_hz=rate * self.batch_points / self.points))
        batch_ms = (time.perf_counter() - start) * 1e3
        data = {
            f"riccati_ms_{self.points}": riccati_ms,
            f"riccati_ms_{self.batch_points}": small_ms,
            f"batch_ms_{self.batch_points}": batch_ms,
            f"speedup_{self.batch_points}": batch_ms / small_ms,
            f"max_diff_m_{self.batch_points}": float(np.abs(batch.poses - small.poses).max()),
            "baseline": "batch least-squares LQT (same problem, same run)",
        }
        return CommandResult(data, summary_lines("dgform bench lqt (end-to-end plan, best of repeats)", data))

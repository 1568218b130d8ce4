"""CLI: ``dgform robot`` (track a planned trajectory on CURI in MuJoCo)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError
from dgform.core.npio import read_archive

ROBOT_KEYS = ["steps", "tracking_rms_mm", "tracking_max_mm", "joint_limit_violations", "realtime_factor",
              "ik_failures"]


def load_trajectory(path: Path):
    """A ``dgform plan --out`` file: times [T], poses [T, 2, 7], velocities [T, 2, 6]."""
    from dgform.robot.planning.bimanual import BimanualTrajectory

    archive = read_archive(path, "an .npz with times, poses, velocities (from dgform plan --out)")
    arrays = {}
    for key, tail in (("times", ()), ("poses", (2, 7)), ("velocities", (2, 6))):
        if key not in archive:
            raise InputError(path, key, f"missing array {key!r}")
        a = archive[key]
        if a.ndim != 1 + len(tail) or a.shape[1:] != tail:
            raise InputError(path, key, f"expected shape [T, {', '.join(map(str, tail))}], got {list(a.shape)}"
                             if tail else f"expected shape [T], got {list(a.shape)}")
        bad = ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)
        if bad.any():
            raise InputError(path, f"{key} step {int(np.argmax(bad))}", "contains NaN or infinite values")
        arrays[key] = a.astype(float)
    T = {len(a) for a in arrays.values()}
    if len(T) != 1 or T.pop() < 2:
        raise InputError(path, "", "times, poses and velocities must have the same length T >= 2")
    return BimanualTrajectory(arrays["times"], arrays["poses"], arrays["velocities"])


@dataclass
class Robot(Command):
    """Execute a planned handle trajectory with CURI's Cartesian impedance controller in MuJoCo."""

    trajectory: Path = Path("traj.npz")
    """Output of ``dgform plan --out`` (1 kHz)."""
    out: Path | None = None
    """Write the actual handle poses, errors and MuJoCo states per step to this .npz."""

    def run(self) -> CommandResult:
        from dgform.core import atomic
        from dgform.core.progress import stderr_progress
        from dgform.robot.controller import track

        trajectory = load_trajectory(self.trajectory)
        result = track(trajectory, progress=None if self.json else stderr_progress(), source=str(self.trajectory))
        if self.out is not None:
            atomic.save_npz(self.out, handle_poses=result.handle_poses, errors_mm=result.errors_mm,
                            qpos=result.qpos)
        data = {k: result.stats[k] for k in ROBOT_KEYS}
        data["out"] = str(self.out) if self.out else None
        return CommandResult(data, summary_lines("dgform robot (CURI, MuJoCo, 1 kHz)", data))

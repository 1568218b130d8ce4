"""CLI: ``dgform robot`` (track a planned trajectory on CURI in MuJoCo) and ``dgform bench robot``."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dgform.command import Command, CommandResult, summary_lines
from dgform.errors import InputError
from dgform.npio import read_archive
from dgform.rig import RIG

ROBOT_KEYS = ["steps", "tracking_rms_mm", "tracking_max_mm", "joint_limit_violations", "realtime_factor",
              "ik_failures"]


def load_trajectory(path: Path):
    """A ``dgform plan --out`` file: times [T], poses [T, 2, 7], velocities [T, 2, 6]."""
    from dgform.planning.bimanual import BimanualTrajectory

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
        from dgform import atomic
        from dgform.progress import stderr_progress
        from dgform.robot.controller import track

        trajectory = load_trajectory(self.trajectory)
        result = track(trajectory, progress=None if self.json else stderr_progress(), source=str(self.trajectory))
        if self.out is not None:
            atomic.save_npz(self.out, handle_poses=result.handle_poses, errors_mm=result.errors_mm,
                            qpos=result.qpos)
        data = {k: result.stats[k] for k in ROBOT_KEYS}
        data["out"] = str(self.out) if self.out else None
        return CommandResult(data, summary_lines("dgform robot (CURI, MuJoCo, 1 kHz)", data))


@dataclass
class BenchRobot(Command):
    """Controller-in-the-loop simulation speed as a multiple of real time, with the bare MuJoCo step
    of the same model measured in the same run as the baseline."""

    seconds: float = 5.0
    """Simulated seconds of a planned rolling trajectory."""

    def run(self) -> CommandResult:
        import mujoco

        from dgform.planning.bimanual import PlanConfig, plan_bimanual
        from dgform.planning.synthetic import rolling_handles
        from dgform.robot.controller import track
        from dgform.robot.curi import CuriScene

        if not 0.1 <= self.seconds <= 600:
            raise InputError("dgform bench robot", "--seconds", f"must be in [0.1, 600], got {self.seconds}")
        points = int(round(self.seconds * RIG.control_rate_hz))
        plan = plan_bimanual(rolling_handles(np.linspace(0.0, self.seconds, 50)), PlanConfig(points=points))
        scene = CuriScene()
        result = track(plan, scene)
        scene.reset()
        start = time.perf_counter()
        for _ in range(points):
            mujoco.mj_step(scene.model, scene.data)
        bare = points * scene.model.opt.timestep / (time.perf_counter() - start)
        data = {
            "realtime_factor": result.stats["realtime_factor"],
            "sim_only_realtime_factor": bare,
            "controller_share": 1.0 - result.stats["realtime_factor"] / bare,
            "steps": points,
            "tracking_rms_mm": result.stats["tracking_rms_mm"],
        }
        return CommandResult(data, summary_lines("dgform bench robot (1 ms steps, controller in the loop)", data))

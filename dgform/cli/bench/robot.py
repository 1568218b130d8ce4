"""``dgform bench robot``: CURI's controller in the loop as a multiple of real time, against the bare
MuJoCo step of the same model in the same run."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError
from dgform.core.rig import RIG


@dataclass
class BenchRobot(Command):
    """Controller-in-the-loop simulation speed as a multiple of real time, with the bare MuJoCo step
    of the same model measured in the same run as the baseline."""

    seconds: float = 5.0
    """Simulated seconds of a planned rolling trajectory."""

    def run(self) -> CommandResult:
        import mujoco

        from dgform.robot.planning.bimanual import PlanConfig, plan_bimanual
        from dgform.robot.planning.synthetic import rolling_handles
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

"""CLI: ``dgform bench lqt`` (``dgform plan`` reads demonstration datasets: ``dgform.cli.plan``)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError
from dgform.core.rig import RIG


@dataclass
class BenchLqt(Command):
    """Riccati LQT solve time for the dual-arm plan, and its speed-up over the batch form, same run."""

    points: int = 10_000
    batch_points: int = 1000
    """Steps for the Riccati-vs-batch comparison (the batch form is O(T^3): keep it <= ~1000)."""
    repeats: int = 5
    """Riccati timings are the best of this many solves (after a compile warm-up)."""

    def run(self) -> CommandResult:
        from dgform.robot.planning.bimanual import PlanConfig, plan_bimanual, warm_up
        from dgform.robot.planning.synthetic import rolling_handles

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

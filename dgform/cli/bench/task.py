"""CLI: ``dgform bench task``: how much a hand-written policy can gain within one training episode.

The learning signal of the task is what a good policy can win over a bad one in one episode (K short
horizons of H steps on held-out scenes and goals). This measures it for the scripted stroke, random
commands and a still pin, under the task's pin limits and under PlasticineLab's (1 mm of height per
step, the pin restarted at its initial pose after each horizon), in the same run.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError
from dgform.task.config import TaskConfig


def held_out_world(task: TaskConfig, scenes: int, seed: int, pin_changes: dict | None = None):
    """The benchmarks' task: the held-out split ``all`` of ``dgform eval`` (``draw_split``: the same
    scenes, cameras and goals) on the task's preset, ``pin_changes`` other pin limits. Returns
    (world, draw); ``draw.reset(world)`` starts the episode over."""
    from dgform.task.splits import draw_split

    sim = task.sim_config()
    sim = sim.replace(pin=dataclasses.replace(sim.pin, **(pin_changes or {})))
    draw = draw_split("all", scenes, seed, goals=task.goals)
    return draw.world(sim, occlusion=task.occlusion), draw


def task_gains(task: TaskConfig, scenes: int, seed: int, pin_changes: dict) -> dict[str, float]:
    """Mean binary-IoU gain per controller over one episode of held-out scenes/goals."""
    from dgform.task.controllers import CONTROLLERS, controller_policy
    from dgform.task.episode import run_episode

    world, draw = held_out_world(task, scenes, seed, pin_changes)
    out = {}
    for name in CONTROLLERS:
        draw.reset(world)
        result = run_episode(world, controller_policy(name, seed), task.horizons,
                             task.sim_horizon(world.env.cfg.horizon))
        out[name] = float(np.mean(result.end["binary_iou"] - result.start["binary_iou"]))
    return out


@dataclass
class HeldOutEpisodes(Command):
    """The options of the benchmarks run on ``held_out_world``: preset, scenes, horizons and seed."""

    preset: Literal["quick", "paper"] = "quick"
    scenes: int = 8
    horizons: int = 2
    seed: int = 0

    @property
    def task(self) -> TaskConfig:
        return TaskConfig(preset=self.preset, horizons=self.horizons)

    def timed(self, name: str, what: str, measure) -> CommandResult:
        """``dgform bench NAME``'s result: ``measure()``'s keys (refused for no scenes or horizons)
        with the options, wall time and load average, summarised as ``what``."""
        if self.scenes < 1 or self.horizons < 1:
            raise InputError(f"dgform bench {name}", "--scenes/--horizons", "must be >= 1")
        t0 = time.perf_counter()
        data = measure()
        data.update(preset=self.preset, scenes=self.scenes, horizons=self.horizons,
                    wall_s=time.perf_counter() - t0, load_avg=os.getloadavg()[0])
        return CommandResult(data, summary_lines(f"dgform bench {name} ({what})", data))


@dataclass
class BenchTask(HeldOutEpisodes):
    """Binary-IoU gain in one training episode: scripted vs random vs still, task vs PlasticineLab pin limits."""

    def run(self) -> CommandResult:
        return self.timed("task", "binary IoU gain in one episode", self._gains)

    def _gains(self) -> dict:
        task = task_gains(self.task, self.scenes, self.seed, {})
        plb = task_gains(self.task, self.scenes, self.seed, {"max_dz_m": 0.001, "reset_over_dough": False})
        data = {f"{k}_gain": v for k, v in task.items()}
        data.update({f"{k}_gain_plb_limits": v for k, v in plb.items()})
        data["scripted_over_random"] = task["scripted"] - task["random"]
        return data

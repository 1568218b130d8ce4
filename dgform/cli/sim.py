"""CLI: ``dgform sim`` (scripted rolling toward a disc goal, metrics)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dgform.cli.command import Command, CommandResult, summary_lines
from dgform.core.errors import InputError


@dataclass
class Sim(Command):
    """Roll the dough with the scripted back-and-forth policy toward a disc goal; print metrics."""

    preset: Literal["paper", "quick"] = "quick"
    envs: int = 4
    steps: int = 50
    seed: int = 0
    arch: Literal["cpu", "cuda"] = "cpu"
    goal_radius: float = 0.25
    """Radius (m) of the disc goal centred on the board; its volume is the dough's."""
    random_scenes: bool = False
    """Sample random initial shapes (the generalisation scene set) instead of the paper's box."""

    def run(self) -> CommandResult:
        from dgform.core.progress import stderr_progress
        from dgform.sim.config import SceneConfig, SimConfig
        from dgform.sim.goals import GoalShape
        from dgform.sim.runs import run_scripted

        if self.envs < 1:
            raise InputError("dgform sim", "--envs", f"must be >= 1, got {self.envs}")
        if self.steps < 1:
            raise InputError("dgform sim", "--steps", f"must be >= 1, got {self.steps}")
        cfg = SimConfig.preset(self.preset).replace(arch=self.arch)
        if self.random_scenes:
            cfg = cfg.replace(scene=SceneConfig.random())
        goal = GoalShape(kind="disc", radii=(self.goal_radius, self.goal_radius))
        progress = None if self.json else stderr_progress()
        data = run_scripted(cfg, self.envs, self.steps, self.seed, goal, progress)
        return CommandResult(data, summary_lines(f"dgform sim ({self.preset}, {self.arch})", data))

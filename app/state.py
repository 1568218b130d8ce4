"""The app's state in one place, guarded by one lock (viser runs sync callbacks on a thread pool)."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgform.task.goal_distribution import GoalDistribution

PRESETS = ("quick", "paper")
GOALS = GoalDistribution()
"""The training goal distribution: a goal set in the app is one the policies were trained for."""


@dataclass
class Episode:
    """What the last simulated episode did: handle poses per step and the final metrics."""

    handles: np.ndarray  # [T, 2, 7] board frame
    metrics: dict[str, float]
    rollout_steps: int  # steps per rollout; the last rollout is what the robot executes

    @property
    def last_rollout(self) -> np.ndarray:
        return self.handles[-self.rollout_steps:]


@dataclass
class StudioState:
    preset: str = "quick"
    seed: int = 0
    arch: str = "cpu"
    env: object | None = None  # dgform.sim.env.DoughEnv with one env
    goal_shape: object | None = None  # dgform.sim.goals.GoalShape
    goal: object | None = None  # dgform.sim.goals.Goal
    episode: Episode | None = None
    checkpoint: Path | None = None
    """The checkpoint picked in the Inference panel (None: none listed); the robot panel deploys it."""
    show_graph: bool = True
    lock: threading.RLock = field(default_factory=threading.RLock)

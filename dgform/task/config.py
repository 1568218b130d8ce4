"""The task's settings, in one place for every caller: training, evaluation, the gym env, the benches,
the planners, the app and deployment all read a ``TaskConfig``.

What a policy faces: the simulator preset, K short horizons of H steps (the pin reset after each),
the goals (one fixed goal, or samples of the goal distribution), random initial shapes, the camera's
jitter, whether the pin occludes the observation, and what an action means.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Annotated, Literal

from dgform.core.checks import FLAT, check_types, tuples
from dgform.core.errors import require
from dgform.sim.config import SceneConfig, SimConfig
from dgform.task.actions import ActionConfig
from dgform.task.goal_distribution import GoalDistribution, parse_goal


@dataclass(frozen=True)
class TaskConfig:
    """What every episode of the task is: preset, horizons, goals, scenes, cameras, occlusion, action."""

    preset: Literal["quick", "paper"] = "quick"
    horizon: int | None = None
    """Steps per short horizon H (paper: 50); None = the sim preset's horizon (quick: 25)."""
    horizons: int = 2
    """Short horizons K per episode (the pin is reset after each), as in evaluation and inference."""
    goal: str | None = None
    """A fixed goal for every episode (``disc:R[:X:Y]`` or ``ellipse:A:B:YAW_DEG[:X:Y]``); None =
    a goal per env and episode from ``goals`` (train seeds)."""
    goals: Annotated[GoalDistribution, FLAT] = field(default_factory=GoalDistribution)
    random_scenes: bool = True
    """Random initial shapes from the train seed set (test seeds are disjoint)."""
    camera_jitter: bool = True
    """Random top-down camera pose per scene (the paper's camera-position generalisation)."""
    occlusion: bool = True
    """Image and graph observations see the pin in view, as a real camera does (see ``World``)."""
    action: Annotated[ActionConfig, FLAT] = field(default_factory=ActionConfig)

    def __post_init__(self) -> None:
        o = "TaskConfig"
        require(self.preset in ("quick", "paper"), o, "preset", f"must be quick or paper, got {self.preset!r}")
        for part in (self, self.goals, self.action):
            check_types(part)
        require(self.horizon is None or (isinstance(self.horizon, int) and self.horizon >= 1), o, "horizon",
                "must be an int >= 1")
        require(self.horizons >= 1, o, "horizons", "must be >= 1")
        if self.goal is not None:
            parse_goal(self.goal)

    def sim_horizon(self, preset_horizon: int) -> int:
        """Steps per short horizon in a simulator whose preset horizon is ``preset_horizon``."""
        return self.horizon if self.horizon is not None else preset_horizon

    def sim_config(self, arch: str = "cpu", random_scenes: bool | None = None) -> SimConfig:
        """The simulator of the task (its random initial shapes unless ``random_scenes`` says otherwise)."""
        sim = SimConfig.preset(self.preset).replace(arch=arch)
        rand = self.random_scenes if random_scenes is None else random_scenes
        return sim.replace(scene=SceneConfig.random()) if rand else sim

    @classmethod
    def from_dict(cls, d: dict) -> "TaskConfig":
        """Inverse of ``dataclasses.asdict`` (a run's config.json, a checkpoint)."""
        d = dict(d)
        subs = {"goals": GoalDistribution, "action": ActionConfig}
        return cls(**{k: (subs[k](**tuples(v)) if k in subs else v) for k, v in d.items()})


TASK_FIELDS = tuple(f.name for f in dataclasses.fields(TaskConfig))

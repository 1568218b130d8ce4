"""The held-out splits: one draw of scenes, cameras and goals per (split, scenes, seed), for every caller.

Each split changes one thing from a reference setup (the paper's 0.3 x 0.3 x 0.1 m box, the
unjittered camera, a 0.23 m disc goal at the board centre): ``initial`` random initial shapes (test
scene seeds), ``camera`` random camera poses, ``goal`` held-out goals (test goal seeds), ``all`` the
three at once. ``dgform eval``, the benchmarks, ``dgform solve`` and the experiment all call
``draw_split``, so they see the same scenes, cameras and goals; test seeds never reach training.
Training episodes (the learner's and the gym env's) are drawn by ``draw_train`` from train seeds.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from dgform.core.camera import Camera
from dgform.core.errors import InputError
from dgform.sim.config import SceneConfig, SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import GoalShape
from dgform.sim.initial_dough import SceneSampler, scene_seeds
from dgform.sim.units import to_board, to_sim
from dgform.task.config import TaskConfig
from dgform.task.goal_distribution import GoalDistribution, parse_goal
from dgform.task.world import World, cameras_for

Split = Literal["initial", "camera", "goal", "all"]
SPLITS: tuple[Split, ...] = ("initial", "camera", "goal", "all")
REFERENCE_GOAL = GoalShape("disc", radii=(0.23, 0.23))
_CAMERA_STREAM = 0xE7A1
"""Salt of the held-out cameras' random stream (with the draw's seed)."""


@dataclass(frozen=True)
class SplitDraw:
    """What one held-out split puts in front of a policy: ``scenes`` envs' scene seeds, cameras and goals."""

    split: Split | Literal["train"]
    random_scenes: bool
    scene_seeds: np.ndarray
    cameras: list[Camera]
    goals: list[GoalShape]

    @property
    def scenes(self) -> int:
        return len(self.scene_seeds)

    def sim_config(self, sim: SimConfig) -> SimConfig:
        """``sim`` with the split's initial shapes (random ones, or the reference box)."""
        return sim.replace(scene=SceneConfig.random() if self.random_scenes else SceneConfig())

    def world(self, sim: SimConfig, obs_kind: str = "hetero", occlusion: bool = True) -> World:
        """A ``World`` of the draw's scenes, cameras and goals, reset and ready to roll."""
        world = World(DoughEnv(self.sim_config(sim), self.scenes), self.goals, obs_kind, occlusion=occlusion)
        self.reset(world)
        return world

    def reset(self, world: World) -> None:
        """Put the draw's scenes, cameras and goals back into ``world`` (the same every time)."""
        world.reset(self.scene_seeds, self.cameras, self.goals)

    def goals_on_dough(self, sim: SimConfig) -> tuple["SplitDraw", np.ndarray]:
        """A relaxed task: every goal moved onto its dough's start centroid (shape, size and yaw
        kept), and how far each moved (m). A pin cannot carry dough across the board, and the task
        draws goals up to 15 cm off the dough."""
        cfg = self.sim_config(sim)
        sampler = SceneSampler(cfg.scene)
        # the particles as a DoughEnv reset holds them (float32 in sim units), without building one
        start = np.stack([to_board(to_sim(sampler.particles(int(s), cfg.n_particles)[1], cfg), cfg)
                          for s in self.scene_seeds])
        centres = start[..., :2].mean(axis=1)
        goals = [replace(g, centre=(float(c[0]), float(c[1]))) for g, c in zip(self.goals, centres)]
        moved = np.hypot(*(np.array([g.centre for g in self.goals]) - centres).T)
        return replace(self, goals=goals), moved


def draw_split(split: Split, scenes: int, seed: int = 0, goal: str | None = None,
               goals: GoalDistribution | None = None) -> SplitDraw:
    """The held-out scenes, cameras and goals of one split (test seeds only); ``goal`` fixes one goal
    (``disc:R[:X:Y]`` or ``ellipse:A:B:YAW_DEG[:X:Y]``) for every scene."""
    if split not in SPLITS:
        raise InputError("split", "split", f"must be one of {SPLITS}, got {split!r}")
    if not isinstance(scenes, (int, np.integer)) or scenes < 1:
        raise InputError("split", "scenes", f"must be an int >= 1, got {scenes!r}")
    varied_scene, varied_camera, varied_goal = (split in (s, "all") for s in ("initial", "camera", "goal"))
    if goal is not None:
        shapes = [parse_goal(goal)] * scenes
    elif varied_goal:
        shapes = (goals or GoalDistribution()).sample_split("test", scenes, start=seed * scenes)
    else:
        shapes = [REFERENCE_GOAL] * scenes
    cameras = cameras_for(scenes, varied_camera, np.random.default_rng([seed, _CAMERA_STREAM]))
    return SplitDraw(split, varied_scene, scene_seeds("test", scenes, start=seed * scenes), cameras, list(shapes))


def draw_train(task: TaskConfig, n: int, start: int, rng: np.random.Generator) -> SplitDraw:
    """One training episode of ``n`` envs: train scenes and goals from seed ``start`` (or the task's
    fixed goal), cameras from ``rng`` (jittered if the task says so)."""
    if task.goal is not None:
        goals = [parse_goal(task.goal)] * n
    else:
        goals = task.goals.sample_split("train", n, start=start)
    cameras = cameras_for(n, task.camera_jitter, rng)
    return SplitDraw("train", task.random_scenes, scene_seeds("train", n, start=start), cameras, list(goals))

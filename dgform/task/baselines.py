"""Hand-written controllers run through the task's own loop: the bars a learned policy must clear.

``scripted``: the back-and-forth stroke of ``dgform.sim.scripted`` centred on each env's goal, pressing
down at the pin's per-step limit to the goal's thickness. ``expert``: ``dgform.task.expert``, which
decides from the observed graphs alone (the demonstrator imitation can learn from). ``random``: uniform commands within one
step's reach. ``still``: the pin held where it is. Each runs one short horizon and returns the rewards
[H,B] and the metrics at its end, as ``dgform.learn.rollout.collect`` does for a policy.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from dgform.sim.scripted import goal_script, scripted_rolling_targets
from dgform.task.actions import ActionConfig
from dgform.task.expert import expert_targets
from dgform.task.world import World

Controller = Callable[[World, int, np.random.Generator], np.ndarray]
"""(world, step index within the episode, rng) -> handle targets [B,2,3]."""


def scripted(world: World, step: int, rng: np.random.Generator) -> np.ndarray:
    centres = np.array([g.shape.centre for g in world.goals])
    return scripted_rolling_targets(world.env.handle_poses(), step, world.env.pin_radius, centres,
                                    goal_script(world.env.cfg.pin, world.goals))


def expert(world: World, step: int, rng: np.random.Generator) -> np.ndarray:
    return expert_targets(world.observe()[0], world.env.cfg.pin)


def random_commands(world: World, step: int, rng: np.random.Generator) -> np.ndarray:
    a = ActionConfig()
    scale = np.array([a.step_xy_m, a.step_xy_m, a.step_z_m])
    return world.env.handle_poses()[..., :3] + rng.uniform(-1.0, 1.0, (world.n_envs, 2, 3)) * scale


def still(world: World, step: int, rng: np.random.Generator) -> np.ndarray:
    return world.env.handle_poses()[..., :3]


CONTROLLERS: dict[str, Controller] = {"scripted": scripted, "expert": expert, "random": random_commands, "still": still}
DEMONSTRATORS: dict[str, Controller] = {"stroke": scripted, "expert": expert}
"""Stand-in demonstrators (``dgform demos record --demonstrator``, the app's Simulator panel): the
scripted stroke, clocked by its step index, and the expert, which decides from the observed graphs."""


def run_horizon(controller: Controller, world: World, horizon: int, step0: int,
                rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """One short horizon of ``controller``; (rewards [H,B], metrics at the end)."""
    rewards, m = [], {}
    for t in range(horizon):
        r, m = world.step(controller(world, step0 + t, rng))
        rewards.append(r)
    return np.stack(rewards), m

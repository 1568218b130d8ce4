"""Hand-written controllers run through the task's own loop: the bars a learned policy must clear.

``scripted``: the back-and-forth stroke of ``dgform.sim.scripted`` centred on each env's goal, pressing
down at the pin's per-step limit to the goal's thickness. ``expert``: ``dgform.task.expert``, which
decides from the observed graphs alone (the demonstrator imitation can learn from). ``random``: uniform commands within one
step's reach. ``still``: the pin held where it is. ``controller_policy`` wraps one as a task policy
(``dgform.task.episode``), which runs it step by step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from dgform.core.errors import InputError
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
DEMONSTRATORS: dict[str, Controller] = {"scripted": scripted, "expert": expert}
"""Stand-in demonstrators (``dgform demos record --demonstrator``, the app's Simulator panel): the
scripted stroke, clocked by its step index, and the expert, which decides from the observed graphs."""


@dataclass
class ControllerPolicy:
    """A hand-written controller as a task policy, with its own random stream."""

    name: str
    controller: Controller
    rng: np.random.Generator
    horizon_clock: int | None = None
    """Clock the controller by the step within each short horizon of this length (the recorded
    demonstrations' stroke restarts with every pin reset) instead of the step within the episode."""

    def act(self, world: World, step: int) -> np.ndarray:
        return self.controller(world, step if self.horizon_clock is None else step % self.horizon_clock, self.rng)


def controller_policy(name: str, seed: int = 0, table: dict[str, Controller] = CONTROLLERS,
                      horizon_clock: int | None = None) -> ControllerPolicy:
    """The controller (or demonstrator) ``name`` of ``table`` as a policy, seeded."""
    if name not in table:
        raise InputError("controller", name, f"must be one of {tuple(table)}")
    return ControllerPolicy(name, table[name], np.random.default_rng(seed), horizon_clock)

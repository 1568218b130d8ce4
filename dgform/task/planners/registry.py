"""Planners by name (``dgform solve --method``), each as a task policy (``dgform.task.episode``)."""

from __future__ import annotations

import time

import numpy as np

from dgform.core.errors import InputError
from dgform.task.episode import HorizonOutcome
from dgform.task.planners.sampling import CEMConfig, PlanCost, SamplingPlanner
from dgform.task.world import World

METHODS = ("cem", "adam")


class OpenLoopPolicy:
    """A planner that optimises each horizon's whole action sequence from its first state (the
    gradient planner, as PlasticineLab optimises its rolling tasks), then executes it."""

    name = "adam"

    def __init__(self, planner):
        self.planner = planner
        self.cost = PlanCost()

    def act(self, world: World, step: int) -> np.ndarray:
        raise InputError("planner", self.name, "plans whole horizons: run it through run_episode")

    def run_horizon(self, world: World, horizon: int, step0: int, on_step=None) -> HorizonOutcome:
        t0 = time.perf_counter()
        plans = np.stack([self.planner.plan(world.env, e, world.goals[e], horizon) for e in range(world.n_envs)], 1)
        self.cost.wall_s += time.perf_counter() - t0
        self.cost.sim_steps = int(self.planner.sim_steps)
        self.cost.decisions += world.n_envs
        rewards, executed, m = [], [], {}
        for t in range(horizon):
            r, m = world.step_pin(plans[t])
            rewards.append(r), executed.append(world.env.handle_poses())
            if on_step is not None:
                on_step(t + 1, horizon)
        return HorizonOutcome(np.stack(rewards), np.stack(executed), m, detail=self.planner.cost, commands=plans)


def make_planner(method: str, seed: int = 0, **options):
    """A planner policy by name; ``options`` are fields of its config."""
    if method == "cem":
        return SamplingPlanner(CEMConfig(seed=seed, **options))
    if method == "adam":
        from dgform.task.planners.gradient import AdamPlanner, AdamPlannerConfig

        return OpenLoopPolicy(AdamPlanner(AdamPlannerConfig(**options)))
    raise InputError("dgform solve", "--method", f"must be one of {METHODS}, got {method!r}")

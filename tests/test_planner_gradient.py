"""The Adam planner on a quick env: executed in the env, its actions leave a lower task loss than the
zero action sequence over the same short horizon, and bad input is refused."""

from __future__ import annotations

import numpy as np
import pytest

from dgform.core.errors import InputError
from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.scores import evaluate
from dgform.task.planners.gradient import AdamPlanner, AdamPlannerConfig

QUICK = SimConfig.preset("quick")
STEPS = 3


def test_adam_beats_zero_actions(taichi_cpu):
    env = DoughEnv(QUICK, n_envs=2, seed=0)
    env.reset(seeds=[5, 5])  # two copies of one scene
    goal = Goal.from_shape(GoalShape(radii=(0.2, 0.2)), QUICK)
    planner = AdamPlanner(AdamPlannerConfig(iterations=6, learning_rate=0.3, horizon_steps=STEPS))
    plan = planner.plan(env, 0, goal, STEPS)
    assert plan.shape == (STEPS, 3) and np.abs(plan).max() <= 1.0
    assert planner.sim_steps == 6 * (3 * STEPS - 1) + STEPS
    trace = planner.losses[0]
    assert min(trace) < trace[0]  # the optimiser improved on its (zero) start
    for t in range(STEPS):
        env.step_lowlevel(np.stack([plan[t], np.zeros(3)]))
    loss = evaluate(env, goal)["loss"]
    assert loss[0] < loss[1] - 0.01 * abs(loss[1]), loss
    np.testing.assert_allclose(loss[0], min(trace), rtol=5e-3)  # the solver predicted it


def test_bad_input(taichi_cpu):
    env = DoughEnv(QUICK, n_envs=1, seed=0)
    goal = Goal.from_shape(GoalShape(radii=(0.2, 0.2)), QUICK)
    with pytest.raises(InputError, match="steps"):
        AdamPlanner().plan(env, 0, goal, 0)
    with pytest.raises(InputError, match="env_id"):
        AdamPlanner().plan(env, 3, goal, 2)
    with pytest.raises(InputError, match="learning_rate"):
        AdamPlannerConfig(learning_rate=-1.0)
    with pytest.raises(InputError, match="init"):
        AdamPlannerConfig(init="ones")

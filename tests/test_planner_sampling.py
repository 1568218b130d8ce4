"""The sampling planner (CEM over copies of the true state) acts through the task's own episode."""

from __future__ import annotations

import numpy as np

from dgform.sim.config import SimConfig
from dgform.task.controllers import controller_policy
from dgform.task.episode import run_episode
from dgform.task.planners.sampling import CEMConfig, SamplingPlanner
from dgform.task.splits import draw_split

SIM = SimConfig.preset("quick")


def test_one_candidate_without_refinement_is_its_action_run_in_the_task(taichi_cpu):
    draw = draw_split("all", 2, seed=4)
    planned, replayed = draw.world(SIM), draw.world(SIM)
    cfg = CEMConfig(candidates=1, rounds=1, hold=5)
    planner = SamplingPlanner(cfg)
    out = planner.run_horizon(planned, 5, 0)
    rewards = [replayed.step_pin(np.tile(cfg.init_mean, (2, 1)))[0] for _ in range(5)]
    assert np.array_equal(planned.env.particles(), replayed.env.particles())
    assert np.array_equal(out.rewards, np.stack(rewards))
    assert np.array_equal(out.commands, np.tile(cfg.init_mean, (5, 2, 1)))
    assert planner.cost.sim_steps == 2 * 5
    shape = planned.metrics()["shape_iou"]
    assert np.allclose(planner.cost.predicted[0], shape + cfg.loss_weight * (1 - planned.metrics()["loss"] / planned.l0))


def test_more_candidates_never_score_worse(taichi_cpu):
    draw = draw_split("all", 2, seed=1)
    world = draw.world(SIM)
    scores = []
    for n in (1, 6):
        draw.reset(world)
        planner = SamplingPlanner(CEMConfig(candidates=n, rounds=2, hold=4, seed=3))
        planner.decide(world, 4)
        scores.append(planner.cost.predicted[0])
    assert (scores[1] >= scores[0]).all(), scores


def test_the_planner_gets_closer_to_the_goal_than_a_still_pin(taichi_cpu):
    draw = draw_split("all", 2, seed=2)
    world = draw.world(SIM)
    planned = run_episode(world, SamplingPlanner(CEMConfig(candidates=6, rounds=1)), 1, 10)
    draw.reset(world)
    still = run_episode(world, controller_policy("still"), 1, 10)
    assert np.allclose(planned.start["shape_iou"], still.start["shape_iou"])
    assert planned.per_horizon[0]["shape_iou"].mean() > still.per_horizon[0]["shape_iou"].mean() + 0.02
    assert planned.per_horizon[0]["normalized_iou"].mean() > 0.02

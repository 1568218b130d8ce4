"""The sampling planner (CEM over copies of the true state) acts through the task's own episode."""

from __future__ import annotations

import numpy as np

from dgform.sim.config import SimConfig
from dgform.task.controllers import controller_policy
from dgform.task.episode import run_episode
from dgform.sim.pin import LIFT
from dgform.task.planners.sampling import CEMConfig, SamplingPlanner
from dgform.task.splits import draw_split

SIM = SimConfig.preset("quick")


def test_one_candidate_without_refinement_is_its_action_run_in_the_task(taichi_cpu):
    draw = draw_split("all", 2, seed=4)
    planned, replayed = draw.world(SIM), draw.world(SIM)
    cfg = CEMConfig(candidates=1, rounds=1, hold=5, release_steps=3)
    planner = SamplingPlanner(cfg)
    out = planner.run_horizon(planned, 5, 0)
    rewards = [replayed.step_pin(np.tile(cfg.init_mean, (2, 1)))[0] for _ in range(5)]
    assert np.array_equal(planned.env.particles(), replayed.env.particles())
    assert np.array_equal(out.rewards, np.stack(rewards))
    assert np.array_equal(out.commands, np.tile(cfg.init_mean, (5, 2, 1)))
    assert planner.cost.sim_steps == 2 * (5 + 3)
    for _ in range(3):  # the candidate was scored on the shape left once the pin had lifted off
        replayed.step_pin(np.tile(LIFT, (2, 1)))
    m = replayed.metrics()
    score = m["shape_iou"] + cfg.loss_weight * (1 - m["loss"] / replayed.l0) - cfg.outside_weight * m["outside_outline"]
    assert cfg.outside_weight > 0 and (m["outside_outline"] > 0).all()  # the penalty is part of the score
    assert np.allclose(planner.cost.predicted[0], score)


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



def test_on_a_dough_already_in_its_goals_shape_the_planner_lifts_the_pin_instead_of_rolling_on(taichi_cpu):
    """The search starts from pressing and rolling at full speed, which flattens a finished dough; the
    lift candidate is what lets the planner leave it as it is."""
    from dgform.sim.env import DoughEnv
    from dgform.task.goal_distribution import GoalDistribution
    from dgform.task.world import World

    shapes = [GoalDistribution().sample(s) for s in (11, 12)]
    env = DoughEnv(SIM, len(shapes))
    rng = np.random.default_rng(7)
    done = np.stack([s.sample_particles(SIM.n_particles, SIM.scene.volume_m3, rng) for s in shapes])
    final, commands = {}, {}
    for lift in (True, False):
        env.set_state(done)
        env.reset_pin()
        world = World(env, shapes, "hetero")
        start = world.metrics()["shape_iou"]
        cfg = CEMConfig(candidates=2, rounds=1, init_mean=(1.0, 0.0, -1.0), init_std=0.05, lift_candidate=lift)
        commands[lift] = SamplingPlanner(cfg).run_horizon(world, 10, 0).commands
        final[lift] = world.metrics()["shape_iou"]
    assert np.array_equal(commands[True], np.tile(LIFT, (10, 2, 1)))
    assert (final[True] >= start - 0.03).all(), (start, final)
    assert (final[True] > final[False] + 0.05).all(), final

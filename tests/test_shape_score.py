"""The headline shape score has a ceiling of 1 and reads wrong shapes at their true volumetric IoU."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.scores import evaluate
from dgform.sim.metrics.shape_score import footprint_iou, ideal_shape_iou, normalized_iou
from dgform.task.goal_distribution import GoalDistribution

FAMILIES = [GoalDistribution(kinds=("disc",)), GoalDistribution(kinds=("ellipse",))]


def _goal_shaped(env: DoughEnv, shapes: list[GoalShape], seed: int = 7) -> list[Goal]:
    """Load fresh particles drawn in each goal's own shape (not the goal's particles)."""
    cfg = env.cfg
    rng = np.random.default_rng(seed)
    env.set_state(np.stack([s.sample_particles(cfg.n_particles, cfg.scene.volume_m3, rng) for s in shapes]))
    return [Goal.from_shape(s, cfg) for s in shapes]


@pytest.mark.slow
@pytest.mark.parametrize("preset,steps", [("quick", 25), ("paper", 3)])
def test_a_dough_in_the_goals_shape_scores_at_least_095(taichi_cpu, preset, steps):
    """Every goal family, at rest after the pin is lifted away (settling changes nothing)."""
    cfg = SimConfig.preset(preset)
    shapes = [d.sample(s) for d in FAMILIES for s in (11, 12)]
    env = DoughEnv(cfg, len(shapes))
    goals = _goal_shaped(env, shapes)
    lift = np.tile([0.0, 0.0, 1.0], (len(shapes), 1))
    for _ in range(steps):
        env.step_lowlevel(lift)
    m = evaluate(env, goals)
    assert (m["shape_iou"] >= 0.95).all(), m["shape_iou"]
    assert (m["binary_iou_grid"] < 0.9).all(), "the grid score this replaces cannot say done"
    assert np.allclose(ideal_shape_iou(goals), 1.0)
    fp = footprint_iou(env.particles(), goals, cfg.domain_half_m, cfg.scene.volume_m3)
    assert (fp >= 0.9).all(), fp


def _lens_fraction(r: float, d: float) -> float:
    """Share of a disc's area that a copy shifted by d overlaps."""
    area = 2 * r * r * math.acos(d / (2 * r)) - 0.5 * d * math.sqrt(4 * r * r - d * d)
    return area / (math.pi * r * r)


def test_wrong_shapes_score_within_01_of_their_true_iou(taichi_cpu):
    cfg = SimConfig.preset("quick")
    env = DoughEnv(cfg, 2)  # env 0 keeps the initial 0.3 x 0.3 x 0.1 m box
    disc = GoalShape("disc", radii=(0.23, 0.23))
    shifted = GoalShape("disc", centre=(0.115, 0.0), radii=(0.23, 0.23))
    rng = np.random.default_rng(3)
    env.set_state(np.stack([env.particles()[0], disc.sample_particles(cfg.n_particles, cfg.scene.volume_m3, rng)]))
    m = evaluate(env, [Goal.from_shape(disc, cfg), Goal.from_shape(shifted, cfg)])
    got = m["shape_iou"]
    v, h = cfg.scene.volume_m3, disc.height(cfg.scene.volume_m3)
    box_inside = 0.3 * 0.3 * h / v  # the box's footprint lies inside the disc; the disc is lower
    f = _lens_fraction(0.23, 0.115)
    true = np.array([box_inside / (2 - box_inside), f / (2 - f)])
    assert np.allclose(true, [0.37, 0.52], atol=0.01)
    assert np.all(np.abs(got - true) <= 0.1), (got, true)
    # what lies outside the goal's outline, at any height: none of the box, 1 - f of the shifted disc
    assert np.allclose(m["outside_outline"], [0.0, 1 - f], atol=0.03), m["outside_outline"]


def test_normalized_iou_is_zero_at_the_start_and_one_at_the_goal():
    start, ideal = np.array([0.2, 0.5]), np.array([1.0, 1.0])
    assert np.allclose(normalized_iou(start, start, ideal), 0.0)
    assert np.allclose(normalized_iou(start, ideal, ideal), 1.0)

"""LQT: the O(T) Riccati recursion against the batch least-squares oracle."""

from __future__ import annotations

import numpy as np
import pytest

from dgform.robot.planning.bimanual import PlanConfig, plan_bimanual
from dgform.robot.planning.lqt import LqtProblem, dof_groups, integrator, solve_batch, solve_riccati
from dgform.robot.planning.synthetic import perturb, rolling_handles


def random_problem(rng: np.random.Generator, order: int, T: int = 40, D: int = 5) -> LqtProblem:
    """Via-points every few steps on two coupled pairs of DoFs; DoF 4 only has a terminal term."""
    Q = np.zeros((T, D, D))
    for t in range(0, T, 6):
        M = rng.normal(size=(2, 2))
        Q[t, :2, :2] = M @ M.T + 0.1 * np.eye(2)
        N = rng.normal(size=(3, 3))
        Q[t, 2:, 2:] = N @ N.T + 0.1 * np.eye(3)
    Q[:, 4, 4] = 0.0                                      # DoF 4 only has the terminal term
    Q[:, 2:4, 4] = Q[:, 4, 2:4] = 0.0
    n = D * order
    final_Q = np.zeros((n, n))
    final_Q[4::D, 4::D] = np.eye(order) * 3.0             # DoF 4: position and derivatives at the end
    return LqtProblem(rng.normal(size=n), Q, rng.normal(size=(T, D)), final_Q,
                      rng.normal(size=n) * 0.1, 0.05, order, 1e-3)


@pytest.mark.parametrize("order", [2, 3])
def test_riccati_equals_batch_on_random_problems(taichi_cpu, order):
    rng = np.random.default_rng(order)
    for _ in range(3):
        problem = random_problem(rng, order)
        batch = solve_batch(problem)
        riccati = solve_riccati(problem)
        assert np.abs(riccati - batch).max() < 1e-6 * max(1.0, np.abs(batch).max())


def test_groups_follow_the_cost_coupling():
    problem = random_problem(np.random.default_rng(0), 2)
    groups = sorted(map(tuple, dof_groups(problem)))
    assert groups == [(0, 1), (2, 3), (4,)]


def test_integrator_is_the_exact_double_integrator():
    A, B = integrator(2, 0.1)
    x = np.array([1.0, 2.0])
    u = 3.0
    np.testing.assert_allclose(A @ x + B[:, 0] * u, [1.0 + 0.2 + 0.5 * 3.0 * 0.01, 2.0 + 0.3])


def test_bimanual_plan_riccati_equals_batch(taichi_cpu):
    """The whole planner (tangent-space orientation, sum/difference split, coupling) on both solvers.

    Order 2 only: order 3's 9x9 kernel takes minutes to compile on 2 loaded cores; the random
    problems above cover the order-3 recursion."""
    order = 2
    rng = np.random.default_rng(1)
    waypoints = perturb(rolling_handles(np.linspace(0.0, 1.5, 8)), rng, 0.003, 0.01)
    cfg = PlanConfig(points=150, rate_hz=100.0, order=order)
    riccati = plan_bimanual(waypoints, cfg)
    batch = plan_bimanual(waypoints, PlanConfig(points=150, rate_hz=100.0, order=order, solver="batch"))
    assert np.abs(riccati.poses - batch.poses).max() < 1e-6
    assert np.abs(riccati.velocities - batch.velocities).max() < 1e-6

"""The differentiable MLS-MPM (quick preset, a 3-step horizon): it follows the env's solver, its pin
map is the env's, and its gradient agrees with central finite differences (float64 fields)."""

from __future__ import annotations

import numpy as np
import pytest

from dgform.sim.config import SimConfig
from dgform.sim.env import DoughEnv
from dgform.sim.goals import Goal, GoalShape
from dgform.sim.metrics.scores import evaluate

QUICK = SimConfig.preset("quick")
H = 3


@pytest.fixture(scope="module")
def setup(taichi_cpu):
    from dgform.sim.mpm import differentiable as mpm_diff

    env = DoughEnv(QUICK, n_envs=1, seed=0)
    for _ in range(2):  # a state in motion, with C != 0 and F != I
        env.step_lowlevel(np.array([[0.3, 0.0, -1.0]]))
    goal = Goal.from_shape(GoalShape(radii=(0.2, 0.2)), QUICK)
    d = mpm_diff.acquire(QUICK, H)
    d.set_start(env, 0)
    d.set_goal(goal)
    return env, goal, d


def test_forward_follows_the_env(setup):
    env, goal, d = setup
    actions = np.array([[0.8, 0.5, -1.0], [-0.4, -1.0, 0.2], [1.0, 0.3, -0.6]])
    start = env.solver.x.to_numpy()[0].copy()
    loss = d.loss_of(actions)
    state = [f.to_numpy().copy() for f in (env.solver.x, env.solver.v, env.solver.C, env.solver.F)]
    pin = (env.pin.centre.copy(), env.pin.yaw.copy(), env.pin.roll.copy())
    written = []
    for a in actions:
        env.step_lowlevel(a[None])
        written.append(env.solver.pin.to_numpy()[0])
    try:
        _, params, _, _ = d._schedule(actions, False)
        np.testing.assert_allclose(params.numpy(), np.array(written), rtol=1e-5, atol=1e-7)
        x_env = env.solver.x.to_numpy()[0]
        assert np.abs(x_env - start).max() > 1e-3  # the pin moved the dough
        assert np.abs(d.final_positions(H) - x_env).max() < 1e-4  # f64 vs f32, same physics
        np.testing.assert_allclose(loss, evaluate(env, goal)["loss"][0], rtol=2e-3)
    finally:  # the other tests start from the fixture's state
        for f, v in zip((env.solver.x, env.solver.v, env.solver.C, env.solver.F), state):
            f.from_numpy(v)
        env.pin.centre, env.pin.yaw, env.pin.roll = pin


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_gradient_matches_central_differences(setup, seed):
    _, _, d = setup
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.8, 0.8, (H, 3))
    loss, g = d.loss_and_grad(a)
    assert np.isfinite(g).all() and np.abs(g).max() > 0
    assert d.svd_missed == 0
    eps = 1e-4
    for direction in (rng.normal(size=a.shape), g / np.linalg.norm(g)):
        fd = (d.loss_of(a + eps * direction) - d.loss_of(a - eps * direction)) / (2 * eps)
        ad = float((g * direction).sum())
        assert abs(fd - ad) <= 0.05 * abs(fd), (seed, fd, ad)
    np.testing.assert_allclose(d.loss_of(a), loss, rtol=1e-9)


def test_benchmark_keys(setup):
    from dgform.sim.mpm.differentiable import benchmark_backward

    r = benchmark_backward("quick", steps=H)
    for k in ("forward_ms_per_step", "backward_ms_per_step", "backward_over_forward", "memory_mb_per_env_horizon"):
        assert np.isfinite(r[k]) and r[k] > 0
